//! # trustrl-learn
//!
//! Learning on top of [`trustrl_env`] (environments) and [`trustrl_nn`] (networks). Data flows one
//! way: environment → vector env rollout → learner update → policy → evaluation / run folder.
//!
//! Principal types:
//! - [`ppo::Ppo`], the on-policy learner: PPO with [`ppo::PpoConfig`] (categorical head, or a
//!   Gaussian head with a state-independent log-std for `Box` actions), and A2C as its
//!   configuration [`ppo::A2cConfig`]; optional VecNormalize-style observation/reward normalization;
//! - [`reinforce::Reinforce`] (REINFORCE with a learned baseline);
//! - [`dqn::Dqn`] (DQN / Double DQN), [`sac::Sac`] (SAC with automatic entropy tuning) and
//!   [`td3::Td3`] (TD3, and DDPG as [`td3::DdpgConfig`]), sharing [`replay::ReplayBuffer`] and the
//!   parts in [`offpolicy`] ([`offpolicy::Collector`], [`offpolicy::Critic`], noises, action scaling);
//! - [`tabular`] (Q-learning, SARSA, Expected SARSA);
//! - each learner's `…Run` (e.g. [`ppo::PpoRun`]): a training run advanced one unit at a time, with
//!   `save` / `load` into a [`checkpoint::Checkpoint`] for bit-for-bit resume;
//! - [`config::TrainConfig`] (TOML, unknown keys rejected by name) and [`run::run`], which drives any
//!   of them and writes a run folder (`config.toml`, `metrics.csv`, `evaluations.csv`,
//!   `checkpoint.safetensors`, `summary.json`, and for network policies the exported
//!   `policy.json` + `policy.safetensors`, see [`export`]);
//! - [`policy::Policy`]: a deterministic, allocation-free `act(obs)` for evaluation and deployment;
//! - [`lagrange`]: Lagrange multipliers for cost constraints ([`lagrange::Lagrange`],
//!   [`lagrange::PidLagrangian`]), the parts the constrained learners are composed from:
//!   [`ppo::Ppo::with_cost`] adds a cost critic and a multiplier to PPO ([`ppo::Penalty::Advantage`]:
//!   PPO-Lag / PPO-PID-Lag; [`ppo::Penalty::Reward`]: RCPO), [`sac::Sac::with_cost`] makes SAC-Lag;
//! - [`study`]: several configs × seeds summarized (final return and cost, cumulative training
//!   cost, cost overshoot), as `trustrl study` prints.
//!
//! Building blocks: [`gae::gae`], [`distributions::Categorical`], [`distributions::DiagGaussian`],
//! [`distributions::SquashedGaussian`].

mod alloc;
pub mod checkpoint;
pub mod config;
pub mod distributions;
pub mod dqn;
pub mod export;
pub mod gae;
pub mod lagrange;
pub mod offpolicy;
pub mod policy;
pub mod ppo;
pub mod reinforce;
pub mod replay;
pub mod run;
pub mod sac;
pub mod study;
pub mod tabular;
pub mod td3;

/// Errors of the learning layer.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("config: {0}")]
    Config(String),
    #[error(transparent)]
    Env(#[from] trustrl_env::EnvError),
    #[error(transparent)]
    Nn(#[from] trustrl_nn::NnError),
    #[error("io: {0}")]
    Io(String),
}
