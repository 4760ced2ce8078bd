//! The registration of every algorithm: `algo = "…"` → its [`Learner`], built from its config
//! section for the run's environment.

use super::Learner;
use crate::config::{Algo, TrainConfig};
use crate::constrained::lagrange::{Lagrange, Multiplier, PidLagrangian};
use crate::offpolicy::dqn::{Dqn, DqnRun};
use crate::offpolicy::recovery::RecoveryRun;
use crate::offpolicy::sac::{Sac, SacRun};
use crate::offpolicy::safety_critic::SafetyCritic;
use crate::offpolicy::td3::{Td3, Td3Run};
use crate::onpolicy::adversarial::{RarlRun, ORACLE_SEED};
use crate::onpolicy::ppo::{Penalty, Ppo, PpoRun};
use crate::onpolicy::reinforce::{Reinforce, ReinforceRun};
use crate::tabular::{TabularRun, TdTarget};
use crate::LearnError;
use trustrl_env::{EnvMaker, Space};

/// Observation width and number of actions of a discrete-action environment.
fn discrete_dims(env: &EnvMaker) -> Result<(usize, usize), LearnError> {
    match env.action_space() {
        Space::Discrete(d) => Ok((env.observation_space().flat_dim(), d.n)),
        other => Err(LearnError::Config(format!(
            "algo: {} has the action space {other}; this algorithm needs a discrete one",
            env.config()
        ))),
    }
}

/// Observation width and action dimension of a continuous-action environment.
fn continuous_dims(env: &EnvMaker) -> Result<(usize, usize), LearnError> {
    match env.action_space() {
        Space::Box(b) => Ok((env.observation_space().flat_dim(), b.dim())),
        other => Err(LearnError::Config(format!(
            "algo: {} has the action space {other}; this algorithm needs a continuous (Box) one",
            env.config()
        ))),
    }
}

/// Builds the learner `cfg.algo` names, on `env`, seeded with `cfg.seed`.
pub fn build(cfg: &TrainConfig, env: &EnvMaker) -> Result<Box<dyn Learner>, LearnError> {
    let mut learner = build_algo(cfg, env)?;
    learner.stepper_mut().learn_from = cfg.learn_from;
    Ok(learner)
}

fn build_algo(cfg: &TrainConfig, env: &EnvMaker) -> Result<Box<dyn Learner>, LearnError> {
    let (seed, total) = (cfg.seed, cfg.total_timesteps);
    Ok(match cfg.algo {
        Algo::Ppo | Algo::A2c | Algo::PpoLag | Algo::PpoPidLag | Algo::Rcpo | Algo::Rarl | Algo::RrlStack => {
            let on_policy = if cfg.algo == Algo::A2c { cfg.a2c.to_on_policy() } else { cfg.ppo.clone() };
            if env.normalizes_observations() && (on_policy.normalize_obs || on_policy.n_envs > 1) {
                // Each copy would normalize on statistics of its own, and the policy carries one.
                return Err(LearnError::Config(
                    "env.wrappers: normalize_observation keeps statistics per environment copy; with several \
                     copies or ppo.normalize_obs, use ppo.normalize_obs alone (shared statistics, as SB3's VecNormalize)"
                        .into(),
                ));
            }
            let obs_dim = env.observation_space().flat_dim();
            let mut agent = match env.action_space() {
                Space::Box(b) if !b.is_bounded() => {
                    return Err(LearnError::Config(format!(
                        "algo: {} has the unbounded action space {}; PPO clips its actions to a bounded Box itself \
                         (as SB3), so leave out wrappers such as clip_action that unbound it",
                        env.config(),
                        env.action_space()
                    )))
                }
                Space::Box(b) => Ppo::new_continuous(on_policy, obs_dim, b.low.clone(), b.high.clone(), seed)?,
                _ => {
                    let (obs_dim, n_actions) = discrete_dims(env)?;
                    Ppo::new(on_policy, obs_dim, n_actions, seed)?
                }
            };
            let lagrange = || Lagrange::new(cfg.lagrange.clone()).map(Multiplier::Lagrange);
            agent = match cfg.algo {
                Algo::PpoLag => agent.with_cost(lagrange()?, Penalty::Advantage, seed)?,
                Algo::Rcpo => agent.with_cost(lagrange()?, Penalty::Reward, seed)?,
                Algo::PpoPidLag => {
                    let pid = Multiplier::Pid(PidLagrangian::new(cfg.pid.clone())?);
                    agent.with_cost(pid, Penalty::Advantage, seed)?
                }
                _ => agent,
            };
            if matches!(cfg.algo, Algo::Rarl | Algo::RrlStack) {
                // RRL-Stack's oracle: the protagonist's configuration, its own seed.
                let oracle = match (cfg.algo, env.action_space()) {
                    (Algo::Rarl, _) => None,
                    (_, Space::Box(b)) => Some(Ppo::new_continuous(
                        cfg.ppo.clone(),
                        obs_dim,
                        b.low.clone(),
                        b.high.clone(),
                        seed ^ ORACLE_SEED,
                    )?),
                    _ => Some(Ppo::new(cfg.ppo.clone(), obs_dim, discrete_dims(env)?.1, seed ^ ORACLE_SEED)?),
                };
                return Ok(Box::new(RarlRun::new(agent, oracle, &cfg.adversary, env, total, seed)?));
            }
            Box::new(PpoRun::new(agent, env, total, seed)?)
        }
        Algo::Reinforce => {
            let (obs_dim, n_actions) = discrete_dims(env)?;
            let agent = Reinforce::new(cfg.reinforce.clone(), obs_dim, n_actions, seed)?;
            Box::new(ReinforceRun::new(agent, env, total, seed)?)
        }
        Algo::Dqn => {
            let (obs_dim, n_actions) = discrete_dims(env)?;
            Box::new(DqnRun::new(Dqn::new(cfg.dqn.clone(), obs_dim, n_actions, seed)?, env, total, seed)?)
        }
        Algo::Sac | Algo::SacLag => {
            let (obs_dim, act_dim) = continuous_dims(env)?;
            let mut agent = Sac::new(cfg.sac.clone(), obs_dim, act_dim, seed)?;
            if cfg.algo == Algo::SacLag {
                agent = agent.with_cost(Multiplier::Lagrange(Lagrange::new(cfg.lagrange.clone())?), seed)?;
            }
            Box::new(SacRun::new(agent, env, total, seed)?)
        }
        Algo::Td3 | Algo::Ddpg => {
            let (obs_dim, act_dim) = continuous_dims(env)?;
            let td3 = if cfg.algo == Algo::Ddpg { cfg.ddpg.to_td3() } else { cfg.td3.clone() };
            Box::new(Td3Run::new(Td3::new(td3, obs_dim, act_dim, seed)?, env, total, seed)?)
        }
        Algo::QLearning | Algo::Sarsa | Algo::ExpectedSarsa => {
            let target = match cfg.algo {
                Algo::QLearning => TdTarget::QLearning,
                Algo::Sarsa => TdTarget::Sarsa,
                _ => TdTarget::ExpectedSarsa,
            };
            Box::new(TabularRun::new(target, &cfg.tabular, env, total, seed)?)
        }
        Algo::RecoveryRl => {
            let (obs_dim, act_dim) = continuous_dims(env)?;
            let data = cfg.risk.load_dataset("recovery_rl", &env.config().id, obs_dim, act_dim)?;
            let sac = Sac::new(cfg.sac.clone(), obs_dim, act_dim, seed)?;
            let critic = SafetyCritic::new(cfg.risk.clone(), obs_dim, act_dim, seed)?;
            Box::new(RecoveryRun::new(sac, critic, &cfg.recovery, &data, env, total, seed)?)
        }
        Algo::Sqrl => Box::new(crate::offpolicy::sqrl::SqrlRun::new(cfg, env)?),
        Algo::SacRiskLag | Algo::SacRiskRcpo => {
            use crate::offpolicy::sac::RiskUse;
            use crate::offpolicy::sqrl::{build_risk, RiskMultiplier};
            let (obs_dim, act_dim) = continuous_dims(env)?;
            let agent = Sac::new(cfg.sac.clone(), obs_dim, act_dim, seed)?;
            let (mode, name) = match cfg.algo {
                Algo::SacRiskLag => (RiskUse::Lagrangian, "sac_risk_lag"),
                _ => (RiskUse::TargetPenalty, "sac_risk_rcpo"),
            };
            let l = &cfg.risk_lagrange;
            let nu = RiskMultiplier::new(l.nu_init, l.lr, l.learn);
            let risk = build_risk(cfg, env, &agent, nu, mode, total, true, name)?;
            Box::new(SacRun::new(agent.with_risk(risk)?, env, total, seed)?)
        }
    })
}
