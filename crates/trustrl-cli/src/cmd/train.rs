use crate::usage;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use trustrl_learn::config::TrainConfig;
use trustrl_learn::LearnError;

#[derive(clap::Args)]
pub struct Args {
    /// Training config (TOML), e.g. configs/ppo-cartpole.toml; not with --resume.
    #[arg(required_unless_present = "resume", conflicts_with = "resume")]
    config: Option<PathBuf>,
    /// Continue the run in this folder from its checkpoint (ends bit for bit where an uninterrupted
    /// run would).
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["seed", "out", "set"])]
    resume: Option<PathBuf>,
    /// Stop (writing a checkpoint) once this many environment steps are done; continue later with
    /// --resume.
    #[arg(long, value_name = "STEPS")]
    stop_at: Option<u64>,
    /// Seed (overrides the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Run folder; default `runs/<config name>-s<seed>`. A folder that already holds files is
    /// refused (continue it with --resume, or replace it with --force).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace the earlier run in the run folder (only a run's own files are removed).
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Override a config key, e.g. --set ppo.n_envs=4 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let config_path = match (&a.config, &a.resume) {
        (Some(c), _) => c.clone(),
        (None, Some(dir)) => dir.join("config.toml"),
        (None, None) => return usage("give a config file or --resume RUN_DIR".to_string()),
    };
    let text = match std::fs::read_to_string(&config_path) {
        Ok(t) => t,
        Err(e) => return usage(format!("cannot read {}: {e}", config_path.display())),
    };
    let mut overrides = a.set.clone();
    if let Some(s) = a.seed {
        overrides.push(format!("seed={s}"));
    }
    let cfg = match TrainConfig::from_toml(&text, &overrides) {
        Ok(c) => c,
        Err(e) => return usage(format!("{}: {}", config_path.display(), e.to_string().replace('\n', " "))),
    };
    let stem = config_path.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
    let out = match (&a.resume, a.out) {
        (Some(dir), _) => dir.clone(),
        (None, Some(o)) => o,
        (None, None) => PathBuf::from(format!("runs/{stem}-s{}", cfg.seed)),
    };
    // --force replaces a run's files: never the config being trained from.
    let inside = |dir: &PathBuf| {
        let parent = config_path.canonicalize().ok().and_then(|p| p.parent().map(|p| p.to_path_buf()));
        parent.is_some() && parent == dir.canonicalize().ok()
    };
    if a.force && inside(&out) {
        return usage(format!(
            "--force would replace {} inside the run folder {}; keep configs outside run folders",
            config_path.display(),
            out.display()
        ));
    }
    let opts = trustrl_learn::runner::RunOptions {
        resume: a.resume.is_some(),
        force: a.force,
        stop_at: a.stop_at,
        ..Default::default()
    };
    // A live progress line on a terminal; elsewhere a line every tenth of the run.
    let tty = std::io::stderr().is_terminal();
    let (mut recent, mut next_report, mut last_draw) =
        (std::collections::VecDeque::new(), 0, std::time::Instant::now());
    let outcome = trustrl_learn::runner::run(&cfg, &out, &opts, |s| {
        // Against the steps the run will take: whole rollouts may pass total_timesteps (SB3's rule).
        let total = s.planned_timesteps;
        let sps = s.steps_per_s;
        if !s.episode_return.is_nan() {
            recent.push_back(s.episode_return);
            if recent.len() > 20 {
                recent.pop_front();
            }
        }
        let ret = if recent.is_empty() { f64::NAN } else { recent.iter().sum::<f64>() / recent.len() as f64 };
        let eta = (total.saturating_sub(s.timesteps)) as f64 / sps.max(1.0);
        let line = format!(
            "{:>9}/{} steps  {:>8.0} steps/s  recent return {:>7.1}  ETA {:>5.1} s",
            s.timesteps, total, sps, ret, eta
        );
        if tty && last_draw.elapsed().as_millis() >= 100 {
            eprint!("\r{line}   ");
            let _ = std::io::stderr().flush();
            last_draw = std::time::Instant::now();
        } else if !tty && s.timesteps >= next_report {
            eprintln!("{line}");
            next_report = s.timesteps + total / 10;
        }
    })
    .map_err(|e| match e {
        LearnError::Config(_) | LearnError::RunFolder(_) => anyhow::Error::new(crate::UsageError(e.to_string())),
        LearnError::Env(trustrl_env::EnvError::InvalidConfig(_) | trustrl_env::EnvError::UnknownEnv { .. }) => {
            anyhow::Error::new(crate::UsageError(format!("{}: {e}", config_path.display())))
        }
        other => other.into(),
    })?;
    if tty {
        eprintln!();
    }
    let summary = match outcome {
        trustrl_learn::runner::Outcome::Finished(s) => s,
        trustrl_learn::runner::Outcome::Stopped { timesteps } => {
            outln!(
                "stopped after {timesteps} steps with a checkpoint; continue with: trustrl train --resume {}",
                out.display()
            )?;
            return Ok(ExitCode::SUCCESS);
        }
    };
    outln!(
        "{} {} seed {}: eval return {:.1} ± {:.1} over {} episodes; {} steps in {:.2} s ({:.0} steps/s); run folder {}",
        summary.algo,
        summary.env,
        summary.seed,
        summary.eval_mean_return,
        summary.eval_std_return,
        summary.eval_episodes,
        summary.env_steps,
        summary.wall_clock_s,
        summary.steps_per_s,
        out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}
