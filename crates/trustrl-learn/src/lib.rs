//! # trustrl-learn
//!
//! Learning on top of [`trustrl_env`] (environments) and [`trustrl_nn`] (networks). Data flows one
//! way: environment → vector env rollout → learner update → policy → evaluation / run folder.
//!
//! Principal types:
//! - [`ppo::Ppo`], the on-policy learner: PPO with [`ppo::PpoConfig`], and A2C as its configuration
//!   [`ppo::A2cConfig`]; optional VecNormalize-style observation/reward normalization;
//! - [`reinforce::Reinforce`] (REINFORCE with a learned baseline);
//! - [`dqn::Dqn`] (DQN / Double DQN with a bounded [`dqn::ReplayBuffer`]);
//! - [`tabular`] (Q-learning, SARSA, Expected SARSA);
//! - [`config::TrainConfig`] (TOML, unknown keys rejected by name) and [`run::train`], which writes a
//!   run folder (`config.toml`, `metrics.csv`, `summary.json`, and for network policies the exported
//!   `policy.json` + `policy.safetensors`, see [`export`]).
//!
//! Building blocks: [`gae::gae`], [`distributions::Categorical`].

pub mod checkpoint;
pub mod config;
pub mod distributions;
pub mod dqn;
pub mod export;
pub mod gae;
pub mod offpolicy;
pub mod policy;
pub mod ppo;
pub mod reinforce;
pub mod replay;
pub mod run;
pub mod sac;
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
