//! A training run on disk: the resolved config, `metrics.csv` and `summary.json` in a run folder.

use crate::config::{Algo, TrainConfig};
use crate::dqn::Dqn;
use crate::export::{self, ActionHead};
use crate::ppo::{evaluate, Ppo, PpoStats};
use crate::reinforce::Reinforce;
use crate::tabular::{self, TdTarget};
use crate::LearnError;
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::time::Instant;
use trustrl_env::make;
use trustrl_env::wrappers::ObsNormStats;

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    pub env: String,
    pub algo: String,
    pub seed: u64,
    pub eval_mean_return: f64,
    pub eval_std_return: f64,
    pub eval_mean_cost: f64,
    pub eval_episodes: usize,
    pub env_steps: u64,
    pub wall_clock_s: f64,
    pub train_wall_clock_s: f64,
    pub steps_per_s: f64,
    pub updates: usize,
    /// Wall-clock spent in gradient updates and their achieved GFLOP/s (network algorithms; 0 else).
    pub update_seconds: f64,
    pub update_gflops: f64,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> LearnError + '_ {
    move |e| LearnError::Io(format!("{}: {e}", path.display()))
}

/// Writes `bytes` atomically: to a temporary file, then renamed over `path`.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Observation width and number of actions of a discrete-action environment.
fn discrete_dims(env: &str) -> Result<(usize, usize), LearnError> {
    let probe = make(env)?;
    let n = probe.action_space().as_discrete().map(|d| d.n);
    let n = n.ok_or_else(|| LearnError::Config(format!("{env}: this algorithm needs a discrete action space")))?;
    Ok((probe.observation_space().flat_dim(), n))
}

/// Exports `net` (an argmax policy) into the run folder and evaluates it deterministically.
fn export_and_evaluate(
    cfg: &TrainConfig,
    out: &Path,
    net: &trustrl_nn::Mlp<f32>,
    normalize: Option<&ObsNormStats>,
) -> Result<(f64, f64, f64), LearnError> {
    export::write_policy(out, &cfg.env, net, &ActionHead::Argmax, normalize)?;
    let mut ws = net.workspace(1);
    let mut o = Vec::new();
    let mut policy = |obs: &[f32]| {
        o.clear();
        o.extend_from_slice(obs);
        if let Some(n) = normalize {
            n.normalize(&mut o);
        }
        net.forward(&mut ws, &o).map(crate::distributions::Categorical::mode).unwrap_or(0)
    };
    evaluate(&mut policy, &cfg.env, cfg.eval_episodes, cfg.seed.wrapping_add(1_000_000))
}

/// One line of progress, for any algorithm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub timesteps: u64,
    /// Mean return of the episodes finished since the last report (NaN if none).
    pub episode_return: f64,
    pub steps_per_s: f64,
}

/// Trains per `cfg`, writing into `out` (created if missing): the resolved `config.toml`,
/// `metrics.csv` and `summary.json`. `progress` is called as training goes.
pub fn train(cfg: &TrainConfig, out: &Path, mut progress: impl FnMut(&Progress)) -> Result<Summary, LearnError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    write_atomic(&out.join("config.toml"), cfg.to_toml().as_bytes())?;
    let metrics_path = out.join("metrics.csv");
    let mut metrics = std::io::BufWriter::new(std::fs::File::create(&metrics_path).map_err(io(&metrics_path))?);
    let t0 = Instant::now();
    let (mut update_s, mut update_flops) = (0.0f64, 0.0f64);
    let mut write_err = None;
    let mut line = |m: &mut dyn Write, text: String| {
        if let Err(e) = writeln!(m, "{text}") {
            write_err.get_or_insert(e);
        }
    };
    let (eval, env_steps, updates, train_s) = match cfg.algo {
        Algo::Ppo | Algo::A2c => {
            let on_policy = if cfg.algo == Algo::A2c { cfg.a2c.to_on_policy() } else { cfg.ppo.clone() };
            line(
                &mut metrics,
                "timesteps,iteration,episode_return,episode_cost,episodes,learning_rate,clip_range,pg_loss,value_loss,entropy,approx_kl,clip_frac,explained_variance,steps_per_s".into(),
            );
            let (obs_dim, n_actions) = discrete_dims(&cfg.env)?;
            let mut agent = Ppo::new(on_policy.clone(), obs_dim, n_actions, cfg.seed)?;
            let mut iterations = 0usize;
            agent.learn(&cfg.env, cfg.total_timesteps, cfg.seed, |s: &PpoStats| {
                let sps = s.timesteps as f64 / t0.elapsed().as_secs_f64();
                iterations = s.iteration;
                update_s += s.update_seconds;
                update_flops += s.update_flops;
                line(
                    &mut metrics,
                    format!(
                        "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                        s.timesteps,
                        s.iteration,
                        s.episode_return,
                        s.episode_cost,
                        s.episodes,
                        s.learning_rate,
                        s.clip_range,
                        s.pg_loss,
                        s.value_loss,
                        s.entropy,
                        s.approx_kl,
                        s.clip_frac,
                        s.explained_variance,
                        sps
                    ),
                );
                progress(&Progress { timesteps: s.timesteps, episode_return: s.episode_return, steps_per_s: sps });
            })?;
            let train_s = t0.elapsed().as_secs_f64();
            let batch = on_policy.n_envs * on_policy.n_steps;
            let env_steps = (cfg.total_timesteps / batch as u64).max(1) * batch as u64;
            let eval = export_and_evaluate(cfg, out, &agent.actor, agent.obs_norm.as_ref())?;
            (eval, env_steps, iterations * on_policy.n_epochs * batch.div_ceil(on_policy.batch_size), train_s)
        }
        Algo::Reinforce => {
            line(&mut metrics, "timesteps,update,episode_return,baseline_loss,entropy,steps_per_s".into());
            let (obs_dim, n_actions) = discrete_dims(&cfg.env)?;
            let mut agent = Reinforce::new(cfg.reinforce.clone(), obs_dim, n_actions, cfg.seed)?;
            let (mut steps, mut updates) = (0u64, 0usize);
            agent.learn(&cfg.env, cfg.total_timesteps, cfg.seed, |s| {
                let sps = s.timesteps as f64 / t0.elapsed().as_secs_f64();
                (steps, updates) = (s.timesteps, s.updates);
                line(
                    &mut metrics,
                    format!(
                        "{},{},{},{},{},{}",
                        s.timesteps, s.updates, s.episode_return, s.baseline_loss, s.entropy, sps
                    ),
                );
                progress(&Progress { timesteps: s.timesteps, episode_return: s.episode_return, steps_per_s: sps });
            })?;
            let train_s = t0.elapsed().as_secs_f64();
            let eval = export_and_evaluate(cfg, out, &agent.policy, None)?;
            (eval, steps, updates, train_s)
        }
        Algo::Dqn => {
            line(&mut metrics, "timesteps,episode_return,episodes,loss,q_mean,epsilon,steps_per_s".into());
            let (obs_dim, n_actions) = discrete_dims(&cfg.env)?;
            let mut agent = Dqn::new(cfg.dqn.clone(), obs_dim, n_actions, cfg.seed)?;
            let mut updates = 0usize;
            agent.learn(&cfg.env, cfg.total_timesteps, cfg.seed, |s| {
                let sps = s.timesteps as f64 / t0.elapsed().as_secs_f64();
                updates += s.gradient_steps;
                update_s += s.update_seconds;
                update_flops += s.update_flops;
                line(
                    &mut metrics,
                    format!(
                        "{},{},{},{},{},{},{}",
                        s.timesteps, s.episode_return, s.episodes, s.loss, s.q_mean, s.epsilon, sps
                    ),
                );
                progress(&Progress { timesteps: s.timesteps, episode_return: s.episode_return, steps_per_s: sps });
            })?;
            let train_s = t0.elapsed().as_secs_f64();
            let eval = export_and_evaluate(cfg, out, &agent.q, None)?;
            (eval, cfg.total_timesteps, updates, train_s)
        }
        Algo::QLearning | Algo::Sarsa | Algo::ExpectedSarsa => {
            let target = match cfg.algo {
                Algo::QLearning => TdTarget::QLearning,
                Algo::Sarsa => TdTarget::Sarsa,
                _ => TdTarget::ExpectedSarsa,
            };
            line(&mut metrics, "episode,timesteps,episode_return,episode_cost,length,epsilon,alpha".into());
            let mut steps = 0;
            let table = tabular::train(target, &cfg.tabular, &cfg.env, cfg.total_timesteps, cfg.seed, |e| {
                steps = e.timesteps;
                line(
                    &mut metrics,
                    format!(
                        "{},{},{},{},{},{},{}",
                        e.episode, e.timesteps, e.ret, e.cost, e.length, e.epsilon, e.alpha
                    ),
                );
                let sps = e.timesteps as f64 / t0.elapsed().as_secs_f64();
                progress(&Progress { timesteps: e.timesteps, episode_return: e.ret, steps_per_s: sps });
            })?;
            let train_s = t0.elapsed().as_secs_f64();
            let mut policy = |obs: &[f32]| table.greedy(obs[0] as usize);
            let eval = evaluate(&mut policy, &cfg.env, cfg.eval_episodes, cfg.seed.wrapping_add(1_000_000))?;
            (eval, steps, steps as usize, train_s)
        }
    };
    if let Some(e) = write_err {
        return Err(io(&metrics_path)(e));
    }
    metrics.flush().map_err(io(&metrics_path))?;
    let (mean, std, cost) = eval;
    let summary = Summary {
        env: cfg.env.clone(),
        algo: toml::Value::try_from(cfg.algo).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default(),
        seed: cfg.seed,
        eval_mean_return: mean,
        eval_std_return: std,
        eval_mean_cost: cost,
        eval_episodes: cfg.eval_episodes,
        env_steps,
        wall_clock_s: t0.elapsed().as_secs_f64(),
        train_wall_clock_s: train_s,
        steps_per_s: env_steps as f64 / train_s,
        updates,
        update_seconds: update_s,
        update_gflops: if update_s > 0.0 { update_flops / update_s / 1e9 } else { 0.0 },
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| LearnError::Io(e.to_string()))?;
    write_atomic(&out.join("summary.json"), json.as_bytes())?;
    Ok(summary)
}
