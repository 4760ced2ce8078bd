//! CartPole-v1: a pole on a cart, pushed left or right (Barto, Sutton & Anderson 1983).
//! Port of Gymnasium 1.4.0 `cartpole.py` (Euler integrator, reward 1 per step including the last).

use super::{reseed, uniform};
use crate::env::{check_discrete, Phase};
use crate::{physical_params, BoxSpace, Discrete, Env, EnvRng, Info, Reset, Result, Space, Step};
use rand::SeedableRng;

physical_params! {
    /// CartPole's physics, named as in Gymnasium (`env.unwrapped.<name>`).
    pub struct CartPoleParams {
        /// Gravitational acceleration, default 9.8 m/s².
        gravity: 9.8, [0.0, 1000.0], "gravitational acceleration [m/s^2]";
        /// Mass of the cart, default 1.0 kg.
        masscart: 1.0, [1e-6, 1e6], "mass of the cart [kg]";
        /// Mass of the pole, default 0.1 kg.
        masspole: 0.1, [1e-6, 1e6], "mass of the pole [kg]";
        /// Half the pole's length, default 0.5 m.
        length: 0.5, [1e-6, 1e3], "half the pole's length [m]";
        /// Magnitude of the push, default 10 N.
        force_mag: 10.0, [0.0, 1e6], "magnitude of the push [N]";
        /// Integration step, default 0.02 s.
        tau: 0.02, [1e-6, 10.0], "seconds between state updates [s]";
    }
}

/// Pole angle beyond which the episode terminates: 12° (computed as Gymnasium does).
const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
/// Cart position beyond which the episode terminates.
const X_THRESHOLD: f64 = 2.4;

/// One step of Gymnasium's CartPole equations (explicit Euler) under `force`, with the physics
/// `[gravity, masscart, masspole, length, tau]`; shared with [`crate::safety::SafeCartPole`].
#[inline]
pub(crate) fn euler_step(state: [f64; 4], force: f64, physics: [f64; 5]) -> [f64; 4] {
    euler_step_trig(state, force, physics, state[2].sin(), state[2].cos())
}

/// [`euler_step`] given the sine and cosine of the pole angle (`state[2]`), so that a batch can
/// take them for all its copies first.
#[inline]
fn euler_step_trig(state: [f64; 4], force: f64, physics: [f64; 5], sintheta: f64, costheta: f64) -> [f64; 4] {
    let [gravity, masscart, masspole, length, tau] = physics;
    let total_mass = masspole + masscart;
    let polemass_length = masspole * length;
    let [mut x, mut x_dot, mut theta, mut theta_dot] = state;
    let temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass;
    let thetaacc =
        (gravity * sintheta - costheta * temp) / (length * (4.0 / 3.0 - masspole * (costheta * costheta) / total_mass));
    let xacc = temp - polemass_length * thetaacc * costheta / total_mass;
    x += tau * x_dot;
    x_dot += tau * xacc;
    theta += tau * theta_dot;
    theta_dot += tau * thetaacc;
    [x, x_dot, theta, theta_dot]
}

/// CartPole's termination: the cart leaves the track or the pole falls past 12°.
#[inline]
pub(crate) fn out_of_bounds([x, _, theta, _]: [f64; 4]) -> bool {
    // Gymnasium's comparison chain, kept literally.
    #[allow(clippy::manual_range_contains)]
    let out = x < -X_THRESHOLD || x > X_THRESHOLD || theta < -THETA_THRESHOLD || theta > THETA_THRESHOLD;
    out
}

/// Bound of CartPole's disturbance force (N): as strong as the agent's own push at the default
/// `force_mag`.
pub const CARTPOLE_MAX_DISTURBANCE: f32 = 10.0;

/// CartPole-v1. Observation `[x, x_dot, theta, theta_dot]`, actions 0 (push left) and 1 (push right).
///
/// Disturbance input ([`Env::set_disturbance`]): a horizontal force on the cart in
/// [−[`CARTPOLE_MAX_DISTURBANCE`], +[`CARTPOLE_MAX_DISTURBANCE`]] N, added to the push.
#[derive(Debug, Clone)]
pub struct CartPole {
    pub params: CartPoleParams,
    state: [f64; 4],
    disturbance: [f64; 1],
    disturbance_space: BoxSpace,
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl CartPole {
    pub fn new() -> Self {
        let high = [X_THRESHOLD * 2.0, f64::INFINITY, THETA_THRESHOLD * 2.0, f64::INFINITY].map(|v| v as f32);
        CartPole {
            params: CartPoleParams::default(),
            state: [0.0; 4],
            disturbance: [0.0],
            disturbance_space: BoxSpace::uniform(1, -CARTPOLE_MAX_DISTURBANCE, CARTPOLE_MAX_DISTURBANCE),
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::new(high.map(|v| -v).to_vec(), high.to_vec())),
            action_space: Space::Discrete(Discrete::new(2)),
        }
    }

    fn obs(&self) -> [f32; 4] {
        self.state.map(|v| v as f32)
    }
}

impl Env for CartPole {
    type Obs = [f32; 4];
    type Act = usize;
    type Params = CartPoleParams;

    common_env_methods!(CartPoleParams, [f32; 4], usize);
    crate::env::disturbance_methods!();

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 4]>> {
        reseed(&mut self.rng, seed);
        for v in &mut self.state {
            *v = uniform(&mut self.rng, -0.05, 0.05);
        }
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    #[inline]
    fn step(&mut self, action: &usize) -> Result<Step<[f32; 4]>> {
        self.phase.check_step()?;
        check_discrete(*action, 2)?;
        let p = &self.params;
        let mut force = if *action == 1 { p.force_mag } else { -p.force_mag };
        let [d] = std::mem::take(&mut self.disturbance);
        if d != 0.0 {
            force += d;
        }
        self.state = euler_step(self.state, force, [p.gravity, p.masscart, p.masspole, p.length, p.tau]);
        let terminated = out_of_bounds(self.state);
        self.phase = Phase::after(terminated);
        Ok(Step { obs: self.obs(), reward: 1.0, cost: 0.0, terminated, truncated: false, info: Info::default() })
    }
}
/// `n` CartPole-v1 copies (with its 500-step time limit) stepped together, a pass over all copies
/// at a time: Gymnasium's `CartPoleVectorEnv`, and what `trustrl.make_vec("CartPole-v1", n)` steps
/// from Python.
///
/// The same as a [`crate::vector::VecEnv`] of `make("CartPole-v1")` copies under
/// [`crate::vector::Autoreset::NextStep`], bit for bit (tested): copy `i` is reset with seed
/// `s + i`, steps with the same Euler step and bounds as [`CartPole`], is truncated at the time
/// limit and, on the call after its episode ended, is reset instead of stepped (reward 0, both flags false,
/// `autoreset()[i]` set). It exists because the general vector steps each copy through
/// `DynEnv`, a `Result<Transition>` and the vector's per-copy bookkeeping (about 75 ns a copy
/// here); this loop keeps only the physics (about 25 ns), the difference that decides a
/// 512-copy vector's speed from Python. No cost, catastrophe or success (always 0 / false) and no
/// disturbance input; for wrappers, shields or pushes use the general vector.
#[derive(Debug, Clone)]
pub struct CartPoleVec {
    envs: Vec<CartPole>,
    max_episode_steps: u32,
    elapsed: Vec<u32>,
    needs_reset: Vec<bool>,
    obs: Vec<f32>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    autoreset: Vec<bool>,
    /// `(sin θ, cos θ)` of every copy: taken in a loop of their own before the physics, so the
    /// out-of-order core overlaps the copies' libm calls (the step of 512 copies took 20 µs with
    /// them inline, 13.5 µs so, from Python).
    trig: Vec<(f64, f64)>,
    /// Every copy's physical state, contiguous (the `CartPole`s are only used to reset, with
    /// their own seeded RNGs; their `state` is stale otherwise).
    states: Vec<[f64; 4]>,
    was_reset: bool,
}

impl CartPoleVec {
    /// `n` copies with physics `params` and episodes of at most `max_episode_steps` steps
    /// (CartPole-v1's is 500).
    pub fn new(n: usize, params: CartPoleParams, max_episode_steps: u32) -> Result<Self> {
        if n == 0 || max_episode_steps == 0 {
            return Err(crate::EnvError::InvalidConfig(
                "a CartPole vector needs at least one copy and a time limit of at least 1".into(),
            ));
        }
        let env = CartPole { params, ..CartPole::new() };
        Ok(CartPoleVec {
            envs: vec![env; n],
            max_episode_steps,
            elapsed: vec![0; n],
            needs_reset: vec![false; n],
            obs: vec![0.0; 4 * n],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            autoreset: vec![false; n],
            trig: vec![(0.0, 0.0); n],
            states: vec![[0.0; 4]; n],
            was_reset: false,
        })
    }

    /// Resets every copy; `Some(s)` seeds copy `i` with `s + i`.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        for (i, env) in self.envs.iter_mut().enumerate() {
            let r = env.reset(seed.map(|s| s.wrapping_add(i as u64)))?;
            self.obs[4 * i..4 * i + 4].copy_from_slice(&r.obs);
            self.states[i] = env.state;
        }
        self.elapsed.fill(0);
        self.needs_reset.fill(false);
        self.rewards.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        self.autoreset.fill(false);
        self.was_reset = true;
        Ok(())
    }

    /// Steps every copy with its action (0 or 1), or resets the copies whose episode ended on the
    /// previous call. Errors (before anything changes) on an action out of range or before `reset`.
    pub fn step(&mut self, actions: &[usize]) -> Result<()> {
        if !self.was_reset {
            return Err(crate::EnvError::StepBeforeReset);
        }
        let n = self.envs.len();
        if actions.len() != n {
            return Err(crate::EnvError::InvalidAction(format!(
                "expected {n} discrete actions, got {}",
                actions.len()
            )));
        }
        if let Some(i) = actions.iter().position(|&a| a >= 2) {
            return Err(crate::EnvError::InVector {
                index: i,
                error: Box::new(crate::EnvError::InvalidAction(format!(
                    "discrete action {} is not in Discrete(2)",
                    actions[i]
                ))),
            });
        }
        // Three passes: the libm calls, the physics of every copy (branch-free, so the copies'
        // dependency chains of divisions overlap), then the bookkeeping.
        for (t, state) in self.trig.iter_mut().zip(&self.states) {
            *t = (state[2].sin(), state[2].cos());
        }
        let p = &self.envs[0].params;
        let physics = [p.gravity, p.masscart, p.masspole, p.length, p.tau];
        let force_mag = p.force_mag;
        for (state, (&(sin, cos), &a)) in self.states.iter_mut().zip(self.trig.iter().zip(actions)) {
            let force = if a == 1 { force_mag } else { -force_mag };
            *state = euler_step_trig(*state, force, physics, sin, cos);
        }
        for (i, env) in self.envs.iter_mut().enumerate() {
            let obs = &mut self.obs[4 * i..4 * i + 4];
            if self.needs_reset[i] {
                // The step above was of a finished episode: it is dropped for the reset.
                obs.copy_from_slice(&env.reset(None)?.obs);
                self.states[i] = env.state;
                self.elapsed[i] = 0;
                self.needs_reset[i] = false;
                self.rewards[i] = 0.0;
                (self.terminated[i], self.truncated[i], self.autoreset[i]) = (false, false, true);
                continue;
            }
            let state = self.states[i];
            let terminated = out_of_bounds(state);
            self.elapsed[i] += 1;
            let truncated = self.elapsed[i] >= self.max_episode_steps;
            obs.copy_from_slice(&state.map(|v| v as f32));
            self.rewards[i] = 1.0;
            (self.terminated[i], self.truncated[i], self.autoreset[i]) = (terminated, truncated, false);
            self.needs_reset[i] = terminated || truncated;
        }
        Ok(())
    }

    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }
    /// Observations, `n × 4`, copy-major.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }
    /// Which copies the last call reset instead of stepping.
    pub fn autoreset(&self) -> &[bool] {
        &self.autoreset
    }
}
