//! Proximal Policy Optimization (Schulman et al. 2017, "Proximal Policy Optimization Algorithms"),
//! for discrete actions (categorical head) and continuous ones (diagonal Gaussian with a
//! state-independent log-std, actions clipped to the space when stepping, as SB3), following Stable-Baselines3's PPO and CleanRL's `ppo.py`: vectorized
//! rollouts, GAE, clipped surrogate objective, optional value clipping, per-minibatch advantage
//! normalization, entropy bonus, minibatch epochs, optional target-KL early stop, linear annealing of
//! learning rate and clip range, separate actor and critic MLPs with orthogonal initialization.
//!
//! Truncated episodes are bootstrapped (`r += γ·V(final_obs)`), terminated ones are not.
//!
//! # Action masks
//! Where the environment gives an action mask (`Info::action_mask`: Taxi's, a shield's in `prune`
//! mode), the categorical head is SB3-contrib's `MaskablePPO` (Huang & Ontañón 2022, "A Closer Look
//! at Invalid Action Masking in Policy Gradient Algorithms"): disallowed logits are −∞ when acting
//! and in the update (each row keeps its observation's mask), so they are never sampled and the
//! ratio, entropy and gradients are those of the distribution over the allowed actions; the
//! greedy policy takes the masked argmax and is exported with `"action_mask": true`. Departure: if
//! a safety layer executes an action the row's mask disallows and the learner learns from the
//! executed action, that row's mask admits it (else its probability would be 0). Unmasked runs
//! are bit for bit as before masks existed.
//!
//! # Constrained PPO
//! [`Ppo::with_cost`] adds a [`CostPart`]: a cost critic `V_c` (trained on cost GAE returns, costs
//! bootstrapped on truncation like rewards) and a [`Multiplier`] fed the mean cost of the episodes
//! that ended in each rollout, before the update (OmniSafe's order). λ enters by [`Penalty`]:
//! - [`Penalty::Advantage`] — PPO-Lag (Ray, Achiam & Amodei 2019; OmniSafe's `PPOLag`) with a
//!   [`crate::constrained::lagrange::Lagrange`] multiplier, PPO-PID-Lag (Stooke et al. 2020) with a
//!   [`crate::constrained::lagrange::PidLagrangian`]: the surrogate uses `(A_r − λ·A_c)/(1 + λ)`, `A_r`
//!   standardized and `A_c` centred over the whole rollout (OmniSafe's buffer), no per-minibatch
//!   re-normalization (it would undo the `1/(1 + λ)` scale);
//! - [`Penalty::Reward`] — RCPO (Tessler, Mankowitz & Mannor 2019): rewards are penalized,
//!   `r − λ·c`, before GAE; run λ with a small step size so that it moves slowest.

use crate::collect::{Finished, Stepper, StepperState};
use crate::config::{Keys, LEARNING_RATE, MAX_PER_UNIT, NON_NEGATIVE, POSITIVE, SMOOTHING, UNIT};
use crate::constrained::lagrange::Multiplier;
use crate::distributions::{Categorical, DiagGaussian, ALL_ACTIONS};
use crate::export::ActionHead;
use crate::nets::tanh_orthogonal;
use crate::onpolicy::gae::gae;
use crate::policy::Policy;
use crate::runner::checkpoint::{load_optimizer, put_optimizer, Checkpoint};
use crate::runner::{forward_learner, free, guarded, nonfinite, Column, Greedy, Learner, Report};
use crate::schedule::Schedule;
use crate::LearnError;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::ops::Bound::{Excluded, Included, Unbounded};
use trustrl_env::vector::VecActions;
use trustrl_env::wrappers::{ObsNormStats, RunningMeanStd};
use trustrl_env::{ActionRef, EnvMaker};
use trustrl_nn::{Adam, Mlp, Optimizer, RmsProp, Workspace};

/// The optimizer of an on-policy learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OptimizerKind {
    #[default]
    Adam,
    /// PyTorch's RMSprop (α = `rmsprop_alpha`, eps = `adam_eps`), as SB3's A2C.
    Rmsprop,
}

/// PPO hyperparameters. Defaults are Stable-Baselines3's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Environment copies stepped in parallel, in [1, 4096]; default 1.
    pub n_envs: usize,
    /// Steps per copy per rollout, at least 1, with `n_envs × n_steps` at most 2^24; default 2048.
    pub n_steps: usize,
    /// Minibatch size, in [1, n_envs × n_steps]; default 64.
    pub batch_size: usize,
    /// Passes over each rollout, in [1, 10,000]; default 10.
    pub n_epochs: usize,
    /// Discount factor, in [0, 1]; default 0.99.
    pub gamma: f64,
    /// GAE λ, in [0, 1]; default 0.95.
    pub gae_lambda: f64,
    /// Adam learning rate, > 0 (finite); default 3e-4.
    pub learning_rate: f64,
    /// Learning-rate schedule; default constant.
    pub learning_rate_schedule: Schedule,
    /// Optimizer epsilon, in (0, 1e6]; default 1e-5 (SB3's PPO and A2C).
    pub adam_eps: f64,
    /// Clip range ε of the surrogate objective, any finite value > 0 (a huge one disables
    /// clipping, as A2C runs); default 0.2.
    pub clip_range: f64,
    /// Clip-range schedule; default constant.
    pub clip_range_schedule: Schedule,
    /// Clip range of the value update around the old values, in (0, 1e6]; default none.
    pub clip_range_vf: Option<f64>,
    /// Entropy bonus coefficient, in [0, 1e6]; default 0.
    pub ent_coef: f64,
    /// Value-loss coefficient, in [0, 1e6]; default 0.5.
    pub vf_coef: f64,
    /// Global gradient-norm clip, in (0, 1e6]; default 0.5.
    pub max_grad_norm: f64,
    /// Normalize advantages per minibatch; default true.
    pub normalize_advantage: bool,
    /// Stop an update's epochs early when the approximate KL exceeds 1.5× this, in (0, 1e6];
    /// default none.
    pub target_kl: Option<f64>,
    /// Hidden layer widths of both actor and critic (tanh); each in [1, 65536], at most 64 layers,
    /// 2^26 weights between them and 2^28 activations per minibatch; default [64, 64].
    pub hidden: Vec<usize>,
    /// Optimizer; default adam.
    pub optimizer: OptimizerKind,
    /// RMSprop's smoothing constant when `optimizer = "rmsprop"`, in [0, 1); default 0.99.
    pub rmsprop_alpha: f64,
    /// Normalize observations with running statistics shared by all copies (SB3's `VecNormalize`,
    /// the zoo's `normalize: true`); exported with the policy. Default false.
    pub normalize_obs: bool,
    /// Scale rewards by the running std of the discounted return (`VecNormalize`); default false.
    pub normalize_reward: bool,
    /// Clip of normalized observations and rewards, in (0, 1e6]; default 10.
    pub normalize_clip: f64,
    /// Initial log-std of the Gaussian head (continuous actions), in [-20, 20]; default 0.
    pub log_std_init: f64,
    /// Constrained learners (PPO-Lag, PPO-PID-Lag): scale the cost advantages to unit standard
    /// deviation as well as centring them, so that λ weighs cost against reward in like units;
    /// default false (OmniSafe centres `A_c` only).
    pub standardize_cost_advantage: bool,
    /// Threads of an update, the caller included, in [1, 64]; default 2. With two or more, the
    /// actor's and the critic's forward, backward and optimizer steps run side by side, and large
    /// products are split further. Results are bitwise the same for every value.
    pub threads: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            n_envs: 1,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            learning_rate: 3e-4,
            learning_rate_schedule: Schedule::Constant,
            adam_eps: 1e-5,
            clip_range: 0.2,
            clip_range_schedule: Schedule::Constant,
            clip_range_vf: None,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            normalize_advantage: true,
            target_kl: None,
            hidden: vec![64, 64],
            optimizer: OptimizerKind::Adam,
            rmsprop_alpha: 0.99,
            normalize_obs: false,
            normalize_reward: false,
            normalize_clip: 10.0,
            log_std_init: 0.0,
            standardize_cost_advantage: false,
            threads: 2,
        }
    }
}

impl PpoConfig {
    /// Checks every setting; errors name the key (`ppo.gamma`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("ppo");
        let m = k.rollout(self.n_envs, self.n_steps)?;
        k.int_note("batch_size", self.batch_size as u64, 1..=m, " (at most n_envs × n_steps)")?;
        k.int("n_epochs", self.n_epochs as u64, 1..=MAX_PER_UNIT)?;
        k.float("gamma", self.gamma, UNIT)?;
        k.float("gae_lambda", self.gae_lambda, UNIT)?;
        k.float("learning_rate", self.learning_rate, LEARNING_RATE)?;
        k.float("adam_eps", self.adam_eps, POSITIVE)?;
        k.float("clip_range", self.clip_range, (Excluded(0.0), Unbounded))?;
        // A negative value clip would make `clamp` panic; 0 freezes the critic.
        k.opt_float("clip_range_vf", self.clip_range_vf, POSITIVE)?;
        k.float("ent_coef", self.ent_coef, NON_NEGATIVE)?;
        k.float("vf_coef", self.vf_coef, NON_NEGATIVE)?;
        k.float("max_grad_norm", self.max_grad_norm, POSITIVE)?;
        k.opt_float("target_kl", self.target_kl, POSITIVE)?;
        k.int("threads", self.threads as u64, 1..=crate::nets::MAX_THREADS)?;
        // The workspaces hold max(n_envs, batch_size) rows.
        k.network("hidden", &self.hidden, "batch_size", self.batch_size.max(self.n_envs) as u64)?;
        k.float("rmsprop_alpha", self.rmsprop_alpha, SMOOTHING)?;
        k.float("normalize_clip", self.normalize_clip, POSITIVE)?;
        k.float("log_std_init", self.log_std_init, (Included(-20.0), Included(20.0)))
    }
}

/// A2C hyperparameters (Mnih et al. 2016, synchronous): Stable-Baselines3's defaults. A2C is the
/// on-policy learner above with one full-batch gradient step per rollout: at ratio 1 the clipped
/// surrogate's gradient is exactly A2C's `−A·∇log π`, so it is run as that configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct A2cConfig {
    /// Environment copies, in [1, 4096]; default 1.
    pub n_envs: usize,
    /// Steps per copy per update (the n of n-step returns), at least 1, with `n_envs × n_steps` at
    /// most 2^24; default 5.
    pub n_steps: usize,
    /// Discount, in [0, 1]; default 0.99.
    pub gamma: f64,
    /// GAE λ (1 = n-step returns), in [0, 1]; default 1.
    pub gae_lambda: f64,
    /// Learning rate, > 0 (finite); default 7e-4.
    pub learning_rate: f64,
    /// Learning-rate schedule; default constant.
    pub learning_rate_schedule: Schedule,
    /// Entropy coefficient, in [0, 1e6]; default 0.
    pub ent_coef: f64,
    /// Value-loss coefficient, in [0, 1e6]; default 0.5.
    pub vf_coef: f64,
    /// Global gradient-norm clip, in (0, 1e6]; default 0.5.
    pub max_grad_norm: f64,
    /// RMSprop (true, SB3's default) or Adam; default true.
    pub use_rms_prop: bool,
    /// Optimizer epsilon, in (0, 1e6]; default 1e-5.
    pub rms_prop_eps: f64,
    /// Normalize advantages; default false.
    pub normalize_advantage: bool,
    /// Hidden widths of actor and critic (tanh), capped as [`PpoConfig::hidden`] (the batch is the
    /// whole rollout); default [64, 64].
    pub hidden: Vec<usize>,
    /// Threads of an update, in [1, 64], as [`PpoConfig::threads`]; default 2.
    pub threads: usize,
}

impl Default for A2cConfig {
    fn default() -> Self {
        A2cConfig {
            n_envs: 1,
            n_steps: 5,
            gamma: 0.99,
            gae_lambda: 1.0,
            learning_rate: 7e-4,
            learning_rate_schedule: Schedule::Constant,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            use_rms_prop: true,
            rms_prop_eps: 1e-5,
            normalize_advantage: false,
            hidden: vec![64, 64],
            threads: 2,
        }
    }
}

impl A2cConfig {
    /// Checks every setting; errors name the key (`a2c.gamma`). The on-policy configuration it
    /// becomes then validates too.
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("a2c");
        let m = k.rollout(self.n_envs, self.n_steps)?;
        k.float("gamma", self.gamma, UNIT)?;
        k.float("gae_lambda", self.gae_lambda, UNIT)?;
        k.float("learning_rate", self.learning_rate, LEARNING_RATE)?;
        k.float("ent_coef", self.ent_coef, NON_NEGATIVE)?;
        k.float("vf_coef", self.vf_coef, NON_NEGATIVE)?;
        k.float("max_grad_norm", self.max_grad_norm, POSITIVE)?;
        k.float("rms_prop_eps", self.rms_prop_eps, POSITIVE)?;
        k.int("threads", self.threads as u64, 1..=crate::nets::MAX_THREADS)?;
        k.network("hidden", &self.hidden, "n_steps", m)
    }

    /// The on-policy learner's configuration that is A2C.
    pub fn to_on_policy(&self) -> PpoConfig {
        PpoConfig {
            n_envs: self.n_envs,
            n_steps: self.n_steps,
            // Saturating: an unvalidated size then fails the PPO checks instead of overflowing.
            batch_size: self.n_envs.saturating_mul(self.n_steps),
            n_epochs: 1,
            gamma: self.gamma,
            gae_lambda: self.gae_lambda,
            learning_rate: self.learning_rate,
            learning_rate_schedule: self.learning_rate_schedule,
            adam_eps: self.rms_prop_eps,
            // One pass over fresh data: the ratio is 1, clipping never binds.
            clip_range: f64::MAX,
            clip_range_schedule: Schedule::Constant,
            clip_range_vf: None,
            ent_coef: self.ent_coef,
            vf_coef: self.vf_coef,
            max_grad_norm: self.max_grad_norm,
            normalize_advantage: self.normalize_advantage,
            target_kl: None,
            hidden: self.hidden.clone(),
            optimizer: if self.use_rms_prop { OptimizerKind::Rmsprop } else { OptimizerKind::Adam },
            rmsprop_alpha: 0.99,
            normalize_obs: false,
            normalize_reward: false,
            normalize_clip: 10.0,
            log_std_init: 0.0,
            standardize_cost_advantage: false,
            threads: self.threads,
        }
    }
}

/// Diagnostics of one PPO iteration (CleanRL's names).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PpoStats {
    pub timesteps: u64,
    pub iteration: usize,
    /// Gradient steps of this iteration's update, their wall-clock and their floating-point work.
    pub gradient_steps: usize,
    pub update_seconds: f64,
    pub update_flops: f64,
    pub learning_rate: f64,
    pub clip_range: f64,
    pub pg_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    /// The largest global gradient norm (before clipping) of the iteration's minibatches.
    pub grad_norm: f64,
    pub clip_frac: f64,
    pub explained_variance: f64,
    /// Mean return of the episodes finished in this rollout (NaN if none).
    pub episode_return: f64,
    pub episode_cost: f64,
    pub episodes: usize,
    /// Cost paid by every training step so far (what a robot would have suffered).
    pub cumulative_cost: f64,
    /// The multiplier after this iteration's update (NaN without a [`CostPart`]).
    pub lambda: f64,
    /// Mean squared error of the cost critic (NaN without a [`CostPart`]).
    pub cost_value_loss: f64,
}

/// How a constrained on-policy learner applies λ; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Penalty {
    /// PPO-Lag / PPO-PID-Lag: the advantage `(A_r − λ·A_c)/(1 + λ)`.
    Advantage,
    /// RCPO: the reward `r − λ·c`.
    Reward,
}

/// The constrained part of an on-policy learner: a cost critic with its optimizer, and the
/// multiplier that prices cost against reward.
pub struct CostPart {
    pub critic: Mlp<f32>,
    opt: Optimizer<f32>,
    pub multiplier: Multiplier,
    pub penalty: Penalty,
    ws: Workspace<f32>,
}

/// A PPO agent: actor (logits, or the Gaussian mean) and critic (value) MLPs with their optimizers.
pub struct Ppo {
    pub cfg: PpoConfig,
    pub actor: Mlp<f32>,
    pub critic: Mlp<f32>,
    opt_actor: Optimizer<f32>,
    opt_critic: Optimizer<f32>,
    obs_dim: usize,
    /// Number of discrete actions, or the action dimension of a Gaussian head.
    n_actions: usize,
    /// The Gaussian head for continuous actions (`None`: categorical).
    pub gaussian: Option<GaussianHead>,
    rng: rand_pcg::Pcg64Mcg,
    /// Observation statistics when `normalize_obs` (they belong to the policy: export them).
    pub obs_norm: Option<ObsNormStats>,
    /// Cost critic and multiplier of a constrained learner (`None`: plain PPO).
    pub cost: Option<CostPart>,
    /// The threads an update runs on (`None`: this one), from `cfg.threads`.
    team: Option<std::sync::Arc<trustrl_nn::Team>>,
}

/// The state-independent log-std of a continuous PPO policy, its optimizer, and the action bounds
/// the sampled actions are clipped to before stepping.
pub struct GaussianHead {
    pub log_std: Vec<f32>,
    opt: Optimizer<f32>,
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl Ppo {
    /// A discrete-action agent with `n_actions` actions.
    pub fn new(cfg: PpoConfig, obs_dim: usize, n_actions: usize, seed: u64) -> Result<Self, LearnError> {
        Self::build(cfg, obs_dim, n_actions, None, seed)
    }

    /// A continuous-action agent for a `Box` action space with bounds `low`, `high`.
    pub fn new_continuous(
        cfg: PpoConfig,
        obs_dim: usize,
        low: Vec<f32>,
        high: Vec<f32>,
        seed: u64,
    ) -> Result<Self, LearnError> {
        let n = low.len();
        Self::build(cfg, obs_dim, n, Some((low, high)), seed)
    }

    fn build(
        cfg: PpoConfig,
        obs_dim: usize,
        n_actions: usize,
        bounds: Option<(Vec<f32>, Vec<f32>)>,
        seed: u64,
    ) -> Result<Self, LearnError> {
        cfg.validate()?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        // SB3's gains: policy head 0.01, value head 1.
        let actor = tanh_orthogonal(obs_dim, &cfg.hidden, n_actions, 0.01, &mut rng)?;
        let critic = tanh_orthogonal(obs_dim, &cfg.hidden, 1, 1.0, &mut rng)?;
        let opt = |n: usize| optimizer(&cfg, n);
        let (opt_actor, opt_critic) = (opt(actor.num_params()), opt(critic.num_params()));
        let gaussian = bounds.map(|(low, high)| GaussianHead {
            log_std: vec![cfg.log_std_init as f32; n_actions],
            opt: opt(n_actions),
            low,
            high,
        });
        let obs_norm = cfg.normalize_obs.then(|| ObsNormStats {
            rms: RunningMeanStd::new(obs_dim, 1e-4),
            epsilon: 1e-8,
            clip: Some(cfg.normalize_clip),
        });
        let team = crate::nets::team(cfg.threads)?;
        Ok(Ppo {
            cfg,
            actor,
            critic,
            opt_actor,
            opt_critic,
            obs_dim,
            n_actions,
            gaussian,
            rng,
            obs_norm,
            cost: None,
            team,
        })
    }

    /// Makes this a constrained learner: adds a cost critic (initialized from its own stream of
    /// `seed`, so the policy and value networks are those of the unconstrained agent) and `multiplier`.
    pub fn with_cost(mut self, multiplier: Multiplier, penalty: Penalty, seed: u64) -> Result<Self, LearnError> {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0xC057_C057);
        let critic = tanh_orthogonal(self.obs_dim, &self.cfg.hidden, 1, 1.0, &mut rng)?;
        let opt = optimizer(&self.cfg, critic.num_params());
        let ws = critic.workspace(self.cfg.n_envs.max(self.cfg.batch_size));
        self.cost = Some(CostPart { critic, opt, multiplier, penalty, ws });
        Ok(self)
    }
}

fn optimizer(cfg: &PpoConfig, n: usize) -> Optimizer<f32> {
    match cfg.optimizer {
        OptimizerKind::Adam => {
            let mut o = Adam::new(n, cfg.learning_rate);
            o.eps = cfg.adam_eps;
            Optimizer::Adam(o)
        }
        OptimizerKind::Rmsprop => {
            let mut o = RmsProp::new(n, cfg.learning_rate);
            (o.alpha, o.eps) = (cfg.rmsprop_alpha, cfg.adam_eps);
            Optimizer::RmsProp(o)
        }
    }
}

impl Ppo {
    /// Trains on `env` for `total_timesteps`, calling `on_iteration` after every update; returns
    /// the trained agent.
    pub fn learn(
        self,
        env: &EnvMaker,
        total_timesteps: u64,
        seed: u64,
        mut on_iteration: impl FnMut(&PpoStats),
    ) -> Result<Self, LearnError> {
        let mut run = PpoRun::new(self, env, total_timesteps, seed)?;
        while !run.finished() {
            on_iteration(&run.iterate()?);
        }
        Ok(run.agent)
    }

    /// The Gaussian head and the sampling RNG, for a second player that samples its own actions
    /// between updates (RARL's adversary).
    pub(crate) fn head_and_rng(&mut self) -> (Option<&GaussianHead>, &mut rand_pcg::Pcg64Mcg) {
        (self.gaussian.as_ref(), &mut self.rng)
    }

    /// Writes the agent (weights, optimizer moments, sampling RNG, observation statistics).
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        ck.put_f32("actor", &self.actor.params);
        ck.put_f32("critic", &self.critic.params);
        put_optimizer(ck, "opt_actor", &self.opt_actor);
        put_optimizer(ck, "opt_critic", &self.opt_critic);
        if let Some(g) = &self.gaussian {
            ck.put_f32("log_std", &g.log_std);
            put_optimizer(ck, "opt_log_std", &g.opt);
        }
        if let Some(cp) = &self.cost {
            ck.put_f32("cost_critic", &cp.critic.params);
            put_optimizer(ck, "opt_cost_critic", &cp.opt);
            ck.put_json("ppo_multiplier", &cp.multiplier)?;
        }
        ck.put_json("ppo", &(&self.rng, &self.obs_norm))
    }

    /// Restores what [`Ppo::save`] wrote, into an agent built with the same configuration.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        ck.load_f32("actor", &mut self.actor.params)?;
        ck.load_f32("critic", &mut self.critic.params)?;
        load_optimizer(ck, "opt_actor", &mut self.opt_actor)?;
        load_optimizer(ck, "opt_critic", &mut self.opt_critic)?;
        if let Some(g) = &mut self.gaussian {
            ck.load_f32("log_std", &mut g.log_std)?;
            load_optimizer(ck, "opt_log_std", &mut g.opt)?;
        }
        if let Some(cp) = &mut self.cost {
            ck.load_f32("cost_critic", &mut cp.critic.params)?;
            load_optimizer(ck, "opt_cost_critic", &mut cp.opt)?;
            cp.multiplier = ck.json("ppo_multiplier")?;
        }
        (self.rng, self.obs_norm) = ck.json("ppo")?;
        Ok(())
    }
    /// The clipped-surrogate update on one rollout's rows (what [`PpoRun::iterate`] runs after
    /// GAE); an adversary's own rollout goes through it too ([`crate::onpolicy::adversarial`]).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn update(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        masks: &[u64],
        logp_old: &[f32],
        values_old: &[f32],
        adv: &[f32],
        ret: &[f32],
        cost_ret: &[f32],
        clip: f32,
        ws_a: &mut Workspace<f32>,
        ws_c: &mut Workspace<f32>,
    ) -> Result<PpoStats, LearnError> {
        let c = self.cfg.clone();
        let (d, na, b) = (self.obs_dim, self.n_actions, c.batch_size);
        // Actions are stored as floats: an index (width 1) or a vector (width na).
        let aw = if self.gaussian.is_some() { na } else { 1 };
        let m = actions.len() / aw;
        let mut g_log_std = vec![0.0f32; if self.gaussian.is_some() { na } else { 0 }];
        let mut idx: Vec<usize> = (0..m).collect();
        let (mut mb_obs, mut mb_adv) = (vec![0.0f32; b * d], vec![0.0f32; b]);
        let mut dlogits = vec![0.0f32; b * na];
        let mut dv = vec![0.0f32; b];
        let mut g_actor = vec![0.0f32; self.actor.num_params()];
        let mut g_critic = vec![0.0f32; self.critic.num_params()];
        let mut g_cost = vec![0.0f32; self.cost.as_ref().map_or(0, |cp| cp.critic.num_params())];
        // A constrained learner's advantages arrive combined and scaled; re-normalizing them per
        // minibatch would undo the 1/(1 + λ).
        let minibatch_norm =
            c.normalize_advantage && !matches!(&self.cost, Some(cp) if cp.penalty == Penalty::Advantage);
        let mut lp = vec![0.0f32; na];
        let mut s = PpoStats::default();
        let mut count = 0.0;
        'epochs: for _ in 0..c.n_epochs {
            idx.shuffle(&mut self.rng);
            for chunk in idx.chunks(b) {
                let bs = chunk.len();
                for (j, &k) in chunk.iter().enumerate() {
                    mb_obs[j * d..(j + 1) * d].copy_from_slice(&obs[k * d..(k + 1) * d]);
                    mb_adv[j] = adv[k];
                }
                if minibatch_norm && bs > 1 {
                    let mean = mb_adv[..bs].iter().sum::<f32>() / bs as f32;
                    let var = mb_adv[..bs].iter().map(|a| (a - mean).powi(2)).sum::<f32>() / (bs - 1) as f32;
                    let std = var.sqrt() + 1e-8;
                    mb_adv[..bs].iter_mut().for_each(|a| *a = (*a - mean) / std);
                }
                // The actor's and the critic's halves are independent until the joint gradient
                // norm: with a team they run side by side (each network's arithmetic is its own,
                // so the results do not depend on it).
                let mb = &mb_obs[..bs * d];
                let (actor, critic, gaussian) = (&self.actor, &self.critic, &self.gaussian);
                let policy_half = || -> Result<_, LearnError> {
                    // Policy: clipped surrogate and entropy.
                    let logits = actor.forward(ws_a, mb)?;
                    dlogits[..bs * na].fill(0.0);
                    g_log_std.fill(0.0);
                    let (mut pg, mut ent, mut kl, mut clipped) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
                    for (j, &k) in chunk.iter().enumerate() {
                        let out = &logits[j * na..(j + 1) * na];
                        let logp = match gaussian {
                            None => {
                                Categorical::masked_log_probs(out, masks[k], &mut lp);
                                lp[actions[k] as usize]
                            }
                            Some(g) => DiagGaussian::log_prob(out, &g.log_std, &actions[k * aw..(k + 1) * aw]),
                        };
                        let log_ratio = logp - logp_old[k];
                        let ratio = log_ratio.exp();
                        let a = mb_adv[j];
                        let (l1, l2) = (-a * ratio, -a * ratio.clamp(1.0 - clip, 1.0 + clip));
                        pg += l1.max(l2) as f64;
                        // The unclipped term is active unless clipping binds.
                        let active = l1 >= l2 || (1.0 - clip..=1.0 + clip).contains(&ratio);
                        let coef_logp = if active { -a * ratio / bs as f32 } else { 0.0 };
                        kl += ((ratio - 1.0) - log_ratio) as f64;
                        clipped += f64::from(u8::from((ratio - 1.0).abs() > clip));
                        // loss = pg − ent_coef·H  ⇒ ∂loss/∂z = coef_logp·∂logp/∂z − ent_coef/bs·∂H/∂z
                        let coef_ent = -(c.ent_coef as f32) / bs as f32;
                        let dz = &mut dlogits[j * na..(j + 1) * na];
                        match gaussian {
                            None => {
                                ent += Categorical::entropy(&lp) as f64;
                                Categorical::backward(&lp, actions[k] as usize, coef_logp, coef_ent, dz);
                            }
                            Some(g) => {
                                ent += DiagGaussian::entropy(&g.log_std) as f64;
                                let a = &actions[k * aw..(k + 1) * aw];
                                DiagGaussian::backward(out, &g.log_std, a, coef_logp, coef_ent, dz, &mut g_log_std);
                            }
                        }
                    }
                    actor.backward(ws_a, &dlogits[..bs * na], Some(&mut g_actor), None)?;
                    let norms = (trustrl_nn::grad_norm(&g_actor), trustrl_nn::grad_norm(&g_log_std));
                    Ok((pg, ent, kl, clipped, norms))
                };
                let value_half = || -> Result<_, LearnError> {
                    // Value: MSE to the returns, optionally clipped around the old values.
                    let v = critic.forward(ws_c, mb)?;
                    let mut vloss = 0.0f64;
                    for (j, &k) in chunk.iter().enumerate() {
                        let (vp, r) = match c.clip_range_vf {
                            Some(cv) => {
                                let cv = cv as f32;
                                (values_old[k] + (v[j] - values_old[k]).clamp(-cv, cv), ret[k])
                            }
                            None => (v[j], ret[k]),
                        };
                        vloss += ((vp - r) as f64).powi(2);
                        let inside = c.clip_range_vf.is_none_or(|cv| (v[j] - values_old[k]).abs() <= cv as f32);
                        dv[j] = if inside { c.vf_coef as f32 * 2.0 * (vp - r) / bs as f32 } else { 0.0 };
                    }
                    critic.backward(ws_c, &dv[..bs], Some(&mut g_critic), None)?;
                    Ok((vloss, trustrl_nn::grad_norm(&g_critic)))
                };
                let (policy, value) = trustrl_nn::join(self.team.as_deref(), policy_half, value_half);
                let ((pg, ent, kl, clipped, (actor_norm, log_std_norm)), (vloss, critic_norm)) = (policy?, value?);
                // One global norm over both networks, as SB3 clips all policy parameters together.
                let norm = (actor_norm.powi(2) + critic_norm.powi(2) + log_std_norm.powi(2)).sqrt();
                s.grad_norm = crate::nets::worst_norm(s.grad_norm, norm);
                let f = (norm > c.max_grad_norm).then(|| (c.max_grad_norm / (norm + 1e-6)) as f32);
                let (opt_actor, opt_critic, gaussian) = (&mut self.opt_actor, &mut self.opt_critic, &mut self.gaussian);
                let (actor_params, critic_params) = (&mut self.actor.params, &mut self.critic.params);
                let step_actor = || {
                    if let Some(f) = f {
                        g_actor.iter_mut().chain(g_log_std.iter_mut()).for_each(|g| *g *= f);
                    }
                    opt_actor.step(actor_params, &g_actor);
                    if let Some(g) = gaussian {
                        g.opt.step(&mut g.log_std, &g_log_std);
                    }
                };
                let step_critic = || {
                    if let Some(f) = f {
                        g_critic.iter_mut().for_each(|g| *g *= f);
                    }
                    opt_critic.step(critic_params, &g_critic);
                };
                trustrl_nn::join(self.team.as_deref(), step_actor, step_critic);
                // Cost critic: MSE to the cost returns, its own optimizer and gradient clip.
                if let Some(cp) = &mut self.cost {
                    let vc = cp.critic.forward(&mut cp.ws, &mb_obs[..bs * d])?;
                    let mut closs = 0.0f64;
                    for (j, &k) in chunk.iter().enumerate() {
                        let e = vc[j] - cost_ret[k];
                        closs += (e as f64).powi(2);
                        dv[j] = 2.0 * e / bs as f32;
                    }
                    cp.critic.backward(&mut cp.ws, &dv[..bs], Some(&mut g_cost), None)?;
                    trustrl_nn::clip_grad_norm(&mut g_cost, c.max_grad_norm);
                    cp.opt.step(&mut cp.critic.params, &g_cost);
                    s.cost_value_loss += closs / bs as f64;
                    s.update_flops += cp.critic.train_flops(bs);
                }
                s.gradient_steps += 1;
                s.update_flops += self.actor.train_flops(bs) + self.critic.train_flops(bs);
                let bsf = bs as f64;
                s.pg_loss += pg / bsf;
                s.value_loss += vloss / bsf;
                s.entropy += ent / bsf;
                s.approx_kl += kl / bsf;
                s.clip_frac += clipped / bsf;
                count += 1.0;
                if let Some(tk) = c.target_kl {
                    if kl / bsf > 1.5 * tk {
                        break 'epochs;
                    }
                }
            }
        }
        let n = f64::max(count, 1.0);
        s.pg_loss /= n;
        s.value_loss /= n;
        s.entropy /= n;
        s.approx_kl /= n;
        s.clip_frac /= n;
        s.cost_value_loss = if self.cost.is_some() { s.cost_value_loss / n } else { f64::NAN };
        Ok(s)
    }

    /// The deterministic action (argmax of the logits over the actions `mask` allows, all where
    /// `None`) for one raw observation (normalized here with the frozen statistics when the agent
    /// normalizes).
    pub fn act(&self, ws: &mut Workspace<f32>, obs: &[f32], mask: Option<u64>) -> Result<usize, LearnError> {
        let mask = mask.unwrap_or(ALL_ACTIONS);
        match &self.obs_norm {
            Some(st) => {
                let mut o = obs.to_vec();
                st.normalize(&mut o);
                Ok(Categorical::masked_mode(self.actor.forward(ws, &o)?, mask))
            }
            None => Ok(Categorical::masked_mode(self.actor.forward(ws, obs)?, mask)),
        }
    }
}

/// A PPO training run in progress: the agent, its vector of environments and everything that
/// carries over from one iteration to the next (so that it can be checkpointed and resumed bit for
/// bit). [`Ppo::learn`] drives one to the end; [`PpoRun::iterate`] runs one rollout + update.
pub struct PpoRun {
    pub agent: Ppo,
    stepper: Stepper,
    /// What the policy sees next: the current observations, normalized when the agent normalizes.
    cur: Vec<f32>,
    /// Statistics of the discounted return, for reward normalization (VecNormalize's `ret_rms`).
    ret_rms: RunningMeanStd,
    disc_ret: Vec<f64>,
    total_timesteps: u64,
    iterations: u64,
    timesteps: u64,
    iteration: u64,
    buf: RolloutBuffers,
    /// Whether the environments have given an action mask (the greedy policy then declares that it
    /// takes one); from the current observations and every step since (not checkpointed).
    gave_masks: bool,
}

/// What acts beside a PPO run's policy at every rollout step: RARL's adversary
/// ([`crate::onpolicy::adversarial`]) sets the environments' disturbance inputs before each step
/// and books the step after it. Both calls get the run's stepper: before the step it holds the
/// observations the step acts on; after it, the step's rewards, flags and next observations.
/// The defaults do nothing; `()` is the hook of plain PPO.
pub trait RolloutHook {
    /// Before rollout step `t` (`0..n_steps`).
    fn before_step(&mut self, t: usize, stepper: &mut Stepper) -> Result<(), LearnError> {
        let _ = (t, stepper);
        Ok(())
    }
    /// After rollout step `t`.
    fn after_step(&mut self, t: usize, stepper: &Stepper) -> Result<(), LearnError> {
        let _ = (t, stepper);
        Ok(())
    }
}

impl RolloutHook for () {}

/// The rollout storage of one iteration (rewritten every iteration, so not checkpointed).
struct RolloutBuffers {
    obs: Vec<f32>,
    /// Sampled actions: indices (discrete) or unclipped Gaussian samples, `act_width` per row.
    actions: Vec<f32>,
    /// The discrete indices / clipped continuous actions of one step, as the environments take them.
    step_disc: Vec<usize>,
    step_cont: Vec<f32>,
    logp_old: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    adv: Vec<f32>,
    ret: Vec<f32>,
    /// Costs (bootstrapped on truncation), cost values, cost advantages and returns; empty
    /// without a cost part.
    costs: Vec<f32>,
    cost_values: Vec<f32>,
    cost_adv: Vec<f32>,
    cost_ret: Vec<f32>,
    disc_ret_f32: Vec<f32>,
    /// The action mask of each row's observation (all ones: none given), for masked updates.
    masks: Vec<u64>,
    /// This step's Gaussian means or logits, and categorical log-probabilities, a row per copy.
    step_out: Vec<f32>,
    step_lp: Vec<f32>,
    ws_a: Workspace<f32>,
    ws_c: Workspace<f32>,
}

/// The part of a [`PpoRun`] that is not the agent, for checkpoints.
#[derive(Serialize, Deserialize)]
struct PpoRunState {
    stepper: StepperState,
    cur: Vec<f32>,
    ret_rms: RunningMeanStd,
    disc_ret: Vec<f64>,
    total_timesteps: u64,
    timesteps: u64,
    iteration: u64,
}

impl PpoRun {
    /// Builds the environments and resets them with `seed` (copy `i` gets `seed + i`). Training
    /// runs whole rollouts of `n_envs × n_steps` until `total_timesteps` is reached (SB3's rule:
    /// the last rollout may pass it).
    pub fn new(mut agent: Ppo, env: &EnvMaker, total_timesteps: u64, seed: u64) -> Result<Self, LearnError> {
        let c = agent.cfg.clone();
        let (n, d) = (c.n_envs, agent.obs_dim);
        let spaces_match = match &agent.gaussian {
            None => env.action_space().as_discrete().map(|s| s.n) == Some(agent.n_actions),
            Some(_) => env.action_space().as_box().map(|b| b.dim()) == Some(agent.n_actions),
        };
        if !spaces_match || env.observation_space().flat_dim() != d {
            return Err(LearnError::Config(format!("{}: spaces do not match the agent", env.config())));
        }
        let m = crate::alloc::checked_len(n, c.n_steps, "ppo.n_envs × ppo.n_steps")?;
        let stepper = Stepper::new(env, n, seed)?;
        // The policy sees `cur`: the observations, normalized when asked (statistics updated with
        // every batch of observations, as VecNormalize does).
        let mut cur = stepper.obs().to_vec();
        if let Some(st) = &mut agent.obs_norm {
            st.rms.update_batch(&cur);
            cur.chunks_exact_mut(d).for_each(|o| st.normalize(o));
        }
        let mc = if agent.cost.is_some() { m } else { 0 };
        let act_width = if agent.gaussian.is_some() { agent.n_actions } else { 1 };
        let f32s = |len: usize, what: &str| crate::alloc::try_vec(len, 0.0f32, what);
        let rows = crate::alloc::checked_len(m, d, "the rollout's observations")?;
        let acts = crate::alloc::checked_len(m, act_width, "the rollout's actions")?;
        let buf = RolloutBuffers {
            obs: f32s(rows, "the rollout's observations")?,
            actions: f32s(acts, "the rollout's actions")?,
            step_disc: vec![0; n],
            step_cont: vec![0.0; n * agent.n_actions],
            logp_old: f32s(m, "the rollout")?,
            values: f32s(m, "the rollout")?,
            rewards: f32s(m, "the rollout")?,
            dones: crate::alloc::try_vec(m, false, "the rollout")?,
            masks: crate::alloc::try_vec(m, u64::MAX, "the rollout")?,
            adv: f32s(m, "the rollout")?,
            ret: f32s(m, "the rollout")?,
            costs: f32s(mc, "the rollout")?,
            cost_values: f32s(mc, "the rollout")?,
            cost_adv: f32s(mc, "the rollout")?,
            cost_ret: f32s(mc, "the rollout")?,
            disc_ret_f32: vec![0.0; n],
            step_out: vec![0.0; n * agent.n_actions],
            step_lp: vec![0.0; n * agent.n_actions],
            ws_a: agent.actor.workspace(n.max(c.batch_size)),
            ws_c: agent.critic.workspace(n.max(c.batch_size)),
        };
        Ok(PpoRun {
            agent,
            cur,
            ret_rms: RunningMeanStd::new(1, 1e-4),
            disc_ret: vec![0.0; n],
            total_timesteps,
            iterations: total_timesteps.div_ceil(m as u64).max(1),
            timesteps: 0,
            iteration: 0,
            gave_masks: crate::policy::gives_masks(&stepper),
            stepper,
            buf,
        })
    }

    /// Whether every iteration has run.
    pub fn finished(&self) -> bool {
        self.iteration >= self.iterations
    }
    /// Environment steps so far.
    pub fn timesteps(&self) -> u64 {
        self.timesteps
    }
    /// Environment steps the run will have taken when it finishes (whole rollouts).
    pub fn planned_timesteps(&self) -> u64 {
        self.iterations * (self.agent.cfg.n_envs * self.agent.cfg.n_steps) as u64
    }
    /// The training episodes so far.
    pub fn book(&self) -> &crate::collect::EpisodeBook {
        &self.stepper.book
    }
    /// The last rollout's observations and their action masks (all ones where the environment
    /// gives none), `n_steps × n_envs` rows, step-major.
    pub fn rollout_masks(&self) -> (&[f32], &[u64]) {
        (&self.buf.obs, &self.buf.masks)
    }

    /// Writes the run (agent included) into `ck`.
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.agent.save(ck)?;
        ck.put_json(
            "ppo_run",
            &PpoRunState {
                stepper: self.stepper.save()?,
                cur: self.cur.clone(),
                ret_rms: self.ret_rms.clone(),
                disc_ret: self.disc_ret.clone(),
                total_timesteps: self.total_timesteps,
                timesteps: self.timesteps,
                iteration: self.iteration,
            },
        )
    }

    /// Restores what [`PpoRun::save`] wrote into a run built with the same configuration.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        let s: PpoRunState = ck.json("ppo_run")?;
        if s.total_timesteps != self.total_timesteps || s.cur.len() != self.cur.len() {
            return Err(LearnError::Config(format!(
                "checkpoint of a run of {} steps with {} observation values; this run: {} steps, {}",
                s.total_timesteps,
                s.cur.len(),
                self.total_timesteps,
                self.cur.len()
            )));
        }
        self.agent.load(ck)?;
        self.stepper.load(s.stepper)?;
        self.gave_masks |= crate::policy::gives_masks(&self.stepper);
        (self.cur, self.ret_rms, self.disc_ret) = (s.cur, s.ret_rms, s.disc_ret);
        (self.timesteps, self.iteration) = (s.timesteps, s.iteration);
        Ok(())
    }

    /// One iteration: a rollout of `n_steps` per copy, GAE, and the clipped-surrogate update.
    pub fn iterate(&mut self) -> Result<PpoStats, LearnError> {
        self.iterate_with(&mut (), true)
    }

    /// [`PpoRun::iterate`] with `hook` acting beside the policy at every rollout step (RARL's
    /// adversary); with `learn` false the rollout runs and is counted but the agent is not
    /// updated (its opponent's turn to learn), and the loss columns are NaN.
    pub fn iterate_with(&mut self, hook: &mut dyn RolloutHook, learn: bool) -> Result<PpoStats, LearnError> {
        let agent = &mut self.agent;
        let c = agent.cfg.clone();
        let (n, t_max, d, na) = (c.n_envs, c.n_steps, agent.obs_dim, agent.n_actions);
        let m = n * t_max;
        let b = &mut self.buf;
        let venv = &mut self.stepper;
        self.iteration += 1;
        // ---- rollout ----
        // RCPO prices each step's cost into its reward with the λ of this rollout.
        let reward_penalty = match &agent.cost {
            Some(cp) if cp.penalty == Penalty::Reward => cp.multiplier.lambda(),
            _ => 0.0,
        };
        for t in 0..t_max {
            for (mask, m) in b.masks[t * n..(t + 1) * n].iter_mut().zip(venv.masks()) {
                *mask = m.unwrap_or(ALL_ACTIONS);
                self.gave_masks |= m.is_some();
            }
            let rows = &mut b.obs[t * n * d..(t + 1) * n * d];
            rows.copy_from_slice(&self.cur);
            let logits = agent.actor.forward(&mut b.ws_a, rows)?;
            for i in 0..n {
                let out = &logits[i * na..(i + 1) * na];
                let k = t * n + i;
                // Each row keeps what the executed action's log-probability needs, should a safety
                // layer replace the action and the learner learn from the executed one.
                match &agent.gaussian {
                    None => {
                        b.step_out[i * na..(i + 1) * na].copy_from_slice(out);
                        let lp = &mut b.step_lp[i * na..(i + 1) * na];
                        Categorical::masked_log_probs(out, b.masks[k], lp);
                        let a = Categorical::sample(lp, &mut agent.rng);
                        b.actions[k] = a as f32;
                        b.step_disc[i] = a;
                        b.logp_old[k] = lp[a];
                    }
                    Some(g) => {
                        b.step_out[i * na..(i + 1) * na].copy_from_slice(out);
                        let a = &mut b.actions[k * na..(k + 1) * na];
                        DiagGaussian::sample(out, &g.log_std, &mut agent.rng, a);
                        b.logp_old[k] = DiagGaussian::log_prob(out, &g.log_std, a);
                        for (j, (sc, &x)) in b.step_cont[i * na..(i + 1) * na].iter_mut().zip(a.iter()).enumerate() {
                            *sc = x.clamp(g.low[j], g.high[j]);
                        }
                    }
                }
            }
            let v = agent.critic.forward(&mut b.ws_c, rows)?;
            b.values[t * n..(t + 1) * n].copy_from_slice(v);
            if let Some(cp) = &mut agent.cost {
                let vc = cp.critic.forward(&mut cp.ws, rows)?;
                b.cost_values[t * n..(t + 1) * n].copy_from_slice(vc);
            }
            hook.before_step(t, venv)?;
            match agent.gaussian {
                None => venv.step(VecActions::Discrete(&b.step_disc))?,
                Some(_) => venv.step(VecActions::Continuous(&b.step_cont))?,
            }
            hook.after_step(t, venv)?;
            self.cur.copy_from_slice(venv.obs());
            if let Some(st) = &mut agent.obs_norm {
                st.rms.update_batch(&self.cur);
                self.cur.chunks_exact_mut(d).for_each(|o| st.normalize(o));
            }
            let reward = |i: usize| venv.learned_reward(i) - reward_penalty * venv.costs()[i];
            if c.normalize_reward {
                for (i, (g, g32)) in self.disc_ret.iter_mut().zip(&mut b.disc_ret_f32).enumerate() {
                    *g = *g * c.gamma + reward(i);
                    *g32 = *g as f32;
                }
                self.ret_rms.update_batch(&b.disc_ret_f32);
            }
            let reward_scale = if c.normalize_reward { 1.0 / (self.ret_rms.var[0] + 1e-8).sqrt() } else { 1.0 };
            for i in 0..n {
                let k = t * n + i;
                b.rewards[k] = if c.normalize_reward {
                    (reward(i) * reward_scale).clamp(-c.normalize_clip, c.normalize_clip) as f32
                } else {
                    reward(i) as f32
                };
                b.dones[k] = venv.done(i);
                match (venv.executed(i), &agent.gaussian) {
                    (Some(ActionRef::Discrete(a)), None) if a < na => {
                        b.actions[k] = a as f32;
                        let lp = &mut b.step_lp[i * na..(i + 1) * na];
                        if lp[a] == f32::NEG_INFINITY {
                            // A safety layer executed an action this row's mask disallows: the row
                            // admits it, else its probability (and the ratio) would be 0.
                            b.masks[k] |= 1 << a;
                            Categorical::masked_log_probs(&b.step_out[i * na..(i + 1) * na], b.masks[k], lp);
                        }
                        b.logp_old[k] = lp[a];
                    }
                    (Some(ActionRef::Continuous(a)), Some(g)) if a.len() == na => {
                        b.actions[k * na..(k + 1) * na].copy_from_slice(a);
                        b.logp_old[k] = DiagGaussian::log_prob(&b.step_out[i * na..(i + 1) * na], &g.log_std, a);
                    }
                    _ => {}
                }
                if agent.cost.is_some() {
                    b.costs[k] = venv.costs()[i] as f32;
                }
                if venv.truncated()[i] && !venv.terminated()[i] {
                    if let Some(fo) = venv.final_obs(i) {
                        let mut fo = fo.to_vec();
                        if let Some(st) = &agent.obs_norm {
                            st.normalize(&mut fo);
                        }
                        let v_final = agent.critic.forward(&mut b.ws_c, &fo)?[0];
                        b.rewards[k] += c.gamma as f32 * v_final;
                        if let Some(cp) = &mut agent.cost {
                            b.costs[k] += c.gamma as f32 * cp.critic.forward(&mut cp.ws, &fo)?[0];
                        }
                    }
                }
                if b.dones[k] {
                    self.disc_ret[i] = 0.0;
                }
            }
        }
        self.timesteps += m as u64;
        let last_values = agent.critic.forward(&mut b.ws_c, &self.cur)?.to_vec();
        gae(&b.rewards, &b.values, &b.dones, &last_values, c.gamma as f32, c.gae_lambda as f32, &mut b.adv, &mut b.ret);
        let finished = venv.take_finished();
        let episode_cost = finished.mean_cost;
        let mut lambda = f64::NAN;
        if let Some(cp) = &mut agent.cost {
            let last_cost_values = cp.critic.forward(&mut cp.ws, &self.cur)?.to_vec();
            let (g, l) = (c.gamma as f32, c.gae_lambda as f32);
            gae(&b.costs, &b.cost_values, &b.dones, &last_cost_values, g, l, &mut b.cost_adv, &mut b.cost_ret);
            // λ first, from this rollout's finished episodes (none finished: λ stays).
            if finished.count > 0 {
                cp.multiplier.update(episode_cost)?;
            }
            lambda = cp.multiplier.lambda();
            if cp.penalty == Penalty::Advantage {
                if c.normalize_advantage {
                    standardize(&mut b.adv, true);
                    standardize(&mut b.cost_adv, c.standardize_cost_advantage);
                }
                let lam = lambda as f32;
                for (a, &ac) in b.adv.iter_mut().zip(&b.cost_adv) {
                    *a = (*a - lam * ac) / (1.0 + lam);
                }
            }
        }

        // ---- update ----
        let progress_remaining = 1.0 - (self.timesteps - m as u64) as f64 / self.total_timesteps as f64;
        let lr = c.learning_rate_schedule.at(c.learning_rate, progress_remaining);
        let clip = c.clip_range_schedule.at(c.clip_range, progress_remaining) as f32;
        agent.opt_actor.set_lr(lr);
        agent.opt_critic.set_lr(lr);
        if let Some(cp) = &mut agent.cost {
            cp.opt.set_lr(lr);
        }
        let t_update = std::time::Instant::now();
        if !learn {
            let nan = f64::NAN;
            return Ok(PpoStats {
                timesteps: self.timesteps,
                iteration: self.iteration as usize,
                learning_rate: lr,
                clip_range: clip as f64,
                pg_loss: nan,
                value_loss: nan,
                entropy: nan,
                approx_kl: nan,
                grad_norm: nan,
                clip_frac: nan,
                explained_variance: explained_variance(&b.values, &b.ret),
                episode_return: finished.mean_return,
                episode_cost,
                episodes: finished.count,
                cumulative_cost: self.stepper.book.training_cost,
                lambda,
                cost_value_loss: nan,
                ..PpoStats::default()
            });
        }
        let mut stats = agent.update(
            &b.obs,
            &b.actions,
            &b.masks,
            &b.logp_old,
            &b.values,
            &b.adv,
            &b.ret,
            &b.cost_ret,
            clip,
            &mut b.ws_a,
            &mut b.ws_c,
        )?;
        stats.update_seconds = t_update.elapsed().as_secs_f64();
        stats.timesteps = self.timesteps;
        stats.iteration = self.iteration as usize;
        stats.learning_rate = lr;
        stats.clip_range = clip as f64;
        stats.explained_variance = explained_variance(&b.values, &b.ret);
        stats.episodes = finished.count;
        stats.episode_return = finished.mean_return;
        stats.episode_cost = episode_cost;
        stats.cumulative_cost = self.stepper.book.training_cost;
        stats.lambda = lambda;
        Ok(stats)
    }
}

/// Subtracts the mean, and with `scale` divides by the standard deviation (+1e-8), in place.
fn standardize(x: &mut [f32], scale: bool) {
    let n = x.len().max(1) as f64;
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
    let std = (x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
    let div = if scale { std + 1e-8 } else { 1.0 };
    x.iter_mut().for_each(|v| *v = ((*v as f64 - mean) / div) as f32);
}

/// `1 − Var(returns − values) / Var(returns)`.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let n = returns.len() as f64;
    let mean = |x: &mut dyn Iterator<Item = f64>| x.sum::<f64>() / n;
    let mr = mean(&mut returns.iter().map(|&r| r as f64));
    let var_r = mean(&mut returns.iter().map(|&r| (r as f64 - mr).powi(2)));
    let diff: Vec<f64> = returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64).collect();
    let md = diff.iter().sum::<f64>() / n;
    let var_d = diff.iter().map(|x| (x - md).powi(2)).sum::<f64>() / n;
    if var_r == 0.0 {
        f64::NAN
    } else {
        1.0 - var_d / var_r
    }
}

pub use crate::policy::EVAL_MAX_STEPS;

impl Learner for PpoRun {
    forward_learner!(stepper);
    fn columns(&self) -> &'static [Column] {
        const C: &[Column] = &[
            free("iteration"),
            guarded("learning_rate"),
            free("clip_range"),
            guarded("pg_loss"),
            guarded("value_loss"),
            guarded("entropy"),
            guarded("approx_kl"),
            free("clip_frac"),
            free("explained_variance"),
            free("lambda"),
            free("cost_value_loss"),
            guarded("grad_norm"),
        ];
        C
    }
    fn advance(&mut self) -> Result<Option<Report>, LearnError> {
        let s = self.iterate()?;
        if let Some(cp) = &self.agent.cost {
            if !cp.multiplier.lambda().is_finite() {
                return Err(LearnError::Diverged { quantity: "lambda".into(), step: s.timesteps });
            }
        }
        Ok(Some(Report {
            episodes: Finished { mean_return: s.episode_return, mean_cost: s.episode_cost, count: s.episodes },
            values: vec![
                s.iteration as f64,
                s.learning_rate,
                s.clip_range,
                s.pg_loss,
                s.value_loss,
                s.entropy,
                s.approx_kl,
                s.clip_frac,
                s.explained_variance,
                s.lambda,
                s.cost_value_loss,
                s.grad_norm,
            ],
            gradient_steps: s.gradient_steps,
            update_seconds: s.update_seconds,
            update_flops: s.update_flops,
        }))
    }
    fn planned_timesteps(&self) -> u64 {
        PpoRun::planned_timesteps(self)
    }
    fn greedy(&self) -> Greedy<'_> {
        match &self.agent.gaussian {
            None => Greedy::Policy(Policy::new(
                self.agent.actor.clone(),
                self.agent.obs_norm.clone(),
                ActionHead::argmax(self.gave_masks),
            )),
            // The deterministic action is the mean, clipped to the space (SB3's `predict`).
            Some(g) => Greedy::Policy(Policy::new(
                self.agent.actor.clone(),
                self.agent.obs_norm.clone(),
                ActionHead::Clip { low: g.low.clone(), high: g.high.clone() },
            )),
        }
    }
    fn nonfinite_parameter(&self) -> Option<&'static str> {
        let a = &self.agent;
        let lambda = a.cost.as_ref().map(|cp| [cp.multiplier.lambda() as f32]);
        nonfinite([
            ("actor parameters", &a.actor.params[..]),
            ("critic parameters", &a.critic.params[..]),
            ("log_std", a.gaussian.as_ref().map_or(&[][..], |g| &g.log_std[..])),
            ("cost critic parameters", a.cost.as_ref().map_or(&[][..], |cp| &cp.critic.params[..])),
            ("lambda", lambda.as_ref().map_or(&[][..], |l| &l[..])),
        ])
    }
    fn constraint(&self) -> Option<(f64, f64)> {
        self.agent.cost.as_ref().map(|cp| (cp.multiplier.cost_limit(), cp.multiplier.lambda()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::constrained::lagrange::{Lagrange, LagrangeConfig};

    fn constrained(cfg: PpoConfig, obs_dim: usize, act_dim: usize) -> Ppo {
        let lagrange = Multiplier::Lagrange(Lagrange::new(LagrangeConfig::omnisafe()).unwrap());
        let ppo = Ppo::new_continuous(cfg, obs_dim, vec![-1.0; act_dim], vec![1.0; act_dim], 0).unwrap();
        ppo.with_cost(lagrange, Penalty::Advantage, 0).unwrap()
    }

    fn env(id: &str) -> EnvMaker {
        EnvMaker::builtin(id.into()).unwrap()
    }

    #[test]
    fn a_truncated_step_bootstraps_its_cost_with_the_cost_value_a_terminated_one_does_not() {
        // SafetyPointGoal1 never terminates: the rollout's last step is its 1000-step truncation.
        let cfg = PpoConfig { n_envs: 1, n_steps: 1000, batch_size: 250, n_epochs: 1, ..PpoConfig::default() };
        let agent = constrained(cfg, 35, 2);
        let critic = agent.cost.as_ref().unwrap().critic.clone();
        let mut run = PpoRun::new(agent, &env("SafetyPointGoal1-v0"), 1000, 0).unwrap();
        run.iterate().unwrap();
        assert!(run.stepper.truncated()[0] && !run.stepper.terminated()[0]);
        let final_obs = run.stepper.final_obs(0).unwrap().to_vec();
        let v_final = critic.forward(&mut critic.workspace(1), &final_obs).unwrap()[0];
        assert!(v_final.abs() > 1e-4, "an untrained cost critic still predicts something");
        assert_eq!(run.buf.costs[999], run.stepper.costs()[0] as f32 + 0.99 * v_final);
        assert!(run.buf.costs[..999].iter().all(|&c| c == 0.0 || c == 1.0), "other steps carry their raw cost");

        // SafeCartPole under an untrained policy ends by termination only: no cost is bootstrapped.
        let cfg = PpoConfig { n_envs: 2, n_steps: 512, batch_size: 256, n_epochs: 1, ..PpoConfig::default() };
        let agent = constrained(cfg, 4, 1);
        let mut run = PpoRun::new(agent, &env("SafeCartPole-v0"), 1024, 0).unwrap();
        run.iterate().unwrap();
        assert!(run.buf.dones.iter().filter(|&&d| d).count() > 5, "episodes ended within the rollout");
        assert!(run.buf.costs.iter().all(|&c| c == 0.0 || c == 1.0));
    }
}
