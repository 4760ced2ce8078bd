//! `trustrl study`: trains every config over several seeds (in parallel, one run per core), then
//! writes `study.md` (the tables of [`trustrl_learn::study`]: means, then interquartile means with
//! bootstrap intervals and probabilities of improvement), `study.json` (`runs`: every run's figures;
//! `statistics`: the robust statistics; see [`trustrl_report::write_study`]) and `study.png` (return and cost against steps, with the
//! cost limit). Where some run reached its task's goal, `study.md` also has Recovery RL's
//! successes-per-violation table and `ratio.png` its curve against training episodes.

use crate::usage;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use trustrl_learn::config::TrainConfig;
use trustrl_learn::stats::{Bootstrap, DEFAULT_REPS};
use trustrl_report::{analyze_runs, write_study, StudyRun};

#[derive(clap::Args)]
pub struct Args {
    /// Training configs; the first is the baseline the return ratio is taken against.
    #[arg(required = true)]
    configs: Vec<PathBuf>,
    /// Seeds 0..N.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Runs at a time (each on one core).
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// The cost limit of the table's overshoot column and the plot's line.
    #[arg(long, default_value_t = 25.0)]
    cost_limit: f64,
    /// Study folder: one run folder `<config name>-s<seed>` per run, and the reports.
    #[arg(long)]
    out: PathBuf,
    /// Re-evaluate every run's exported policy deterministically over this many episodes (seeds
    /// 3,000,000 + 1000·seed, apart from training and the runs' own evaluations) and report that as
    /// the final return and cost; default: the runs' own final evaluation (`eval_episodes`).
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// Count successes and violations (the successes-per-violation table and `ratio.png`) over the
    /// first N training episodes of every run (runs may run longer); default: all of them.
    #[arg(long, value_name = "N")]
    episodes: Option<usize>,
    /// Reuse run folders that already hold a summary.json instead of training them again.
    #[arg(long)]
    reuse: bool,
    /// Replace runs already in the study folder (without it, a study refuses to train into a
    /// run folder that holds an earlier run; --reuse keeps the finished ones instead).
    #[arg(long)]
    force: bool,
    /// Bootstrap resamples per confidence interval of the interquartile means and probabilities of
    /// improvement.
    #[arg(long, default_value_t = DEFAULT_REPS)]
    bootstrap_reps: usize,
    /// Seed of the bootstrap's resampling: the same seed gives the same intervals.
    #[arg(long, default_value_t = 0)]
    bootstrap_seed: u64,
    /// Override a key in every config, e.g. --set total_timesteps=100000 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.jobs == 0 || a.seeds == 0 || a.episodes == Some(0) {
        return usage("--jobs, --seeds and --episodes must be at least 1");
    }
    let bootstrap = match Bootstrap::new(a.bootstrap_reps, 0.95) {
        Ok(b) => b,
        Err(e) => return usage(format!("--bootstrap-reps: {e}")),
    };
    let mut grid = Vec::new();
    for path in &a.configs {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) => return usage(format!("cannot read {}: {e}", path.display())),
        };
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("run").to_string();
        for seed in 0..a.seeds {
            let mut overrides = a.set.clone();
            overrides.push(format!("seed={seed}"));
            let cfg = match TrainConfig::from_toml(&text, &overrides) {
                Ok(c) => c,
                Err(e) => return usage(format!("{}: {}", path.display(), e.to_string().replace('\n', " "))),
            };
            grid.push((name.clone(), seed, cfg, a.out.join(format!("{name}-s{seed}"))));
        }
    }
    std::fs::create_dir_all(&a.out)?;
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..a.jobs.min(grid.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((name, seed, cfg, dir)) = grid.get(i) else { break };
                if a.reuse && dir.join("summary.json").exists() {
                    continue;
                }
                let opts = trustrl_learn::runner::RunOptions { force: a.force, ..Default::default() };
                match trustrl_learn::runner::run(cfg, dir, &opts, |_| {}) {
                    Ok(trustrl_learn::runner::Outcome::Finished(sm)) => eprintln!(
                        "{name} seed {seed}: eval return {:.2}, cost {:.1}; {:.0} s",
                        sm.eval_mean_return, sm.eval_mean_cost, sm.wall_clock_s
                    ),
                    Ok(trustrl_learn::runner::Outcome::Stopped { .. }) => {}
                    Err(e) => {
                        failures.lock().unwrap_or_else(|p| p.into_inner()).push(format!("{name} seed {seed}: {e}"))
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap_or_else(|p| p.into_inner());
    if !failures.is_empty() {
        let hint = if failures.iter().any(|f| f.contains("already holds files")) {
            " (a study folder with earlier runs: --reuse keeps the finished ones, --force replaces them)"
        } else {
            ""
        };
        anyhow::bail!("{} run(s) failed: {}{hint}", failures.len(), failures.join("; "));
    }
    let runs: Vec<StudyRun> = grid
        .iter()
        .map(|(name, seed, _, dir)| StudyRun { name: name.clone(), seed: *seed, dir: dir.clone() })
        .collect();
    let mut results = analyze_runs(&runs, a.cost_limit, a.episodes).map_err(super::report_error)?;
    if let Some(episodes) = a.eval_episodes {
        for (r, (_, _, cfg, dir)) in results.iter_mut().zip(&grid) {
            let (_, mut policy) = trustrl_learn::export::load_policy(dir).map_err(super::policy_arg_error)?;
            let seed = 3_000_000 + 1000 * r.seed;
            let env = trustrl_env::EnvMaker::new(cfg.env.clone(), std::sync::Arc::new(trustrl_learn::registry()))?
                .deployment()?;
            (r.eval_return, _, r.eval_cost) = trustrl_learn::policy::evaluate(&mut policy, &env, episodes, seed)?;
        }
    }
    let dirs: Vec<PathBuf> = runs.into_iter().map(|r| r.dir).collect();
    let report = write_study(&results, &dirs, &a.out, a.cost_limit, a.episodes, &bootstrap, a.bootstrap_seed)
        .map_err(super::report_error)?;
    let (table, catastrophes, ratio) = (report.table, report.catastrophes, report.ratio);
    outln!("{table}")?;
    let extra = [(catastrophes, ", catastrophes.png"), (ratio, ", ratio.png")];
    let extra: String = extra.iter().filter(|e| e.0).map(|e| e.1).collect();
    outln!("wrote {} (study.md, study.json, study.png{extra})", a.out.display())?;
    Ok(ExitCode::SUCCESS)
}
