//! Soft Actor-Critic (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications"), as
//! Stable-Baselines3's SAC: a tanh-squashed Gaussian actor with the log-probability correction, twin
//! critics with Polyak targets, clipped double-Q soft targets, and automatic entropy tuning toward a
//! target entropy (or a fixed α).
//!
//! One gradient step, in SB3's order:
//! 1. `a_π, log π = actor(s)` (reparameterized); α's loss `−log α · (log π + H̄)` and its Adam step,
//!    with the α of *before* that step used below;
//! 2. `y = r + γ (1 − terminated) (min_j Q'_j(s', a') − α log π(a'|s'))`, `a' ~ π(·|s')`;
//! 3. each critic: one Adam step on `½ (Q_j(s, a) − y)²`;
//! 4. the actor: one Adam step on `α log π(a_π|s) − min_j Q_j(s, a_π)` (critics after step 3);
//! 5. Polyak update of the target critics.
//!
//! Targets bootstrap unless the transition terminated: truncated ones keep `γ·V(s')`. The critics'
//! work (steps 2–4) runs side by side with `threads ≥ 2`, and the actor's large products are
//! split over the threads, bitwise as on one.
//!
//! # SAC-Lag
//! [`Sac::with_cost`] adds a cost critic `Q_c` (one network with a Polyak target, trained on
//! `y_c = c + γ (1 − terminated) Q'_c(s', a')`, the same `a'`) and a Lagrange multiplier fed the
//! cost of each finished training episode; the actor's loss becomes OmniSafe's `SACLag`
//! `(α log π − min_j Q_j + λ·Q_c)/(1 + λ)` (Ha et al. 2020, "Learning to Walk in the Real World
//! with Minimal Human Effort"; Ray et al. 2019).
//!
//! # Safety-critic hooks
//! [`Sac::with_risk`] adds Recovery RL's safety critic `Q_risk` ([`SacRisk`]; its baselines and
//! SQRL are documented in [`crate::offpolicy::sqrl`]): trained online on every transition (plus the
//! offline data) unless frozen, and used in the actor's loss (`+ ν·(Q_risk(s, a_π) − ε)`, LR and
//! SQRL) or in the critics' target (`r − λ·Q_risk(s, a)`, RCPO), with a learned log-space
//! multiplier; SQRL's fine-tuning also acts by rejection sampling on it.

use crate::collect::Finished;
use crate::config::{Keys, LEARNING_RATE, MAX_PER_UNIT, NON_NEGATIVE, POSITIVE, SIGNED, UNIT, UNIT_POSITIVE};
use crate::constrained::lagrange::Multiplier;
use crate::distributions::{SquashedGaussian, SquashedSample};
use crate::offpolicy::safety_critic::{RiskBuffer, SafetyCritic};
use crate::offpolicy::sqrl::{RejectionSampler, RiskMultiplier};
use crate::offpolicy::{critic_input, for_each_critic, Collector, Critic};
use crate::runner::checkpoint::{load_adam, put_adam, Checkpoint};
use crate::runner::{forward_learner, free, guarded, tanh_policy, Column, Greedy, Learner, Report};
use crate::LearnError;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use trustrl_env::EnvMaker;
use trustrl_nn::{Adam, Mlp, Workspace};

/// SAC hyperparameters. Defaults are Stable-Baselines3's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Adam learning rate of actor, critics and α, > 0 (finite); default 3e-4.
    pub learning_rate: f64,
    /// Replay capacity, in [1, 2^31]; default 1,000,000.
    pub buffer_size: usize,
    /// Steps of uniformly random actions before learning (any u64); default 100.
    pub learning_starts: u64,
    /// Minibatch size, in [1, min(2^20, buffer_size)]; default 256.
    pub batch_size: usize,
    /// Polyak coefficient of the target critics, in (0, 1]; default 0.005.
    pub tau: f64,
    /// Discount, in [0, 1]; default 0.99.
    pub gamma: f64,
    /// Environment steps between training phases, at least 1; default 1.
    pub train_freq: u64,
    /// Gradient steps per training phase, in [1, 10,000]; default 1.
    pub gradient_steps: usize,
    /// Gradient steps between target updates, at least 1; default 1.
    pub target_update_interval: usize,
    /// A fixed entropy coefficient α, in [0, 1e6]; default none (tuned automatically).
    pub ent_coef: Option<f64>,
    /// Initial α when tuned, in (0, 1e6]; default 1.
    pub ent_coef_init: f64,
    /// Target entropy H̄ when tuned, in [-1e6, 1e6]; default −(action dimension).
    pub target_entropy: Option<f64>,
    /// Hidden widths of actor and critics (ReLU), capped as [`crate::onpolicy::ppo::PpoConfig::hidden`];
    /// default [256, 256].
    pub hidden: Vec<usize>,
    /// Threads of an update, the caller included, in [1, 64]; default 2. With two or more, the
    /// twin critics' work runs side by side and large products (the actor's) are split further.
    /// Results are bitwise the same for every value.
    pub threads: usize,
    /// Exploration: the policy's noise ε is redrawn every this many steps (and at episode starts), so
    /// that exploration is correlated in time, as SB3's gSDE with `sde_sample_freq` is; at least 1;
    /// default 1 (independent noise each step, plain SAC).
    pub noise_repeat: u64,
    /// Recovery RL's reward-penalty baseline ("RP"): the reward the critics learn is
    /// `r − cost_penalty·cost` (the logged episode return stays the environment's), in [0, 1e6];
    /// default 0 (plain SAC, bit for bit).
    // Left out of a resolved config at 0, so run folders from before the key still resume.
    #[serde(skip_serializing_if = "is_zero")]
    pub cost_penalty: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            learning_rate: 3e-4,
            buffer_size: 1_000_000,
            learning_starts: 100,
            batch_size: 256,
            tau: 0.005,
            gamma: 0.99,
            train_freq: 1,
            gradient_steps: 1,
            target_update_interval: 1,
            ent_coef: None,
            ent_coef_init: 1.0,
            target_entropy: None,
            hidden: vec![256, 256],
            threads: 2,
            noise_repeat: 1,
            cost_penalty: 0.0,
        }
    }
}

impl SacConfig {
    /// Checks every setting; errors name the key (`sac.gamma`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("sac");
        k.float("learning_rate", self.learning_rate, LEARNING_RATE)?;
        k.replay(self.buffer_size, self.batch_size)?;
        k.float("tau", self.tau, UNIT_POSITIVE)?;
        k.float("gamma", self.gamma, UNIT)?;
        // A training phase ends at the run's last step, so a huge `train_freq` cannot hang one.
        k.int("train_freq", self.train_freq, 1..=u64::MAX)?;
        k.int("gradient_steps", self.gradient_steps as u64, 1..=MAX_PER_UNIT)?;
        k.int("target_update_interval", self.target_update_interval as u64, 1..=u64::MAX)?;
        k.opt_float("ent_coef", self.ent_coef, NON_NEGATIVE)?;
        // Its log is learned: it must be positive.
        k.float("ent_coef_init", self.ent_coef_init, POSITIVE)?;
        k.opt_float("target_entropy", self.target_entropy, SIGNED)?;
        k.network("hidden", &self.hidden, "batch_size", self.batch_size as u64)?;
        k.int("threads", self.threads as u64, 1..=crate::nets::MAX_THREADS)?;
        k.int("noise_repeat", self.noise_repeat, 1..=u64::MAX)?;
        k.float("cost_penalty", self.cost_penalty, NON_NEGATIVE)
    }
}

/// A SAC agent: the actor (mean and raw log-std heads), twin critics, α.
pub struct Sac {
    pub cfg: SacConfig,
    /// `obs → hidden… → 2·act_dim`: the mean, then the raw log-std.
    pub actor: Mlp<f32>,
    pub critics: Vec<Critic>,
    adam_actor: Adam<f32>,
    log_alpha: Vec<f32>,
    adam_alpha: Adam<f32>,
    target_entropy: f64,
    obs_dim: usize,
    act_dim: usize,
    /// The cost critic and multiplier of SAC-Lag (`None`: plain SAC).
    pub cost: Option<SacCost>,
    /// The safety critic of the risk-aware variants (`None`: plain SAC).
    pub risk: Option<SacRisk>,
    /// The threads an update runs on (`None`: this one), from `cfg.threads`.
    pub(crate) team: Option<std::sync::Arc<trustrl_nn::Team>>,
}

/// Where [`SacRisk`] enters SAC's losses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RiskUse {
    /// The actor's loss gains `ν·(Q_risk(s, a_π) − ε)` (Recovery RL's LR, SQRL).
    Lagrangian,
    /// The critics learn the reward `r − λ·Q_risk(s, a)` (Recovery RL's RCPO).
    TargetPenalty,
}

/// A safety critic with its buffer and multiplier, as SAC's risk-aware variants use it.
pub struct SacRisk {
    pub critic: SafetyCritic,
    /// The critic's transitions: the offline data, then every online step (unless frozen).
    pub buffer: RiskBuffer,
    pub multiplier: RiskMultiplier,
    pub mode: RiskUse,
    /// No online updates and no pushes (SQRL's fine-tuning).
    pub frozen: bool,
    /// Acting by rejection sampling on the critic (SQRL's fine-tuning); `None`: SAC's own sampling.
    pub sampler: Option<RejectionSampler>,
    /// Offline gradient steps still to take before the first environment step.
    pub pretrain_left: u64,
    /// The offline dataset's [`crate::offline::Dataset::digest`] (a resume on another file is refused).
    pub data_digest: Option<u64>,
    ws_next: Workspace<f32>,
    smp: SquashedSample<f32>,
    eps: Vec<f32>,
    risk: Vec<f32>,
    d_risk: Vec<f32>,
}

impl SacRisk {
    /// `critic` on `buffer`, entering the losses as `mode` with `multiplier`; `pretrain` offline
    /// gradient steps are taken before the first environment step.
    pub fn new(
        critic: SafetyCritic,
        buffer: RiskBuffer,
        multiplier: RiskMultiplier,
        mode: RiskUse,
        pretrain: u64,
        actor: &Mlp<f32>,
    ) -> Self {
        let (b, a) = (critic.cfg.batch_size, critic.act_dim());
        SacRisk {
            ws_next: actor.workspace(b),
            smp: SquashedSample::zeros(a),
            eps: vec![0.0; a],
            risk: vec![0.0; b],
            d_risk: vec![0.0; b * a],
            critic,
            buffer,
            multiplier,
            mode,
            frozen: false,
            sampler: None,
            pretrain_left: pretrain,
            data_digest: None,
        }
    }
    /// One gradient step of the critic on its buffer, `a' ~ π(s')` from `actor`; skipped while the
    /// buffer holds less than a batch (Recovery RL's `len(memory) > batch`).
    fn train<R: rand::Rng>(&mut self, actor: &Mlp<f32>, rng: &mut R) -> Result<(), LearnError> {
        if self.buffer.len() < self.critic.cfg.batch_size {
            return Ok(());
        }
        let SacRisk { critic, buffer, ws_next, smp, eps, .. } = self;
        let a = critic.act_dim();
        let mut next = |s_next: &[f32], out: &mut [f32], rng: &mut R| -> Result<(), LearnError> {
            let y = actor.forward(ws_next, s_next)?;
            for (row, o) in y.chunks_exact(2 * a).zip(out.chunks_exact_mut(a)) {
                eps.iter_mut().for_each(|e| *e = trustrl_nn::normal(rng) as f32);
                SquashedGaussian::forward(&row[..a], &row[a..], eps, smp);
                o.copy_from_slice(&smp.action);
            }
            Ok(())
        };
        critic.update(buffer, rng, &mut next)?;
        Ok(())
    }
    /// `Q_risk` (and `∂Q_risk/∂a`) at the rows `x` (`b` of them) into `risk` / `d_risk`, in chunks of
    /// the critic's batch.
    fn eval(&mut self, x: &[f32], b: usize) -> Result<(), LearnError> {
        let (w, a, cb) =
            (self.critic.obs_dim() + self.critic.act_dim(), self.critic.act_dim(), self.critic.cfg.batch_size);
        if self.risk.len() < b {
            self.risk.resize(b, 0.0);
            self.d_risk.resize(b * a, 0.0);
        }
        let mut start = 0;
        while start < b {
            let n = (b - start).min(cb);
            let (r, g) = (&mut self.risk[start..start + n], &mut self.d_risk[start * a..(start + n) * a]);
            self.critic.risk_and_action_grad(&x[start * w..(start + n) * w], r, g)?;
            start += n;
        }
        Ok(())
    }
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.critic.save(ck)?;
        if !self.frozen {
            self.buffer.save(ck, "risk_buffer");
        }
        self.multiplier.save(ck, "risk_multiplier");
        ck.put_json("risk_pretrain_left", &(self.pretrain_left, self.data_digest))
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        self.critic.load(ck)?;
        if !self.frozen {
            self.buffer.load(ck, "risk_buffer")?;
        }
        self.multiplier.load(ck, "risk_multiplier")?;
        let digest: Option<u64>;
        (self.pretrain_left, digest) = ck.json("risk_pretrain_left")?;
        if digest != self.data_digest {
            return Err(LearnError::Config(
                "risk.offline_data: not the dataset this checkpoint was trained on (its digest differs)".into(),
            ));
        }
        Ok(())
    }
}

/// The constrained part of SAC-Lag.
pub struct SacCost {
    pub critic: Critic,
    pub multiplier: Multiplier,
    y: Vec<f32>,
}

/// Diagnostics of one training phase (SB3's names).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SacStats {
    pub timesteps: u64,
    pub actor_loss: f64,
    pub critic_loss: f64,
    pub ent_coef: f64,
    pub ent_coef_loss: f64,
    pub episode_return: f64,
    pub episode_cost: f64,
    pub episodes: usize,
    pub gradient_steps: usize,
    pub update_seconds: f64,
    pub update_flops: f64,
    /// Cost of every training step so far.
    pub cumulative_cost: f64,
    /// λ after this phase and the cost critic's loss (NaN for plain SAC).
    pub lambda: f64,
    pub cost_critic_loss: f64,
    /// The safety critic's multiplier (ν or λ), its loss and mean risk of its last batch (NaN
    /// without one).
    pub risk_multiplier: f64,
    pub risk_loss: f64,
    pub mean_risk: f64,
}

impl Sac {
    pub fn new(cfg: SacConfig, obs_dim: usize, act_dim: usize, seed: u64) -> Result<Self, LearnError> {
        cfg.validate()?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let actor = crate::nets::relu_default(obs_dim, &cfg.hidden, 2 * act_dim, &mut rng)?;
        let mut critics = (0..2)
            .map(|_| Critic::new(obs_dim, act_dim, &cfg.hidden, cfg.learning_rate, cfg.batch_size, &mut rng))
            .collect::<Result<Vec<_>, _>>()?;
        let team = crate::nets::team(cfg.threads)?;
        for c in &mut critics {
            c.set_team(team.clone());
        }
        Ok(Sac {
            team,
            adam_actor: Adam::new(actor.num_params(), cfg.learning_rate),
            log_alpha: vec![cfg.ent_coef_init.ln() as f32],
            adam_alpha: Adam::new(1, cfg.learning_rate),
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f64)),
            actor,
            critics,
            cfg,
            obs_dim,
            act_dim,
            cost: None,
            risk: None,
        })
    }
    /// Makes this a risk-aware SAC (see [`SacRisk`]).
    pub fn with_risk(mut self, risk: SacRisk) -> Result<Self, LearnError> {
        if risk.critic.obs_dim() != self.obs_dim || risk.critic.act_dim() != self.act_dim {
            return Err(LearnError::Config("risk: the safety critic's widths do not match the task's".into()));
        }
        self.risk = Some(risk);
        Ok(self)
    }
    /// Makes this SAC-Lag: adds a cost critic (initialized from its own stream of `seed`) and
    /// `multiplier`.
    pub fn with_cost(mut self, multiplier: Multiplier, seed: u64) -> Result<Self, LearnError> {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0xC057_C057);
        let c = &self.cfg;
        let critic = Critic::new(self.obs_dim, self.act_dim, &c.hidden, c.learning_rate, c.batch_size, &mut rng)?;
        self.cost = Some(SacCost { critic, multiplier, y: vec![0.0; c.batch_size] });
        Ok(self)
    }
    /// The current α.
    pub fn ent_coef(&self) -> f64 {
        self.cfg.ent_coef.unwrap_or((self.log_alpha[0] as f64).exp())
    }
    /// The deterministic `[-1, 1]` action `tanh(mean)` for one observation.
    pub fn act(&self, ws: &mut Workspace<f32>, obs: &[f32], out: &mut [f32]) -> Result<(), LearnError> {
        let y = self.actor.forward(ws, obs)?;
        out.iter_mut().zip(y).for_each(|(o, &m)| *o = m.tanh());
        Ok(())
    }
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        ck.put_f32("actor", &self.actor.params);
        put_adam(ck, "adam_actor", &self.adam_actor);
        ck.put_f32("log_alpha", &self.log_alpha);
        put_adam(ck, "adam_alpha", &self.adam_alpha);
        for (j, c) in self.critics.iter().enumerate() {
            c.save(ck, &format!("critic{j}"));
        }
        if let Some(cost) = &self.cost {
            cost.critic.save(ck, "cost_critic");
            ck.put_json("sac_multiplier", &cost.multiplier)?;
        }
        if let Some(risk) = &self.risk {
            risk.save(ck)?;
        }
        Ok(())
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        ck.load_f32("actor", &mut self.actor.params)?;
        load_adam(ck, "adam_actor", &mut self.adam_actor)?;
        ck.load_f32("log_alpha", &mut self.log_alpha)?;
        load_adam(ck, "adam_alpha", &mut self.adam_alpha)?;
        for (j, c) in self.critics.iter_mut().enumerate() {
            c.load(ck, &format!("critic{j}"))?;
        }
        if let Some(cost) = &mut self.cost {
            cost.critic.load(ck, "cost_critic")?;
            cost.multiplier = ck.json("sac_multiplier")?;
        }
        if let Some(risk) = &mut self.risk {
            risk.load(ck)?;
        }
        Ok(())
    }
    /// Floating-point work of one gradient step at batch `b` (with a safety critic: its
    /// `Q_risk` pass on the batch and, unless frozen, its own step with the actor's `a'` pass).
    pub fn update_flops(&self, b: usize) -> f64 {
        let risk = self.risk.as_ref().map_or(0.0, |r| {
            let c = &r.critic;
            let own = if r.frozen { 0.0 } else { c.update_flops() + self.actor.forward_flops(c.cfg.batch_size) };
            c.action_grad_flops(b) + own
        });
        self.actor.train_flops(b)
            + self.actor.forward_flops(b)
            + self.critics.iter().chain(self.cost.as_ref().map(|c| &c.critic)).map(|c| c.flops(b)).sum::<f64>()
            + risk
    }
}

/// What runs beside a SAC run's environment steps (Recovery RL's switch, [`crate::offpolicy::recovery`]):
/// it may execute another action in place of the policy's proposal, and it sees every transition.
/// The defaults execute the proposal and do nothing.
pub trait StepHook {
    /// Writes into `executed` the `[-1, 1]` action to execute at `obs` in place of the policy's
    /// `proposed` one and returns true, or returns false to execute the proposal.
    fn choose(&mut self, sac: &Sac, obs: &[f32], proposed: &[f32], executed: &mut [f32]) -> Result<bool, LearnError> {
        let _ = (sac, obs, proposed, executed);
        Ok(false)
    }
    /// After every step, which executed `executed` (the collector's stepper holds its cost, next
    /// observation and flags; the replay buffer got the proposal).
    fn observed(&mut self, sac: &Sac, collector: &Collector, executed: &[f32]) -> Result<(), LearnError> {
        let _ = (sac, collector, executed);
        Ok(())
    }
}

/// Plain SAC: no hook.
struct NoHook;
impl StepHook for NoHook {}

/// Minibatch memory of a SAC run (rewritten every gradient step).
struct Scratch {
    ws_pi: Workspace<f32>,
    ws_next: Workspace<f32>,
    ws1: Workspace<f32>,
    idx: Vec<usize>,
    obs: Vec<f32>,
    act: Vec<f32>,
    next: Vec<f32>,
    eps: Vec<f32>,
    pi: Vec<SquashedSample<f32>>,
    next_pi: Vec<SquashedSample<f32>>,
    x: Vec<f32>,
    x_pi: Vec<f32>,
    x_next: Vec<f32>,
    a_pi: Vec<f32>,
    a_next: Vec<f32>,
    y: Vec<f32>,
    d_out: Vec<f32>,
    d_action: Vec<f32>,
    grads: Vec<f32>,
    unit: Vec<f32>,
    executed: Vec<f32>,
}

/// A SAC training run in progress, advanced one `train_freq` block (and its training phase) at a time.
pub struct SacRun {
    pub agent: Sac,
    pub collector: Collector,
    rng: rand_pcg::Pcg64Mcg,
    updates: u64,
    /// The exploration noise ε in use and the steps it has been held.
    explore_eps: Vec<f32>,
    held: u64,
    s: Scratch,
}

impl SacRun {
    pub fn new(agent: Sac, env: &EnvMaker, total_timesteps: u64, seed: u64) -> Result<Self, LearnError> {
        let collector = Collector::new(env, agent.cfg.buffer_size, total_timesteps, seed)?;
        let (d, a, b) = (agent.obs_dim, agent.act_dim, agent.cfg.batch_size);
        if collector.obs_dim() != d || collector.act_dim() != a {
            return Err(LearnError::Config(format!("{}: spaces do not match the agent", env.config())));
        }
        let sample = SquashedSample::zeros(a);
        let team = agent.team.clone();
        let with_team = |mut ws: Workspace<f32>| {
            ws.set_team(team.clone());
            ws
        };
        let s = Scratch {
            ws_pi: with_team(agent.actor.workspace(b)),
            ws_next: with_team(agent.actor.workspace(b)),
            ws1: agent.actor.workspace(1),
            idx: vec![0; b],
            obs: vec![0.0; b * d],
            act: vec![0.0; b * a],
            next: vec![0.0; b * d],
            eps: vec![0.0; a],
            pi: vec![sample.clone(); b],
            next_pi: vec![sample; b],
            x: vec![0.0; b * (d + a)],
            x_pi: vec![0.0; b * (d + a)],
            x_next: vec![0.0; b * (d + a)],
            a_pi: vec![0.0; b * a],
            a_next: vec![0.0; b * a],
            y: vec![0.0; b],
            d_out: vec![0.0; b * 2 * a],
            d_action: vec![0.0; a],
            grads: vec![0.0; agent.actor.num_params()],
            unit: vec![0.0; a],
            executed: vec![0.0; a],
        };
        Ok(SacRun {
            agent,
            collector,
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x5AC),
            updates: 0,
            explore_eps: vec![0.0; a],
            held: 0,
            s,
        })
    }
    pub fn finished(&self) -> bool {
        self.collector.finished()
    }
    /// Fills the replay buffer with `n` uniformly random transitions (benchmarks).
    pub fn fill_random(&mut self, n: usize) -> Result<(), LearnError> {
        self.collector.fill_random(&mut self.rng, n)
    }
    /// Runs `n` gradient steps on the current buffer (benchmarks); returns their floating-point work.
    pub fn train_steps(&mut self, n: usize) -> Result<f64, LearnError> {
        let mut stats = Default::default();
        let mut flops = 0.0;
        for _ in 0..n {
            self.gradient_step(&mut stats)?;
            flops += self.agent.update_flops(self.agent.cfg.batch_size);
        }
        Ok(flops)
    }

    pub fn timesteps(&self) -> u64 {
        self.collector.t
    }
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.agent.save(ck)?;
        self.collector.save(ck)?;
        ck.put_json("sac_run", &(&self.rng, self.updates, &self.explore_eps, self.held))
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        self.agent.load(ck)?;
        self.collector.load(ck)?;
        (self.rng, self.updates, self.explore_eps, self.held) = ck.json("sac_run")?;
        Ok(())
    }

    /// Steps the environment to the next multiple of `train_freq` (or the end), then trains if
    /// learning has started.
    pub fn iterate(&mut self) -> Result<Option<SacStats>, LearnError> {
        self.iterate_with(&mut NoHook)
    }

    /// [`SacRun::iterate`] with `hook` choosing the executed actions (the proposal is what the
    /// replay buffer stores, with the environment's reward); a replaced step counts as an
    /// intervention of the run.
    pub fn iterate_with(&mut self, hook: &mut dyn StepHook) -> Result<Option<SacStats>, LearnError> {
        let c = self.agent.cfg.clone();
        let a = self.agent.act_dim;
        if let Some(risk) = &mut self.agent.risk {
            // Offline pre-training of the safety critic, before the first environment step.
            while risk.pretrain_left > 0 {
                risk.train(&self.agent.actor, &mut self.rng)?;
                risk.pretrain_left -= 1;
            }
        }
        loop {
            let t = self.collector.t;
            let sampling = self.agent.risk.as_ref().is_some_and(|r| r.sampler.is_some());
            if sampling {
                // SQRL: the (pre-trained) policy filtered by the critic, from the first step.
                let y = self.agent.actor.forward(&mut self.s.ws1, &self.collector.obs)?;
                let (mean, log_std) = y.split_at(a);
                let risk = self.agent.risk.as_mut().ok_or_else(|| LearnError::Io("no safety critic".into()))?;
                let mut sampler = risk.sampler.take().ok_or_else(|| LearnError::Io("no sampler".into()))?;
                let obs = &self.collector.obs;
                let mut q = |x: &[f32], n: usize, out: &mut [f32]| -> Result<(), LearnError> {
                    risk.eval(x, n)?;
                    out[..n].copy_from_slice(&risk.risk[..n]);
                    Ok(())
                };
                let r = sampler.choose(obs, mean, log_std, &mut self.rng, &mut q, &mut self.s.unit);
                risk.sampler = Some(sampler);
                r?;
            } else if t < c.learning_starts {
                Collector::random_action(&mut self.rng, &mut self.s.unit);
            } else {
                // A stochastic action from the current policy (its noise held `noise_repeat` steps).
                let y = self.agent.actor.forward(&mut self.s.ws1, &self.collector.obs)?;
                if self.held.is_multiple_of(c.noise_repeat) {
                    self.explore_eps.iter_mut().for_each(|e| *e = trustrl_nn::normal(&mut self.rng) as f32);
                }
                self.held += 1;
                let mut smp = std::mem::take(&mut self.s.pi[0]);
                SquashedGaussian::forward(&y[..a], &y[a..], &self.explore_eps, &mut smp);
                self.s.unit.copy_from_slice(&smp.action);
                self.s.pi[0] = smp;
            }
            let replaced = hook.choose(&self.agent, &self.collector.obs, &self.s.unit, &mut self.s.executed)?;
            let executed = if replaced { &self.s.executed } else { &self.s.unit };
            let done = self.collector.step_with(executed, &self.s.unit)?;
            self.collector.stepper.book.interventions += replaced as u64;
            hook.observed(&self.agent, &self.collector, executed)?;
            if let Some(risk) = self.agent.risk.as_mut().filter(|r| !r.frozen) {
                // The transition just stored (the ring's newest row), into the critic's buffer.
                let buf = &self.collector.buf;
                let k = ((self.collector.t - 1) % buf.capacity() as u64) as usize;
                let (d, sc) = (self.agent.obs_dim, &mut self.s);
                buf.gather(&[k], &mut sc.obs[..d], &mut sc.act[..a], &mut sc.next[..d]);
                let (cost, term) = (buf.cost(k), buf.flags(k).terminated);
                risk.buffer.push(&sc.obs[..d], &sc.act[..a], cost, &sc.next[..d], term)?;
            }
            if done {
                self.held = 0;
            }
            let t = self.collector.t;
            if t.is_multiple_of(c.train_freq) || self.collector.finished() {
                break;
            }
        }
        let t = self.collector.t;
        if !t.is_multiple_of(c.train_freq) || t <= c.learning_starts {
            return Ok(None);
        }
        let t_update = std::time::Instant::now();
        let mut stats = SacStats { timesteps: t, gradient_steps: c.gradient_steps, ..Default::default() };
        for _ in 0..c.gradient_steps {
            self.gradient_step(&mut stats)?;
        }
        let n = c.gradient_steps.max(1) as f64;
        stats.actor_loss /= n;
        stats.critic_loss /= n;
        stats.ent_coef_loss /= n;
        stats.ent_coef = self.agent.ent_coef();
        (stats.episode_return, stats.episode_cost, stats.episodes) = self.collector.take_finished();
        stats.cumulative_cost = self.collector.training_cost();
        (stats.lambda, stats.cost_critic_loss) = (f64::NAN, f64::NAN);
        if let Some(cost) = &mut self.agent.cost {
            if stats.episodes > 0 {
                cost.multiplier.update(stats.episode_cost)?;
            }
            stats.lambda = cost.multiplier.lambda();
            stats.cost_critic_loss = cost.critic.loss;
        }
        (stats.risk_multiplier, stats.risk_loss, stats.mean_risk) = match &self.agent.risk {
            // A frozen critic has no loss of its own (and none in a resumed run's memory).
            Some(r) if r.frozen => (r.multiplier.value(), f64::NAN, f64::NAN),
            Some(r) => (r.multiplier.value(), r.critic.loss, r.critic.mean_risk),
            None => (f64::NAN, f64::NAN, f64::NAN),
        };
        stats.update_seconds = t_update.elapsed().as_secs_f64();
        stats.update_flops = c.gradient_steps as f64 * self.agent.update_flops(c.batch_size);
        Ok(Some(stats))
    }

    fn gradient_step(&mut self, stats: &mut SacStats) -> Result<(), LearnError> {
        let agent = &mut self.agent;
        let s = &mut self.s;
        let c = &agent.cfg;
        let (d, a, b) = (agent.obs_dim, agent.act_dim, c.batch_size);
        let buf = &self.collector.buf;
        buf.sample(&mut self.rng, &mut s.idx);
        buf.gather(&s.idx, &mut s.obs, &mut s.act, &mut s.next);

        // The actor's passes on s and s' side by side (the noise is drawn after both, in the same
        // order as one after the other, so the result does not depend on the threads).
        let team = agent.team.as_deref();
        let actor = &agent.actor;
        let (pi, next) = trustrl_nn::join(
            team,
            || actor.forward(&mut s.ws_pi, &s.obs).map(|_| ()),
            || actor.forward(&mut s.ws_next, &s.next).map(|_| ()),
        );
        pi?;
        next?;
        // 1. a_π ~ π(·|s), and α.
        let out = s.ws_pi.output();
        let mut mean_logp = 0.0f64;
        for j in 0..b {
            s.eps.iter_mut().for_each(|e| *e = trustrl_nn::normal(&mut self.rng) as f32);
            let row = &out[j * 2 * a..(j + 1) * 2 * a];
            SquashedGaussian::forward(&row[..a], &row[a..], &s.eps, &mut s.pi[j]);
            s.a_pi[j * a..(j + 1) * a].copy_from_slice(&s.pi[j].action);
            mean_logp += s.pi[j].log_prob as f64 / b as f64;
        }
        let alpha = agent.ent_coef();
        if c.ent_coef.is_none() {
            // ∂/∂log α of −log α · (log π + H̄), averaged over the batch.
            let g = -(mean_logp + agent.target_entropy);
            stats.ent_coef_loss += -(agent.log_alpha[0] as f64) * (mean_logp + agent.target_entropy);
            agent.adam_alpha.step(&mut agent.log_alpha, &[g as f32]);
        }
        // 2. Soft targets from a' ~ π(·|s').
        let out_next = s.ws_next.output();
        for j in 0..b {
            s.eps.iter_mut().for_each(|e| *e = trustrl_nn::normal(&mut self.rng) as f32);
            let row = &out_next[j * 2 * a..(j + 1) * 2 * a];
            SquashedGaussian::forward(&row[..a], &row[a..], &s.eps, &mut s.next_pi[j]);
            s.a_next[j * a..(j + 1) * a].copy_from_slice(&s.next_pi[j].action);
        }
        critic_input(&s.next, &s.a_next, d, a, &mut s.x_next);
        critic_input(&s.obs, &s.act, d, a, &mut s.x);
        critic_input(&s.obs, &s.a_pi, d, a, &mut s.x_pi);
        let x_next = &s.x_next;
        for_each_critic(&mut agent.critics, team, |cr| cr.target_q(x_next))?;
        // RCPO: λ·Q_risk(s, a) of the batch's actions comes off the reward; λ's step follows.
        let mut risk_penalty = 0.0f32;
        if let Some(risk) = agent.risk.as_mut().filter(|r| r.mode == RiskUse::TargetPenalty) {
            risk.eval(&s.x, b)?;
            risk_penalty = risk.multiplier.value() as f32;
            let mean = risk.risk[..b].iter().map(|&q| q as f64).sum::<f64>() / b as f64;
            risk.multiplier.step(risk.critic.cfg.eps_risk, mean);
        }
        let risk_rows = agent.risk.as_ref().map(|r| &r.risk[..]);
        let (q0, q1) = (&agent.critics[0].q_next, &agent.critics[1].q_next);
        let penalty = c.cost_penalty as f32;
        for j in 0..b {
            let (mut r, term) = buf.reward_terminated(s.idx[j]);
            // RP: skipped at 0 so that plain SAC's arithmetic is untouched.
            if penalty > 0.0 {
                r -= penalty * buf.cost(s.idx[j]);
            }
            if risk_penalty > 0.0 {
                r -= risk_penalty * risk_rows.map_or(0.0, |q| q[j]);
            }
            let v_next = q0[j].min(q1[j]) - alpha as f32 * s.next_pi[j].log_prob;
            s.y[j] = r + if term { 0.0 } else { c.gamma as f32 * v_next };
        }
        // 3–4 (critic side). Each critic: its TD step, then Q(s, a_π) and ∂Q/∂a_π for the actor.
        let (x, y, x_pi) = (&s.x, &s.y, &s.x_pi);
        for_each_critic(&mut agent.critics, team, |cr| {
            cr.update(x, y, 0.5)?;
            cr.q_and_input_grad(x_pi)
        })?;
        stats.critic_loss += 0.5 * agent.critics.iter().map(|cr| cr.loss).sum::<f64>();
        // SAC-Lag: the cost critic's TD step toward c + γ(1 − terminated)·Q'_c(s', a'), then
        // Q_c(s, a_π) and its action gradient.
        let mut lambda = 0.0f32;
        if let Some(cost) = &mut agent.cost {
            cost.critic.target_q(&s.x_next)?;
            for j in 0..b {
                let (_, term) = buf.reward_terminated(s.idx[j]);
                let next = if term { 0.0 } else { c.gamma as f32 * cost.critic.q_next[j] };
                cost.y[j] = buf.cost(s.idx[j]) + next;
            }
            cost.critic.update(&s.x, &cost.y, 0.5)?;
            cost.critic.q_and_input_grad(&s.x_pi)?;
            lambda = cost.multiplier.lambda() as f32;
        }
        // LR / SQRL: Q_risk(s, a_π) and its action gradient for the actor's `ν·(Q_risk − ε)`.
        let mut nu = None;
        if let Some(risk) = agent.risk.as_mut().filter(|r| r.mode == RiskUse::Lagrangian) {
            risk.eval(&s.x_pi, b)?;
            nu = Some((risk.multiplier.value() as f32, risk.critic.cfg.eps_risk as f32));
        }
        let risk_pi = agent.risk.as_ref().map(|r| (&r.risk[..], &r.d_risk[..]));
        // 4. Actor: α log π(a_π|s) − min_j Q_j(s, a_π) (+ λ·Q_c(s, a_π), all over 1 + λ), mean
        // over the batch.
        let (c0, c1) = (&agent.critics[0], &agent.critics[1]);
        let qc = agent.cost.as_ref().map(|cost| &cost.critic);
        let mut actor_loss = 0.0f64;
        s.d_out.fill(0.0);
        let inv_b = 1.0 / b as f32;
        let scale = 1.0 / (1.0 + lambda);
        for j in 0..b {
            let k = if c1.q_pi[j] < c0.q_pi[j] { c1 } else { c0 };
            let row = &k.dq_dx[j * (d + a) + d..(j + 1) * (d + a)];
            match qc {
                None => {
                    actor_loss += (alpha as f32 * s.pi[j].log_prob - k.q_pi[j]) as f64 / b as f64;
                    s.d_action.iter_mut().zip(row).for_each(|(g, &dq)| *g = -dq * inv_b);
                }
                Some(qc) => {
                    let l = (alpha as f32 * s.pi[j].log_prob - k.q_pi[j] + lambda * qc.q_pi[j]) * scale;
                    actor_loss += l as f64 / b as f64;
                    let row_c = &qc.dq_dx[j * (d + a) + d..(j + 1) * (d + a)];
                    for ((g, &dq), &dqc) in s.d_action.iter_mut().zip(row).zip(row_c) {
                        *g = (-dq + lambda * dqc) * scale * inv_b;
                    }
                }
            }
            if let (Some((nu, eps)), Some((q, dq))) = (nu, risk_pi) {
                actor_loss += (nu * (q[j] - eps)) as f64 / b as f64;
                let row = &dq[j * a..(j + 1) * a];
                s.d_action.iter_mut().zip(row).for_each(|(g, &d)| *g += nu * d * inv_b);
            }
            let (dm, ds) = s.d_out[j * 2 * a..(j + 1) * 2 * a].split_at_mut(a);
            let alpha_coef = if qc.is_some() { alpha as f32 * scale } else { alpha as f32 };
            SquashedGaussian::backward(&s.pi[j], alpha_coef * inv_b, &s.d_action, dm, ds);
        }
        stats.actor_loss += actor_loss;
        agent.actor.backward(&mut s.ws_pi, &s.d_out, Some(&mut s.grads), None)?;
        agent.adam_actor.step_on(team, &mut agent.actor.params, &s.grads);
        if let Some(risk) = agent.risk.as_mut() {
            if risk.mode == RiskUse::Lagrangian {
                // ν's step on `log ν · (ε − Q_risk(s, a_π))`, with the Q_risk of before the actor's step.
                let mean = risk.risk[..b].iter().map(|&q| q as f64).sum::<f64>() / b as f64;
                risk.multiplier.step(risk.critic.cfg.eps_risk, mean);
            }
            if !risk.frozen {
                // One online step of the safety critic per gradient step, a' from the updated actor.
                risk.train(&agent.actor, &mut self.rng)?;
            }
        }
        // 5. Targets.
        self.updates += 1;
        if self.updates.is_multiple_of(c.target_update_interval as u64) {
            // Each critic's target on the thread that updated it, where its weights are cached.
            for_each_critic(&mut agent.critics, team, |cr| {
                cr.polyak(c.tau);
                Ok(())
            })?;
            if let Some(cost) = &mut agent.cost {
                cost.critic.polyak(c.tau);
            }
        }
        Ok(())
    }
}
impl Learner for SacRun {
    forward_learner!(collector.stepper);
    fn columns(&self) -> &'static [Column] {
        const C: &[Column] = &[
            guarded("actor_loss"),
            guarded("critic_loss"),
            guarded("ent_coef"),
            guarded("ent_coef_loss"),
            free("lambda"),
            free("cost_critic_loss"),
        ];
        const RISK: &[Column] = &[
            guarded("actor_loss"),
            guarded("critic_loss"),
            guarded("ent_coef"),
            guarded("ent_coef_loss"),
            free("lambda"),
            free("cost_critic_loss"),
            guarded("risk_multiplier"),
            free("risk_loss"),
            free("mean_risk"),
        ];
        if self.agent.risk.is_some() {
            RISK
        } else {
            C
        }
    }
    fn advance(&mut self) -> Result<Option<Report>, LearnError> {
        let Some(s) = self.iterate()? else { return Ok(None) };
        if self.agent.cost.is_some() && !s.lambda.is_finite() {
            return Err(LearnError::Diverged { quantity: "lambda".into(), step: s.timesteps });
        }
        Ok(Some(Report {
            episodes: Finished { mean_return: s.episode_return, mean_cost: s.episode_cost, count: s.episodes },
            values: if self.agent.risk.is_some() {
                vec![
                    s.actor_loss,
                    s.critic_loss,
                    s.ent_coef,
                    s.ent_coef_loss,
                    s.lambda,
                    s.cost_critic_loss,
                    s.risk_multiplier,
                    s.risk_loss,
                    s.mean_risk,
                ]
            } else {
                vec![s.actor_loss, s.critic_loss, s.ent_coef, s.ent_coef_loss, s.lambda, s.cost_critic_loss]
            },
            gradient_steps: s.gradient_steps,
            update_seconds: s.update_seconds,
            update_flops: s.update_flops,
        }))
    }
    fn planned_timesteps(&self) -> u64 {
        self.collector.total_timesteps
    }
    fn greedy(&self) -> Greedy<'_> {
        let scale = &self.collector.scale;
        tanh_policy(crate::export::first_outputs(&self.agent.actor, scale.dim()), scale)
    }
    fn nonfinite_parameter(&self) -> Option<&'static str> {
        let a = &self.agent;
        let cost = a.cost.iter().map(|c| ("cost critic parameters", &c.critic.net.params[..]));
        let risk = a
            .risk
            .iter()
            .flat_map(|r| r.critic.critics.iter().map(|c| ("safety critic parameters", &c.net.params[..])));
        let nu = a.risk.iter().map(|r| ("risk multiplier", r.multiplier.log_value()));
        crate::offpolicy::nonfinite_actor_critics(&a.actor.params, &a.critics, cost.chain(risk).chain(nu))
    }
    fn constraint(&self) -> Option<(f64, f64)> {
        self.agent.cost.as_ref().map(|c| (c.multiplier.cost_limit(), c.multiplier.lambda()))
    }
}
