//! What the continuous off-policy learners (SAC, TD3, DDPG) share: the environment side of the loop
//! ([`Collector`]: step, store into the [`ReplayBuffer`], reset, count), the mapping between the
//! policy's `[-1, 1]` actions and the environment's `Box` ([`ActionScale`]), critic inputs, and the
//! exploration noises.
//!
//! The learners: [`dqn`] (DQN / Double DQN, Mnih et al. 2015, van Hasselt et al. 2016), [`sac`]
//! (SAC, Haarnoja et al. 2018, and SAC-Lag), [`td3`] (TD3, Fujimoto et al. 2018, and DDPG).

pub mod dqn;
pub mod recovery;
pub mod sac;
pub mod safety_critic;
pub mod sqrl;
pub mod td3;

use crate::collect::replay::ReplayBuffer;
use crate::collect::{Stepper, StepperState};
use crate::runner::checkpoint::Checkpoint;
use crate::LearnError;
use rand::Rng;
use serde::{Deserialize, Serialize};
use trustrl_env::vector::VecActions;
use trustrl_env::{ActionRef, EnvMaker, Space};

/// Affine map between the policy's `[-1, 1]` and the action space's `[low, high]` (SB3's
/// `scale_action` / `unscale_action`).
#[derive(Debug, Clone, PartialEq)]
pub struct ActionScale {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl ActionScale {
    /// From an action space, which must be a bounded `Box`.
    pub fn of(space: &Space) -> Result<Self, LearnError> {
        let b = space
            .as_box()
            .ok_or_else(|| LearnError::Config("this algorithm needs a continuous (Box) action space".into()))?;
        if b.low.iter().chain(&b.high).any(|v| !v.is_finite()) {
            return Err(LearnError::Config("this algorithm needs a bounded action space".into()));
        }
        Ok(ActionScale { low: b.low.clone(), high: b.high.clone() })
    }
    pub fn dim(&self) -> usize {
        self.low.len()
    }
    /// `low + (u + 1)/2 · (high − low)`.
    pub fn to_env(&self, unit: &[f32], out: &mut [f32]) {
        for (((o, &u), &l), &h) in out.iter_mut().zip(unit).zip(&self.low).zip(&self.high) {
            *o = l + 0.5 * (u + 1.0) * (h - l);
        }
    }
    /// `2 (a − low)/(high − low) − 1`.
    pub fn to_unit(&self, action: &[f32], out: &mut [f32]) {
        for (((o, &a), &l), &h) in out.iter_mut().zip(action).zip(&self.low).zip(&self.high) {
            *o = 2.0 * (a - l) / (h - l) - 1.0;
        }
    }
}

/// Exploration noise added to a deterministic policy's `[-1, 1]` action (TD3, DDPG).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    /// None.
    None,
    /// Independent Gaussian noise `N(0, σ²)` each step.
    #[default]
    Normal,
    /// Ornstein–Uhlenbeck noise (θ = 0.15, dt = 0.01, as SB3), reset at episode starts.
    OrnsteinUhlenbeck,
}

/// The state of an exploration noise process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    pub kind: NoiseKind,
    pub sigma: f64,
    state: Vec<f64>,
}

impl Noise {
    pub fn new(kind: NoiseKind, sigma: f64, dim: usize) -> Self {
        Noise { kind, sigma, state: vec![0.0; dim] }
    }
    /// Adds the next noise sample to `action` and clips it to `[-1, 1]`.
    pub fn perturb<R: Rng + ?Sized>(&mut self, rng: &mut R, action: &mut [f32]) {
        const THETA: f64 = 0.15;
        const DT: f64 = 1e-2;
        for (a, x) in action.iter_mut().zip(&mut self.state) {
            let n = match self.kind {
                NoiseKind::None => 0.0,
                NoiseKind::Normal => self.sigma * trustrl_nn::normal(rng),
                NoiseKind::OrnsteinUhlenbeck => {
                    *x += THETA * -*x * DT + self.sigma * DT.sqrt() * trustrl_nn::normal(rng);
                    *x
                }
            };
            *a = (*a + n as f32).clamp(-1.0, 1.0);
        }
    }
    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|x| *x = 0.0);
    }
}

/// Rows `[obs_i, act_i]` for a critic `Q(s, a)`.
pub fn critic_input(obs: &[f32], act: &[f32], obs_dim: usize, act_dim: usize, out: &mut [f32]) {
    for (j, row) in out.chunks_exact_mut(obs_dim + act_dim).enumerate() {
        row[..obs_dim].copy_from_slice(&obs[j * obs_dim..(j + 1) * obs_dim]);
        row[obs_dim..].copy_from_slice(&act[j * act_dim..(j + 1) * act_dim]);
    }
}

/// The environment side of a continuous off-policy run: one environment, its current observation,
/// the replay buffer and the step counters.
pub struct Collector {
    pub stepper: Stepper,
    pub scale: ActionScale,
    pub buf: ReplayBuffer,
    /// The observation the policy acts on next.
    pub obs: Vec<f32>,
    env_action: Vec<f32>,
    pub t: u64,
    pub total_timesteps: u64,
}

#[derive(Serialize, Deserialize)]
struct CollectorState {
    stepper: StepperState,
    obs: Vec<f32>,
    t: u64,
    total_timesteps: u64,
}

impl Collector {
    /// Builds the environment, resets it with `seed`, and a buffer of `buffer_size` (at most the
    /// run's steps).
    pub fn new(env: &EnvMaker, buffer_size: usize, total_timesteps: u64, seed: u64) -> Result<Self, LearnError> {
        let scale = ActionScale::of(env.action_space())?;
        let stepper = Stepper::new(env, 1, seed)?;
        let d = stepper.obs_dim();
        Ok(Collector {
            buf: ReplayBuffer::new(buffer_size.min(total_timesteps as usize), d, scale.dim())?,
            env_action: vec![0.0; scale.dim()],
            scale,
            obs: stepper.obs().to_vec(),
            stepper,
            t: 0,
            total_timesteps,
        })
    }
    /// Cost of every step so far (what a robot would have suffered while learning).
    pub fn training_cost(&self) -> f64 {
        self.stepper.book.training_cost
    }
    pub fn obs_dim(&self) -> usize {
        self.obs.len()
    }
    pub fn act_dim(&self) -> usize {
        self.scale.dim()
    }
    pub fn finished(&self) -> bool {
        self.t >= self.total_timesteps
    }
    /// A uniformly random `[-1, 1]` action (the warm-up before `learning_starts`).
    pub fn random_action<R: Rng + ?Sized>(rng: &mut R, out: &mut [f32]) {
        out.iter_mut().for_each(|a| *a = rng.random_range(-1.0..=1.0));
    }
    /// Steps `n` times with uniformly random actions (benchmarks fill the buffer this way).
    pub fn fill_random<R: Rng + ?Sized>(&mut self, rng: &mut R, n: usize) -> Result<(), LearnError> {
        let mut unit = vec![0.0; self.act_dim()];
        for _ in 0..n {
            Self::random_action(rng, &mut unit);
            self.step(&unit)?;
        }
        Ok(())
    }
    /// Steps with the `[-1, 1]` action `unit`, stores the transition, resets at episode ends.
    /// Returns whether an episode ended.
    pub fn step(&mut self, unit: &[f32]) -> Result<bool, LearnError> {
        self.step_with(unit, unit)
    }
    /// [`Collector::step`] executing `executed` and storing `stored` (Recovery RL stores the task
    /// policy's proposal where its recovery policy acted).
    pub fn step_with(&mut self, executed: &[f32], stored: &[f32]) -> Result<bool, LearnError> {
        self.scale.to_env(executed, &mut self.env_action);
        let envs = &mut self.stepper;
        envs.step(VecActions::Continuous(&self.env_action))?;
        self.t += 1;
        let (r, c) = (envs.learned_reward(0) as f32, envs.costs()[0] as f32);
        // The action stored is the policy's, or the one a safety layer executed in its place.
        let stored = match envs.executed(0) {
            Some(ActionRef::Continuous(a)) if a.len() == self.env_action.len() => {
                self.scale.to_unit(a, &mut self.env_action);
                &self.env_action[..]
            }
            _ => stored,
        };
        self.buf.push(&self.obs, stored, r, c, envs.next_obs(0), envs.flags(0));
        self.obs.copy_from_slice(envs.obs());
        Ok(envs.done(0))
    }
    /// Mean return, mean cost and count of the episodes finished since the last call.
    pub fn take_finished(&mut self) -> (f64, f64, usize) {
        let f = self.stepper.take_finished();
        (f.mean_return, f.mean_cost, f.count)
    }

    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.buf.save(ck, "replay");
        ck.put_json(
            "collector",
            &CollectorState {
                stepper: self.stepper.save()?,
                obs: self.obs.clone(),
                t: self.t,
                total_timesteps: self.total_timesteps,
            },
        )
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        let st: CollectorState = ck.json("collector")?;
        if st.total_timesteps != self.total_timesteps || st.obs.len() != self.obs.len() {
            return Err(LearnError::Config("checkpoint of a different run (steps or spaces differ)".into()));
        }
        self.buf.load(ck, "replay")?;
        self.stepper.load(st.stepper)?;
        (self.obs, self.t) = (st.obs, st.t);
        Ok(())
    }
}

/// The first non-finite parameter of an actor, its critics and the `extra` networks, by name
/// (the divergence guard of SAC and TD3).
pub(crate) fn nonfinite_actor_critics<'a>(
    actor: &'a [f32],
    critics: &'a [Critic],
    extra: impl IntoIterator<Item = (&'static str, &'a [f32])>,
) -> Option<&'static str> {
    let critics = critics.iter().map(|c| ("critic parameters", &c.net.params[..]));
    crate::runner::nonfinite(std::iter::once(("actor parameters", actor)).chain(critics).chain(extra))
}

/// One Q-network `Q(s, a)` with its Polyak target, its Adam and its scratch memory: the unit that
/// SAC and TD3 keep two of (and DDPG one), and that runs on a thread of its own with `threads ≥ 2`.
pub struct Critic {
    pub net: trustrl_nn::Mlp<f32>,
    pub target: trustrl_nn::Mlp<f32>,
    pub adam: trustrl_nn::Adam<f32>,
    ws: trustrl_nn::Workspace<f32>,
    ws_t: trustrl_nn::Workspace<f32>,
    grads: Vec<f32>,
    dy: Vec<f32>,
    /// `Q_target(s', a')` of the last [`Critic::target_q`].
    pub q_next: Vec<f32>,
    /// `Q(s, a_π)` and `∂Q/∂(s, a_π)` of the last [`Critic::q_and_input_grad`].
    pub q_pi: Vec<f32>,
    pub dq_dx: Vec<f32>,
    /// Mean squared TD error of the last update.
    pub loss: f64,
}

impl Critic {
    /// A ReLU MLP `(obs_dim + act_dim) → hidden… → 1` (PyTorch's default init, as SB3), its copy as
    /// target, Adam with `lr`, memory for batches of `batch`.
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        lr: f64,
        batch: usize,
        rng: &mut R,
    ) -> Result<Self, LearnError> {
        let net = crate::nets::relu_default(obs_dim + act_dim, hidden, 1, rng)?;
        let n = net.num_params();
        Ok(Critic {
            ws: net.workspace(batch),
            ws_t: net.workspace(batch),
            target: net.clone(),
            adam: trustrl_nn::Adam::new(n, lr),
            grads: vec![0.0; n],
            dy: vec![0.0; batch],
            q_next: vec![0.0; batch],
            q_pi: vec![0.0; batch],
            dq_dx: vec![0.0; batch * (obs_dim + act_dim)],
            loss: 0.0,
            net,
        })
    }
    /// `Q_target(x_next)` into [`Critic::q_next`].
    pub fn target_q(&mut self, x_next: &[f32]) -> Result<(), LearnError> {
        let q = self.target.forward(&mut self.ws_t, x_next)?;
        self.q_next[..q.len()].copy_from_slice(q);
        Ok(())
    }
    /// One Adam step on `scale · mean((Q(x) − y)²)` (SAC: 0.5, TD3: 1).
    pub fn update(&mut self, x: &[f32], y: &[f32], scale: f32) -> Result<(), LearnError> {
        self.update_by(x, |q, dy| {
            let b = q.len();
            let mut loss = 0.0f64;
            for ((d, &qv), &yv) in dy.iter_mut().zip(q).zip(y) {
                let diff = qv - yv;
                loss += (diff as f64).powi(2);
                *d = 2.0 * scale * diff / b as f32;
            }
            loss / b as f64
        })
    }
    /// One Adam step on a loss of the network's outputs: `grad(q, dq)` writes `∂loss/∂q` into `dq`
    /// and returns the loss (kept in [`Critic::loss`]). A head on top of the output (the safety
    /// critic's sigmoid) is applied there.
    pub fn update_by(&mut self, x: &[f32], grad: impl FnOnce(&[f32], &mut [f32]) -> f64) -> Result<(), LearnError> {
        let q = self.net.forward(&mut self.ws, x)?;
        let b = q.len();
        self.loss = grad(q, &mut self.dy[..b]);
        self.net.backward(&mut self.ws, &self.dy[..b], Some(&mut self.grads), None)?;
        self.adam.step(&mut self.net.params, &self.grads);
        Ok(())
    }
    /// `Q(x_pi)` into [`Critic::q_pi`] and `∂Q/∂x_pi` (per row, unscaled) into [`Critic::dq_dx`].
    pub fn q_and_input_grad(&mut self, x_pi: &[f32]) -> Result<(), LearnError> {
        let q = self.net.forward(&mut self.ws, x_pi)?;
        let b = q.len();
        self.q_pi[..b].copy_from_slice(q);
        self.dy[..b].fill(1.0);
        self.net.backward(&mut self.ws, &self.dy[..b], None, Some(&mut self.dq_dx[..x_pi.len()]))?;
        Ok(())
    }
    /// Splits this critic's large products over `team` (see [`trustrl_nn::Workspace::set_team`]).
    pub fn set_team(&mut self, team: Option<std::sync::Arc<trustrl_nn::Team>>) {
        self.ws.set_team(team.clone());
        self.ws_t.set_team(team);
    }
    pub fn polyak(&mut self, tau: f64) {
        trustrl_nn::polyak_update(&mut self.target.params, &self.net.params, tau);
    }
    /// Floating-point work of one [`Critic::update`] + [`Critic::q_and_input_grad`] +
    /// [`Critic::target_q`] at batch `b`.
    pub fn flops(&self, b: usize) -> f64 {
        self.net.train_flops(b) + 3.0 * self.net.forward_flops(b)
    }
    pub fn save(&self, ck: &mut Checkpoint, name: &str) {
        ck.put_f32(&format!("{name}.net"), &self.net.params);
        ck.put_f32(&format!("{name}.target"), &self.target.params);
        crate::runner::checkpoint::put_adam(ck, &format!("{name}.adam"), &self.adam);
    }
    pub fn load(&mut self, ck: &Checkpoint, name: &str) -> Result<(), LearnError> {
        ck.load_f32(&format!("{name}.net"), &mut self.net.params)?;
        ck.load_f32(&format!("{name}.target"), &mut self.target.params)?;
        crate::runner::checkpoint::load_adam(ck, &format!("{name}.adam"), &mut self.adam)
    }
}

/// Runs `f` on every critic: with a team, the first two side by side (each critic's arithmetic is
/// its own, so the result does not depend on the threads), then any others here.
pub fn for_each_critic(
    critics: &mut [Critic],
    team: Option<&trustrl_nn::Team>,
    f: impl Fn(&mut Critic) -> Result<(), LearnError> + Sync,
) -> Result<(), LearnError> {
    match critics {
        [first, second, rest @ ..] if team.is_some() => {
            let (r0, r1) = trustrl_nn::join(team, || f(first), || f(second));
            r0.and(r1)?;
            rest.iter_mut().try_for_each(f)
        }
        _ => critics.iter_mut().try_for_each(f),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn scaling_round_trips_and_hits_the_bounds() {
        let s = ActionScale { low: vec![-2.0, 0.0], high: vec![2.0, 1.0] };
        let mut a = [0.0; 2];
        s.to_env(&[-1.0, 1.0], &mut a);
        assert_eq!(a, [-2.0, 1.0]);
        s.to_env(&[0.5, 0.0], &mut a);
        assert_eq!(a, [1.0, 0.5]);
        let mut u = [0.0; 2];
        s.to_unit(&a, &mut u);
        assert_eq!(u, [0.5, 0.0]);
    }

    #[test]
    fn noise_stays_in_bounds_and_ou_is_correlated() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
        let mut n = Noise::new(NoiseKind::OrnsteinUhlenbeck, 0.5, 1);
        let mut prev = 0.0;
        let mut same_sign = 0;
        for _ in 0..1000 {
            let mut a = [0.0f32];
            n.perturb(&mut rng, &mut a);
            assert!((-1.0..=1.0).contains(&a[0]));
            same_sign += usize::from(a[0] * prev > 0.0);
            prev = a[0];
        }
        assert!(same_sign > 900, "OU noise should rarely change sign between steps: {same_sign}");
        let mut g = Noise::new(NoiseKind::Normal, 10.0, 1);
        let mut a = [0.9f32];
        g.perturb(&mut rng, &mut a);
        assert!(a[0] == 1.0 || a[0] == -1.0 || a[0].abs() < 1.0);
    }
}
