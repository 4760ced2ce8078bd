//! A training run on disk: the resolved config, `metrics.csv` and `summary.json` in a run folder.

use crate::config::{Algo, TrainConfig};
use crate::ppo::{evaluate, Ppo, PpoStats};
use crate::LearnError;
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::time::Instant;
use trustrl_env::make;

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

/// Trains per `cfg`, writing into `out` (created if missing); `progress` sees every iteration.
pub fn train(cfg: &TrainConfig, out: &Path, mut progress: impl FnMut(&PpoStats, f64)) -> Result<Summary, LearnError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    write_atomic(&out.join("config.toml"), cfg.to_toml().as_bytes())?;
    let metrics_path = out.join("metrics.csv");
    let mut metrics = std::io::BufWriter::new(std::fs::File::create(&metrics_path).map_err(io(&metrics_path))?);
    writeln!(
        metrics,
        "timesteps,iteration,episode_return,episode_cost,episodes,learning_rate,clip_range,pg_loss,value_loss,entropy,approx_kl,clip_frac,explained_variance,steps_per_s"
    )
    .map_err(io(&metrics_path))?;
    let t0 = Instant::now();
    let probe = make(&cfg.env)?;
    let obs_dim = probe.observation_space().flat_dim();
    let Algo::Ppo = cfg.algo;
    let n_actions = probe
        .action_space()
        .as_discrete()
        .map(|d| d.n)
        .ok_or_else(|| LearnError::Config(format!("{}: PPO here needs a discrete action space", cfg.env)))?;
    let mut agent = Ppo::new(cfg.ppo.clone(), obs_dim, n_actions, cfg.seed)?;
    let mut updates = 0usize;
    let mut write_err = None;
    agent.learn(&cfg.env, cfg.total_timesteps, cfg.seed, |s| {
        let sps = s.timesteps as f64 / t0.elapsed().as_secs_f64();
        updates = s.iteration;
        let r = writeln!(
            metrics,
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
        );
        if let Err(e) = r {
            write_err.get_or_insert(e);
        }
        progress(s, sps);
    })?;
    if let Some(e) = write_err {
        return Err(io(&metrics_path)(e));
    }
    metrics.flush().map_err(io(&metrics_path))?;
    let train_s = t0.elapsed().as_secs_f64();
    let env_steps = (cfg.total_timesteps / (cfg.ppo.n_envs * cfg.ppo.n_steps) as u64).max(1)
        * (cfg.ppo.n_envs * cfg.ppo.n_steps) as u64;
    let mut ws = agent.actor.workspace(1);
    let mut policy = |obs: &[f32]| agent.act(&mut ws, obs).unwrap_or(0);
    // Evaluation episodes are seeded apart from training's.
    let (mean, std, cost) = evaluate(&mut policy, &cfg.env, cfg.eval_episodes, cfg.seed.wrapping_add(1_000_000))?;
    let summary = Summary {
        env: cfg.env.clone(),
        algo: "ppo".into(),
        seed: cfg.seed,
        eval_mean_return: mean,
        eval_std_return: std,
        eval_mean_cost: cost,
        eval_episodes: cfg.eval_episodes,
        env_steps,
        wall_clock_s: t0.elapsed().as_secs_f64(),
        train_wall_clock_s: train_s,
        steps_per_s: env_steps as f64 / train_s,
        updates: updates * cfg.ppo.n_epochs * (cfg.ppo.n_envs * cfg.ppo.n_steps).div_ceil(cfg.ppo.batch_size),
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| LearnError::Io(e.to_string()))?;
    write_atomic(&out.join("summary.json"), json.as_bytes())?;
    Ok(summary)
}
