//! Deep Q-Networks (Mnih et al. 2015, "Human-level control through deep reinforcement learning"),
//! as Stable-Baselines3's DQN: a replay buffer of bounded size, a target network updated every
//! `target_update_interval` environment steps (hard, or Polyak with `tau < 1`), a linear ε schedule,
//! Huber loss, gradient-norm clipping, `train_freq` / `gradient_steps`, `learning_starts`; and the
//! Double-DQN target (van Hasselt et al. 2016) as an option.
//!
//! Targets bootstrap unless the transition terminated: truncated transitions keep `γ·max Q(s')`.
//!
//! Action masks (where the environment gives them, `Info::action_mask`): acting takes the masked
//! argmax and explores uniformly among the allowed actions only, and the target's maximum (and
//! Double DQN's argmax) runs over the next state's allowed actions, the mask each replayed
//! transition keeps. This is the masking of Huang & Ontañón 2022 carried to Q-learning; without a
//! mask every step is as in SB3.

pub use crate::collect::replay::ReplayBuffer;
use crate::collect::{Finished, Stepper, StepperState};
use crate::config::{Keys, LEARNING_RATE, MAX_PER_UNIT, POSITIVE, UNIT, UNIT_POSITIVE};
use crate::distributions::{Categorical, ALL_ACTIONS};
use crate::export::ActionHead;
use crate::policy::Policy;
use crate::runner::checkpoint::{load_adam, put_adam, Checkpoint};
use crate::runner::{forward_learner, free, guarded, nonfinite, Column, Greedy, Learner, Report};
use crate::LearnError;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use trustrl_env::vector::VecActions;
use trustrl_env::EnvMaker;
use trustrl_nn::{clip_grad_norm_on, polyak_update, Adam, Mlp, Workspace};

/// DQN hyperparameters. Defaults are Stable-Baselines3's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Adam learning rate, > 0 (finite); default 1e-4.
    pub learning_rate: f64,
    /// Learning-rate schedule (`linear`: to 0 over training, the zoo's `lin_X`); default constant.
    pub learning_rate_schedule: crate::schedule::Schedule,
    /// Replay capacity in transitions (oldest overwritten), in [1, 2^31]; default 1,000,000.
    pub buffer_size: usize,
    /// Steps of uniformly random actions before learning starts (any u64); default 100.
    pub learning_starts: u64,
    /// Minibatch size, in [1, min(2^20, buffer_size)]; default 32.
    pub batch_size: usize,
    /// Target update coefficient (1 = hard copy), in (0, 1]; default 1.
    pub tau: f64,
    /// Discount factor, in [0, 1]; default 0.99.
    pub gamma: f64,
    /// Environment steps between training phases, at least 1; default 4.
    pub train_freq: u64,
    /// Gradient steps per training phase, in [1, 10,000]; default 1.
    pub gradient_steps: usize,
    /// Environment steps between target updates, at least 1; default 10,000.
    pub target_update_interval: u64,
    /// Fraction of training over which ε decays linearly, in [0, 1]; default 0.1.
    pub exploration_fraction: f64,
    /// ε at the start, in [0, 1]; default 1.
    pub exploration_initial_eps: f64,
    /// ε after the decay, in [0, 1]; default 0.05.
    pub exploration_final_eps: f64,
    /// Global gradient-norm clip, in (0, 1e6]; default 10.
    pub max_grad_norm: f64,
    /// Use the Double-DQN target; default false.
    pub double_dqn: bool,
    /// Hidden widths of the Q-network (ReLU), capped as [`crate::onpolicy::ppo::PpoConfig::hidden`];
    /// default [64, 64].
    pub hidden: Vec<usize>,
    /// Threads a gradient step's large products are split over (the caller included), in
    /// [1, 64]; default 2. Results are bitwise the same for every value.
    pub threads: usize,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            learning_rate: 1e-4,
            learning_rate_schedule: crate::schedule::Schedule::Constant,
            buffer_size: 1_000_000,
            learning_starts: 100,
            batch_size: 32,
            tau: 1.0,
            gamma: 0.99,
            train_freq: 4,
            gradient_steps: 1,
            target_update_interval: 10_000,
            exploration_fraction: 0.1,
            exploration_initial_eps: 1.0,
            exploration_final_eps: 0.05,
            max_grad_norm: 10.0,
            double_dqn: false,
            hidden: vec![64, 64],
            threads: 2,
        }
    }
}

impl DqnConfig {
    /// Checks every setting; errors name the key (`dqn.gamma`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("dqn");
        k.float("learning_rate", self.learning_rate, LEARNING_RATE)?;
        k.replay(self.buffer_size, self.batch_size)?;
        k.float("tau", self.tau, UNIT_POSITIVE)?;
        k.float("gamma", self.gamma, UNIT)?;
        // A training phase ends at the run's last step, so a huge `train_freq` cannot hang one.
        k.int("train_freq", self.train_freq, 1..=u64::MAX)?;
        k.int("gradient_steps", self.gradient_steps as u64, 1..=MAX_PER_UNIT)?;
        k.int("target_update_interval", self.target_update_interval, 1..=u64::MAX)?;
        k.float("exploration_fraction", self.exploration_fraction, UNIT)?;
        k.float("exploration_initial_eps", self.exploration_initial_eps, UNIT)?;
        k.float("exploration_final_eps", self.exploration_final_eps, UNIT)?;
        k.float("max_grad_norm", self.max_grad_norm, POSITIVE)?;
        k.int("threads", self.threads as u64, 1..=crate::nets::MAX_THREADS)?;
        k.network("hidden", &self.hidden, "batch_size", self.batch_size as u64)
    }
}

/// The DQN target `r + γ·(1 − terminated)·Q_target(s', a*)`, with `a* = argmax Q_target(s', ·)`, or
/// `argmax Q_online(s', ·)` for Double DQN, both over the actions `next_mask` allows
/// ([`ALL_ACTIONS`]: every one). Truncated transitions are stored as not terminated, so they
/// bootstrap.
pub fn td_target(
    reward: f32,
    terminated: bool,
    q_target_next: &[f32],
    q_online_next: Option<&[f32]>,
    next_mask: u64,
    gamma: f32,
) -> f32 {
    if terminated {
        return reward;
    }
    let best = match q_online_next {
        Some(on) => q_target_next[Categorical::masked_mode(on, next_mask)],
        None => Categorical::masked_max(q_target_next, next_mask),
    };
    reward + gamma * best
}

/// A DQN agent.
pub struct Dqn {
    pub cfg: DqnConfig,
    pub q: Mlp<f32>,
    target: Mlp<f32>,
    adam: Adam<f32>,
    n_actions: usize,
    obs_dim: usize,
}

/// Diagnostics of one training phase.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DqnStats {
    pub timesteps: u64,
    pub loss: f64,
    pub q_mean: f64,
    pub epsilon: f64,
    /// The largest gradient norm (before clipping) of the phase's gradient steps.
    pub grad_norm: f64,
    /// The episodes that ended since the last training phase.
    pub episodes: Finished,
    pub gradient_steps: usize,
    /// Wall-clock and floating-point work of this training phase.
    pub update_seconds: f64,
    pub update_flops: f64,
}

impl Dqn {
    pub fn new(cfg: DqnConfig, obs_dim: usize, n_actions: usize, seed: u64) -> Result<Self, LearnError> {
        cfg.validate()?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        // SB3's DQN keeps PyTorch's default initialization.
        let q = crate::nets::relu_default(obs_dim, &cfg.hidden, n_actions, &mut rng)?;
        let target = q.clone();
        let adam = Adam::new(q.num_params(), cfg.learning_rate);
        Ok(Dqn { cfg, q, target, adam, n_actions, obs_dim })
    }

    fn epsilon(&self, t: u64, total: u64) -> f64 {
        let c = &self.cfg;
        let progress = t as f64 / total as f64;
        if progress >= c.exploration_fraction {
            c.exploration_final_eps
        } else {
            c.exploration_initial_eps
                + progress / c.exploration_fraction * (c.exploration_final_eps - c.exploration_initial_eps)
        }
    }

    /// The greedy action among those `mask` allows (all where `None`).
    pub fn act(&self, ws: &mut Workspace<f32>, obs: &[f32], mask: Option<u64>) -> Result<usize, LearnError> {
        Ok(Categorical::masked_mode(self.q.forward(ws, obs)?, mask.unwrap_or(ALL_ACTIONS)))
    }

    /// Trains on `env_id` for `total_timesteps`; `on_train` sees every training phase.
    /// Returns the trained agent.
    pub fn learn(
        self,
        env: &EnvMaker,
        total_timesteps: u64,
        seed: u64,
        mut on_train: impl FnMut(&DqnStats),
    ) -> Result<Self, LearnError> {
        let mut run = DqnRun::new(self, env, total_timesteps, seed)?;
        while !run.finished() {
            if let Some(stats) = run.iterate()? {
                on_train(&stats);
            }
        }
        Ok(run.agent)
    }

    /// Writes the agent: online and target weights, Adam's moments.
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        ck.put_f32("q", &self.q.params);
        ck.put_f32("q_target", &self.target.params);
        put_adam(ck, "adam", &self.adam);
        Ok(())
    }

    /// Restores what [`Dqn::save`] wrote, into an agent built with the same configuration.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        ck.load_f32("q", &mut self.q.params)?;
        ck.load_f32("q_target", &mut self.target.params)?;
        load_adam(ck, "adam", &mut self.adam)
    }
}

/// A DQN training run in progress: the agent, its environment, replay buffer and exploration RNG,
/// advanced one `train_freq` block of environment steps (and the training phase after it) at a time,
/// so that it can be checkpointed and resumed bit for bit.
pub struct DqnRun {
    pub agent: Dqn,
    stepper: Stepper,
    rng: rand_pcg::Pcg64Mcg,
    buf: ReplayBuffer,
    obs: Vec<f32>,
    t: u64,
    total_timesteps: u64,
    s: Scratch,
    /// The threads a gradient step runs on (`None`: this one), from `cfg.threads`.
    team: Option<std::sync::Arc<trustrl_nn::Team>>,
    /// Whether the environment has given an action mask (the greedy policy then declares that it
    /// takes one); from the current observation and every step since (not checkpointed).
    gave_masks: bool,
}

/// Minibatch buffers and workspaces (rewritten every gradient step, not checkpointed).
struct Scratch {
    ws1: Workspace<f32>,
    ws_q: Workspace<f32>,
    ws_t: Workspace<f32>,
    ws_q2: Workspace<f32>,
    mb_obs: Vec<f32>,
    mb_next: Vec<f32>,
    mb_act: Vec<f32>,
    idx: Vec<usize>,
    y: Vec<f32>,
    dq: Vec<f32>,
    grads: Vec<f32>,
}

/// The small part of a [`DqnRun`] checkpoint (the replay buffer goes into arrays).
#[derive(Serialize, Deserialize)]
struct DqnRunState {
    stepper: StepperState,
    rng: rand_pcg::Pcg64Mcg,
    obs: Vec<f32>,
    t: u64,
    total_timesteps: u64,
}

impl DqnRun {
    pub fn new(agent: Dqn, env: &EnvMaker, total_timesteps: u64, seed: u64) -> Result<Self, LearnError> {
        let (d, b) = (agent.obs_dim, agent.cfg.batch_size);
        if env.action_space().as_discrete().map(|s| s.n) != Some(agent.n_actions)
            || env.observation_space().flat_dim() != d
        {
            return Err(LearnError::Config(format!("{}: spaces do not match the agent", env.config())));
        }
        let stepper = Stepper::new(env, 1, seed)?;
        let obs = stepper.obs().to_vec();
        let team = crate::nets::team(agent.cfg.threads)?;
        let with_team = |mut ws: Workspace<f32>| {
            ws.set_team(team.clone());
            ws
        };
        let s = Scratch {
            ws1: agent.q.workspace(1),
            ws_q: with_team(agent.q.workspace(b)),
            ws_t: with_team(agent.target.workspace(b)),
            ws_q2: with_team(agent.q.workspace(b)),
            mb_obs: vec![0.0; b * d],
            mb_next: vec![0.0; b * d],
            mb_act: vec![0.0; b],
            idx: vec![0; b],
            y: vec![0.0; b],
            dq: vec![0.0; b * agent.n_actions],
            grads: vec![0.0; agent.q.num_params()],
        };
        Ok(DqnRun {
            buf: ReplayBuffer::new(agent.cfg.buffer_size.min(total_timesteps as usize).max(1), d, 1)?,
            agent,
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0xD0_0D),
            obs,
            t: 0,
            total_timesteps,
            s,
            team,
            gave_masks: crate::policy::gives_masks(&stepper),
            stepper,
        })
    }

    pub fn finished(&self) -> bool {
        self.t >= self.total_timesteps
    }
    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.buf
    }
    pub fn timesteps(&self) -> u64 {
        self.t
    }

    /// Writes the run (agent, replay buffer, environment, RNG, counters) into `ck`.
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.agent.save(ck)?;
        self.buf.save(ck, "replay");
        ck.put_json(
            "dqn_run",
            &DqnRunState {
                stepper: self.stepper.save()?,
                rng: self.rng.clone(),
                obs: self.obs.clone(),
                t: self.t,
                total_timesteps: self.total_timesteps,
            },
        )
    }

    /// Restores what [`DqnRun::save`] wrote into a run built with the same configuration.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        let st: DqnRunState = ck.json("dqn_run")?;
        if st.total_timesteps != self.total_timesteps || st.obs.len() != self.obs.len() {
            return Err(LearnError::Config("checkpoint of a different DQN run (steps or spaces differ)".into()));
        }
        self.agent.load(ck)?;
        self.buf.load(ck, "replay")?;
        self.stepper.load(st.stepper)?;
        self.gave_masks |= crate::policy::gives_masks(&self.stepper);
        (self.rng, self.obs, self.t) = (st.rng, st.obs, st.t);
        Ok(())
    }

    /// Steps the environment up to the next multiple of `train_freq` (or the end), then runs a
    /// training phase if learning has started; returns its diagnostics.
    pub fn iterate(&mut self) -> Result<Option<DqnStats>, LearnError> {
        let agent = &mut self.agent;
        let c = agent.cfg.clone();
        let (na, b) = (agent.n_actions, c.batch_size);
        let total = self.total_timesteps;
        let mut eps;
        loop {
            self.t += 1;
            let t = self.t;
            eps = agent.epsilon(t - 1, total);
            let given = self.stepper.masks()[0];
            self.gave_masks |= given.is_some();
            let mask = given.unwrap_or(ALL_ACTIONS);
            let a = if t <= c.learning_starts || self.rng.random::<f64>() < eps {
                // Unmasked, this is the uniform draw over all `na` actions, as before masks.
                let k = self.rng.random_range(0..Categorical::allowed_count(na, mask));
                Categorical::nth_allowed(na, mask, k)
            } else {
                agent.act(&mut self.s.ws1, &self.obs, given)?
            };
            let envs = &mut self.stepper;
            envs.step(VecActions::Discrete(&[a]))?;
            let (r, cost) = (envs.learned_reward(0) as f32, envs.costs()[0] as f32);
            let stored = envs.learned_discrete(0, a) as f32;
            self.buf.push(&self.obs, &[stored], r, cost, envs.next_obs(0), envs.flags(0));
            self.obs.copy_from_slice(envs.obs());
            if t.is_multiple_of(c.target_update_interval) {
                polyak_update(&mut agent.target.params, &agent.q.params, c.tau);
            }
            if t.is_multiple_of(c.train_freq) || t >= total {
                break;
            }
        }
        let t = self.t;
        if !t.is_multiple_of(c.train_freq) || t <= c.learning_starts {
            return Ok(None);
        }
        // ---- training phase ----
        let progress_remaining = 1.0 - t as f64 / total as f64;
        agent.adam.lr = c.learning_rate_schedule.at(c.learning_rate, progress_remaining);
        let (buf, s, team) = (&self.buf, &mut self.s, &self.team);
        let t_update = std::time::Instant::now();
        let (mut loss_sum, mut q_sum, mut grad_norm) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..c.gradient_steps {
            buf.sample(&mut self.rng, &mut s.idx);
            buf.gather(&s.idx, &mut s.mb_obs, &mut s.mb_act, &mut s.mb_next);
            // The target network on s' and the online network on s are independent: with a team
            // they run side by side.
            let (target, q) = (&agent.target, &agent.q);
            let (ws_t, ws_q, mb_next, mb_obs) = (&mut s.ws_t, &mut s.ws_q, &s.mb_next, &s.mb_obs);
            // The online network stays on this thread, whose optimizer writes its weights (a
            // network read on both cores and written on one moves its cache lines every step);
            // the target's weights change only between training phases.
            let (q_all, q_next) = trustrl_nn::join(
                team.as_deref(),
                move || q.forward(ws_q, mb_obs),
                move || target.forward(ws_t, mb_next),
            );
            let (q_next, q_all) = (q_next?, q_all?);
            // Targets, without gradient: r + γ (1 − terminated) Q_target(s', a*).
            let online_next = if c.double_dqn { Some(agent.q.forward(&mut s.ws_q2, &s.mb_next)?) } else { None };
            for (j, &k) in s.idx.iter().enumerate() {
                let online = online_next.map(|on| &on[j * na..(j + 1) * na]);
                let (r, term) = buf.reward_terminated(k);
                let next_mask = buf.flags(k).next_mask.unwrap_or(ALL_ACTIONS);
                s.y[j] = td_target(r, term, &q_next[j * na..(j + 1) * na], online, next_mask, c.gamma as f32);
            }
            // Huber loss on Q(s, a), mean over the batch.
            s.dq.fill(0.0);
            for j in 0..b {
                let a = s.mb_act[j] as usize;
                let qv = q_all[j * na + a];
                let diff = qv - s.y[j];
                q_sum += qv as f64;
                loss_sum += if diff.abs() <= 1.0 { 0.5 * diff * diff } else { diff.abs() - 0.5 } as f64;
                s.dq[j * na + a] = diff.clamp(-1.0, 1.0) / b as f32;
            }
            agent.q.backward(&mut s.ws_q, &s.dq, Some(&mut s.grads), None)?;
            // Split like the products that wrote the gradients (at large batches only).
            let split = team.as_deref().filter(|_| b >= trustrl_nn::SPLIT_MIN_BATCH);
            let norm = clip_grad_norm_on(split, &mut s.grads, c.max_grad_norm);
            grad_norm = crate::nets::worst_norm(grad_norm, norm);
            agent.adam.step_on(split, &mut agent.q.params, &s.grads);
        }
        let steps = c.gradient_steps.max(1) as f64;
        let stats = DqnStats {
            timesteps: t,
            loss: loss_sum / steps / b as f64,
            q_mean: q_sum / steps / b as f64,
            epsilon: eps,
            grad_norm,
            episodes: self.stepper.take_finished(),
            gradient_steps: c.gradient_steps,
            update_seconds: t_update.elapsed().as_secs_f64(),
            update_flops: c.gradient_steps as f64
                * (agent.q.train_flops(b) + agent.target.forward_flops(b) * if c.double_dqn { 2.0 } else { 1.0 }),
        };
        Ok(Some(stats))
    }
}

impl Learner for DqnRun {
    forward_learner!(stepper);
    fn columns(&self) -> &'static [Column] {
        const C: &[Column] = &[guarded("loss"), guarded("q_mean"), free("epsilon"), guarded("grad_norm")];
        C
    }
    fn advance(&mut self) -> Result<Option<Report>, LearnError> {
        Ok(self.iterate()?.map(|s| Report {
            episodes: s.episodes,
            values: vec![s.loss, s.q_mean, s.epsilon, s.grad_norm],
            gradient_steps: s.gradient_steps,
            update_seconds: s.update_seconds,
            update_flops: s.update_flops,
        }))
    }
    fn planned_timesteps(&self) -> u64 {
        self.total_timesteps
    }
    fn greedy(&self) -> Greedy<'_> {
        Greedy::Policy(Policy::new(self.agent.q.clone(), None, ActionHead::argmax(self.gave_masks)))
    }
    fn nonfinite_parameter(&self) -> Option<&'static str> {
        nonfinite([
            ("Q-network parameters", &self.agent.q.params[..]),
            ("target network parameters", &self.agent.target.params[..]),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_bootstrap_on_truncation_not_on_termination() {
        let q_next = [1.0, 3.0];
        // A truncated transition is stored as not terminated: it bootstraps from max Q = 3.
        assert_eq!(td_target(1.0, false, &q_next, None, ALL_ACTIONS, 0.5), 2.5);
        assert_eq!(td_target(1.0, true, &q_next, None, ALL_ACTIONS, 0.5), 1.0);
        // Double DQN: the online net picks action 0, the target net values it.
        assert_eq!(td_target(1.0, false, &q_next, Some(&[9.0, 0.0]), ALL_ACTIONS, 0.5), 1.5);
        // Masked: the maximum and Double DQN's argmax run over the allowed actions only.
        assert_eq!(td_target(1.0, false, &q_next, None, 0b01, 0.5), 1.5);
        assert_eq!(td_target(1.0, false, &q_next, Some(&[9.0, 0.0]), 0b10, 0.5), 2.5);
    }

    #[test]
    fn epsilon_decays_linearly_then_stays() {
        let cfg = DqnConfig { exploration_fraction: 0.5, exploration_final_eps: 0.1, ..Default::default() };
        let d = Dqn::new(cfg, 2, 2, 0).unwrap();
        assert_eq!(d.epsilon(0, 100), 1.0);
        assert!((d.epsilon(25, 100) - 0.55).abs() < 1e-12);
        assert_eq!(d.epsilon(50, 100), 0.1);
        assert_eq!(d.epsilon(99, 100), 0.1);
    }
}
