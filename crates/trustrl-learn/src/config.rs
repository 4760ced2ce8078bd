//! Training configuration: TOML parsed into typed structs; unknown keys are errors that name them.

use crate::onpolicy::ppo::PpoConfig;
use crate::LearnError;
use serde::{Deserialize, Serialize};

/// The algorithms `trustrl train` runs (`algo = "ppo"`, `"a2c"`, `"reinforce"`, `"dqn"`, `"q_learning"`,
/// `"sarsa"`, `"expected_sarsa"`, `"sac"`, `"td3"`, `"ddpg"`, and the constrained `"ppo_lag"`,
/// `"ppo_pid_lag"`, `"rcpo"`, `"sac_lag"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    Ppo,
    A2c,
    Reinforce,
    Dqn,
    #[serde(rename = "q_learning")]
    QLearning,
    Sarsa,
    #[serde(rename = "expected_sarsa")]
    ExpectedSarsa,
    Sac,
    Td3,
    Ddpg,
    /// PPO with a cost critic and a Lagrange multiplier (`[ppo]` and `[lagrange]`).
    #[serde(rename = "ppo_lag")]
    PpoLag,
    /// PPO with a cost critic and the PID Lagrangian (`[ppo]` and `[pid]`).
    #[serde(rename = "ppo_pid_lag")]
    PpoPidLag,
    /// PPO on the penalized reward `r − λc` (`[ppo]` and `[lagrange]`).
    Rcpo,
    /// SAC with a cost critic and a Lagrange multiplier (`[sac]` and `[lagrange]`).
    #[serde(rename = "sac_lag")]
    SacLag,
}

impl Algo {
    /// Whether the algorithm learns under a cost constraint.
    pub fn constrained(self) -> bool {
        matches!(self, Algo::PpoLag | Algo::PpoPidLag | Algo::Rcpo | Algo::SacLag)
    }
}

fn default_eval_episodes() -> usize {
    10
}
fn default_eval_freq() -> u64 {
    25_000
}
fn default_checkpoint_freq() -> u64 {
    50_000
}

/// A training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The environment: an ID (`env = "CartPole-v1"`, see `trustrl envs`) or an `[env]` table with
    /// physical parameters, options, a time limit and wrappers ([`trustrl_env::EnvConfig`]).
    pub env: trustrl_env::EnvConfig,
    /// Algorithm.
    pub algo: Algo,
    /// Environment steps to train for.
    pub total_timesteps: u64,
    /// Seed of the environments, initialization and sampling; default 0.
    #[serde(default)]
    pub seed: u64,
    /// Deterministic evaluation episodes, periodic and final; default 10.
    #[serde(default = "default_eval_episodes")]
    pub eval_episodes: usize,
    /// Environment steps between periodic evaluations (into `evaluations.csv`; 0 = only the final
    /// one); default 25,000 (the zoo's).
    #[serde(default = "default_eval_freq")]
    pub eval_freq: u64,
    /// Export the policy of the best periodic evaluation instead of the final one (SB3's
    /// `EvalCallback` best model); `summary.json` then also gives the final policy's evaluation. The
    /// periodic evaluations use other episode seeds than the final one. A constrained learner
    /// keeps the highest-return evaluation whose mean cost met its limit (the lowest-cost one while
    /// none has). Default false.
    #[serde(default)]
    pub keep_best: bool,
    /// Environment steps between checkpoints (0 = only when stopping and at the end); default 50,000.
    #[serde(default = "default_checkpoint_freq")]
    pub checkpoint_freq: u64,
    /// PPO hyperparameters (when `algo = "ppo"`).
    #[serde(default)]
    pub ppo: PpoConfig,
    /// A2C hyperparameters (when `algo = "a2c"`).
    #[serde(default)]
    pub a2c: crate::onpolicy::ppo::A2cConfig,
    /// REINFORCE hyperparameters (when `algo = "reinforce"`).
    #[serde(default)]
    pub reinforce: crate::onpolicy::reinforce::ReinforceConfig,
    /// DQN hyperparameters (when `algo = "dqn"`).
    #[serde(default)]
    pub dqn: crate::offpolicy::dqn::DqnConfig,
    /// SAC hyperparameters (when `algo = "sac"`).
    #[serde(default)]
    pub sac: crate::offpolicy::sac::SacConfig,
    /// TD3 hyperparameters (when `algo = "td3"`).
    #[serde(default)]
    pub td3: crate::offpolicy::td3::Td3Config,
    /// DDPG hyperparameters (when `algo = "ddpg"`).
    #[serde(default)]
    pub ddpg: crate::offpolicy::td3::DdpgConfig,
    /// Tabular hyperparameters (when `algo` is `q_learning`, `sarsa` or `expected_sarsa`).
    #[serde(default)]
    pub tabular: crate::tabular::TabularConfig,
    /// The Lagrange multiplier and cost limit (when `algo` is `ppo_lag`, `rcpo` or `sac_lag`);
    /// defaults OmniSafe's: Adam, lr 0.035, λ₀ 0.001, cost limit 25.
    #[serde(default)]
    pub lagrange: crate::constrained::lagrange::LagrangeConfig,
    /// The PID Lagrangian and cost limit (when `algo = "ppo_pid_lag"`); defaults Stooke et al.'s.
    #[serde(default)]
    pub pid: crate::constrained::lagrange::PidConfig,
}

impl TrainConfig {
    /// Parses TOML, applying `overrides` (`key=value`, dotted keys, TOML values) first.
    pub fn from_toml(text: &str, overrides: &[String]) -> Result<Self, LearnError> {
        let mut value: toml::Table = text.parse().map_err(|e: toml::de::Error| LearnError::Config(e.to_string()))?;
        for o in overrides {
            let (key, raw) =
                o.split_once('=').ok_or_else(|| LearnError::Config(format!("override `{o}` is not key=value")))?;
            let parsed: toml::Value = match format!("v = {raw}").parse::<toml::Table>() {
                Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.to_string())),
                Err(_) => toml::Value::String(raw.to_string()),
            };
            let mut table = &mut value;
            let parts: Vec<&str> = key.trim().split('.').collect();
            for part in &parts[..parts.len() - 1] {
                table = table
                    .entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                    .as_table_mut()
                    .ok_or_else(|| LearnError::Config(format!("override `{key}`: `{part}` is not a table")))?;
            }
            table.insert(parts[parts.len() - 1].to_string(), parsed);
        }
        let cfg: TrainConfig = value.try_into().map_err(|e: toml::de::Error| LearnError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), LearnError> {
        if self.total_timesteps == 0 {
            return Err(LearnError::Config("total_timesteps must be at least 1".into()));
        }
        match self.algo {
            Algo::Ppo => self.ppo.validate(),
            Algo::PpoLag | Algo::Rcpo => self.ppo.validate().and(self.lagrange.validate()),
            Algo::PpoPidLag => {
                self.ppo.validate().and(crate::constrained::lagrange::PidLagrangian::new(self.pid.clone()).map(|_| ()))
            }
            Algo::SacLag => self.sac.validate().and(self.lagrange.validate()),
            Algo::A2c => self.a2c.to_on_policy().validate(),
            Algo::Reinforce => self.reinforce.validate(),
            Algo::Dqn => self.dqn.validate(),
            Algo::QLearning | Algo::Sarsa | Algo::ExpectedSarsa => self.tabular.validate(),
            Algo::Sac => self.sac.validate(),
            Algo::Td3 => self.td3.validate(),
            Algo::Ddpg => self.ddpg.to_td3().validate(),
        }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "env = \"CartPole-v1\"\nalgo = \"ppo\"\ntotal_timesteps = 1000\n";

    #[test]
    fn a_typo_names_the_key() {
        let e = TrainConfig::from_toml(&format!("{BASE}[ppo]\nn_step = 32\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("n_step") && e.to_string().contains("n_steps"), "{e}");
        let e = TrainConfig::from_toml(&format!("{BASE}total_timestep = 3\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("total_timestep"), "{e}");
    }

    #[test]
    fn a_bad_value_is_a_clear_error() {
        let e = TrainConfig::from_toml(&format!("{BASE}[ppo]\ngamma = 1.5\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("ppo.gamma"), "{e}");
        let e = TrainConfig::from_toml(&format!("{BASE}[ppo]\nn_steps = \"many\"\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("n_steps"), "{e}");
        let e = TrainConfig::from_toml(&BASE.replace("CartPole-v1", "CartPole-v7"), &[]).unwrap_err();
        assert!(e.to_string().contains("CartPole-v7"), "{e}");
    }

    #[test]
    fn overrides_and_defaults() {
        let c = TrainConfig::from_toml(BASE, &["ppo.n_envs=4".into(), "seed=9".into()]).unwrap();
        assert_eq!((c.ppo.n_envs, c.seed, c.eval_episodes, c.ppo.n_steps), (4, 9, 10, 2048));
        let round = TrainConfig::from_toml(&c.to_toml(), &[]).unwrap();
        assert_eq!(round, c, "the resolved config written to a run folder parses back");
    }
}
