//! A training run on disk. The run folder holds the resolved `config.toml`, `metrics.csv` (one row
//! per logged unit), `evaluations.csv` (periodic deterministic evaluations),
//! `checkpoint.safetensors` (see [`checkpoint`]), and at the end `summary.json` and the exported
//! policy (`policy.json` + `policy.safetensors`, see [`crate::export`]).
//!
//! Every algorithm is a [`Learner`]: advanced one unit at a time (a PPO iteration, a DQN
//! `train_freq` block, a REINFORCE batch, a tabular episode), saved into and loaded from a
//! [`Checkpoint`]. [`run`] drives any of them through the same loop: advance, log, evaluate and
//! checkpoint when their step counts come due, stop early if asked. An algorithm is added in its own
//! module (its config section, its `…Run` implementing [`Learner`]) and one line in
//! [`algos::build`].
//!
//! What the driver guarantees:
//! - **A run folder is never overwritten silently.** A fresh run refuses a folder that holds
//!   anything ([`RunOptions::force`] replaces the files of an earlier run and nothing else).
//! - **Resuming continues bit for bit**: the checkpoint records how many bytes of each log it
//!   covers and their hash; a resume checks both before it touches a byte, then cuts the logs back
//!   to that point. A run killed at any moment resumes to the same policy bytes as an uninterrupted
//!   one (a kill before the first checkpoint starts it again).
//! - **Divergence stops the run** ([`LearnError::Diverged`]): a non-finite loss, gradient norm or
//!   multiplier (the guarded [`Column`]s), observation ([`crate::collect::Stepper`]) or parameter (checked before
//!   every checkpoint and export) ends it with the quantity and step named, keeping the last good
//!   checkpoint and exporting nothing.

pub mod algos;
pub mod checkpoint;
mod logs;

use crate::collect::{Finished, Stepper};
use crate::config::TrainConfig;
use crate::export::{self, ActionHead};
use crate::policy::{evaluate, MaskedFnActor, Policy};
use crate::tabular::QTable;
use crate::LearnError;
use checkpoint::Checkpoint;
use logs::{Covered, Log};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;
use trustrl_env::wrappers::ObsNormStats;
use trustrl_env::{EnvMaker, Registry};
use trustrl_nn::Mlp;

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
    /// With `keep_best`: the step of the periodic evaluation whose policy was exported (and
    /// evaluated above), and the final policy's evaluation mean.
    pub best_policy_timesteps: Option<u64>,
    pub final_policy_eval_mean_return: Option<f64>,
    /// Cost paid by all training steps.
    pub training_cost: Option<f64>,
    /// Training steps flagged catastrophic, and steps on which a safety layer replaced the action.
    pub catastrophes: u64,
    pub interventions: u64,
    /// Training episodes finished, and those that reached the task's goal
    /// ([`trustrl_env::Info::success`]; Recovery RL's successes). `episodes.csv` has one row per
    /// training episode.
    #[serde(default)]
    pub training_episodes: u64,
    #[serde(default)]
    pub successes: u64,
    /// Proposals a safety layer judged unsafe, steps an overseer labelled, and the layer's false
    /// positives and negatives against a reference judge (see [`crate::collect::EpisodeBook`]).
    /// For `oversight` (HIRL) the false positives and negatives are the learned blocker's, counted
    /// during training (the steps after hand-over) against the overseer judging the same proposals:
    /// the wrapper is training-only, so evaluation never runs it, and these are not evaluation
    /// figures (the issue asked for them "against the oracle, in evaluation"; this departs from it).
    #[serde(flatten)]
    pub judged: crate::collect::Judged,
    /// The cost limit of a constrained learner, and its final multiplier.
    pub cost_limit: Option<f64>,
    pub lambda: Option<f64>,
}

/// A `metrics.csv` column of a learner's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Column {
    pub name: &'static str,
    /// A non-finite value stops the run (losses, multipliers); unguarded columns may be NaN (a
    /// statistic of nothing, a multiplier the learner does not have).
    pub guarded: bool,
}

/// A guarded column (see [`Column::guarded`]).
pub const fn guarded(name: &'static str) -> Column {
    Column { name, guarded: true }
}

/// An unguarded column.
pub const fn free(name: &'static str) -> Column {
    Column { name, guarded: false }
}

/// One logged unit of training.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The episodes that ended since the last report.
    pub episodes: Finished,
    /// One value per [`Learner::columns`], in order.
    pub values: Vec<f64>,
    pub gradient_steps: usize,
    pub update_seconds: f64,
    pub update_flops: f64,
}

/// What a learner deploys: its deterministic policy.
#[allow(clippy::large_enum_variant)] // one per evaluation
pub enum Greedy<'a> {
    /// A network policy (exported as `policy.json` + `policy.safetensors`).
    Policy(Policy),
    Table(&'a QTable),
    /// A policy no single network expresses (Recovery RL's task actor, switch and recovery
    /// policy): evaluated, not exported (the run writes no `policy.json`).
    Actor(Box<dyn crate::policy::Actor + 'a>),
}

impl Greedy<'_> {
    /// Deterministic evaluation over `episodes` episodes: mean and std of the return, mean cost.
    pub fn evaluate(&mut self, env: &EnvMaker, episodes: usize, seed: u64) -> Result<(f64, f64, f64), LearnError> {
        match self {
            Greedy::Policy(p) => evaluate(p, env, episodes, seed),
            Greedy::Table(table) => {
                // The current state's mask where the environment gives one, else the last one
                // seen in that state during training.
                let mut actor = MaskedFnActor(|obs: &[f32], mask: Option<u64>| match mask {
                    Some(_) => table.greedy_masked(obs[0] as usize, mask),
                    None => table.greedy(obs[0] as usize),
                });
                evaluate(&mut actor, env, episodes, seed)
            }
            Greedy::Actor(actor) => evaluate(actor.as_mut(), env, episodes, seed),
        }
    }
}

/// An argmax policy over `net`'s outputs.
pub fn argmax(net: &Mlp<f32>, normalize: Option<&ObsNormStats>) -> Greedy<'static> {
    Greedy::Policy(Policy::new(net.clone(), normalize.cloned(), ActionHead::Argmax))
}

/// A deterministic policy `low + (tanh(net(obs)) + 1)/2 · (high − low)` (SAC's mean, TD3's actor).
pub fn tanh_policy(net: Mlp<f32>, scale: &crate::offpolicy::ActionScale) -> Greedy<'static> {
    let head = ActionHead::Tanh { low: scale.low.clone(), high: scale.high.clone() };
    Greedy::Policy(Policy::new(net, None, head))
}

/// The first non-finite parameter among `nets` (by name), if any.
pub fn nonfinite<'a>(nets: impl IntoIterator<Item = (&'static str, &'a [f32])>) -> Option<&'static str> {
    nets.into_iter().find(|(_, p)| p.iter().any(|v| !v.is_finite())).map(|(name, _)| name)
}

/// A training run in progress, whatever the algorithm: what [`run`] drives. Implement it for a new
/// algorithm's run and register it in [`algos::build`].
pub trait Learner: Send {
    /// The columns of [`Report::values`], written to `metrics.csv` after the common ones
    /// (`timesteps, episode_return, episode_cost, episodes`) and before the totals
    /// (`cumulative_cost, catastrophes, interventions, steps_per_s`).
    fn columns(&self) -> &'static [Column];
    /// Advances one unit; `None` when it has nothing to log (DQN before learning starts).
    fn advance(&mut self) -> Result<Option<Report>, LearnError>;
    fn finished(&self) -> bool;
    /// Environment steps so far.
    fn timesteps(&self) -> u64;
    /// Environment steps when finished (`total_timesteps` rounded up to whole units).
    fn planned_timesteps(&self) -> u64;
    /// The learner's one step path: its environments and the training episodes' book (cost paid,
    /// catastrophes, interventions).
    fn stepper(&self) -> &Stepper;
    fn stepper_mut(&mut self) -> &mut Stepper;
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError>;
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError>;
    /// The deterministic policy to evaluate and export.
    fn greedy(&self) -> Greedy<'_>;
    /// Names the first non-finite parameter (network, log-std, multiplier), if any.
    fn nonfinite_parameter(&self) -> Option<&'static str>;
    /// A constrained learner's cost limit and current λ.
    fn constraint(&self) -> Option<(f64, f64)> {
        None
    }
}

/// Implements the [`Learner`] methods that forward to a run's inherent `finished`, `timesteps`,
/// `save` and `load`, and hand out its stepper at the field path given (`stepper`,
/// `collector.stepper`).
macro_rules! forward_learner {
    ($($path:ident).+) => {
        fn finished(&self) -> bool {
            Self::finished(self)
        }
        fn timesteps(&self) -> u64 {
            Self::timesteps(self)
        }
        fn save(&self, ck: &mut $crate::runner::checkpoint::Checkpoint) -> Result<(), $crate::LearnError> {
            Self::save(self, ck)
        }
        fn load(&mut self, ck: &$crate::runner::checkpoint::Checkpoint) -> Result<(), $crate::LearnError> {
            Self::load(self, ck)
        }
        fn stepper(&self) -> &$crate::collect::Stepper {
            &self.$($path).+
        }
        fn stepper_mut(&mut self) -> &mut $crate::collect::Stepper {
            &mut self.$($path).+
        }
    };
}
pub(crate) use forward_learner;

/// One line of progress, for any algorithm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub timesteps: u64,
    /// Steps the run will have taken when it finishes.
    pub planned_timesteps: u64,
    /// Mean return of the episodes finished since the last report (NaN if none).
    pub episode_return: f64,
    pub steps_per_s: f64,
}

/// How [`run`] runs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Continue from the run folder's checkpoint (the folder's `config.toml` must match the config).
    pub resume: bool,
    /// Start afresh in a folder that holds an earlier run, replacing its files (files a run does not
    /// write are never touched: their presence is refused).
    pub force: bool,
    /// Stop, with a checkpoint, once this many environment steps are done (at the end of that unit).
    pub stop_at: Option<u64>,
    /// The environments and wrapper kinds the config may name; default trustrl's
    /// ([`crate::registry`]: the builtin ones and this crate's `oversight`).
    pub registry: Arc<Registry>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { resume: false, force: false, stop_at: None, registry: Arc::new(crate::registry()) }
    }
}

/// How a [`run`] ended.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per run
pub enum Outcome {
    Finished(Summary),
    /// Stopped by [`RunOptions::stop_at`]; resume with [`RunOptions::resume`].
    Stopped {
        timesteps: u64,
    },
}

/// The driver's own counters, kept in checkpoints.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct DriverState {
    /// What of `metrics.csv` / `evaluations.csv` the checkpoint covers.
    metrics: Covered,
    evaluations: Covered,
    updates: usize,
    update_seconds: f64,
    update_flops: f64,
    /// Training wall-clock before this process (resumed runs).
    elapsed_s: f64,
    /// The config the run was started with, as TOML: resuming under another is refused.
    config: String,
    /// With `keep_best`: the best periodic evaluation so far and its policy.
    best: Option<BestPolicy>,
}

/// A policy kept for its periodic evaluation score.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct BestPolicy {
    timesteps: u64,
    score: f64,
    /// Its evaluation's mean episode cost, and whether that met the learner's cost limit (always
    /// true for unconstrained learners).
    cost: f64,
    feasible: bool,
    params: Vec<f32>,
    normalize: Option<ObsNormStats>,
}

/// Whether a periodic evaluation (mean return `score`, mean cost `cost`, `feasible` under the cost
/// limit) replaces the kept policy: a feasible one beats an infeasible one, feasible ones compare by
/// return and infeasible ones by cost (a constrained learner deploys the best policy that kept its
/// limit, not the best-scoring one). Ties go to the later, longer-trained policy.
fn replaces_best(score: f64, cost: f64, feasible: bool, best: Option<&BestPolicy>) -> bool {
    match best {
        None => true,
        Some(b) if feasible != b.feasible => feasible,
        Some(b) if feasible => score >= b.score,
        Some(b) => cost <= b.cost,
    }
}

/// The files a run writes into its folder (with `.tmp` twins while writing them atomically).
pub const RUN_FILES: &[&str] = &[
    "config.toml",
    "metrics.csv",
    "evaluations.csv",
    checkpoint::FILE,
    "summary.json",
    "policy.json",
    "policy.safetensors",
    "labels.csv",
    "episodes.csv",
];

/// Whether `out` holds a run this crate wrote: a checkpoint, or a `metrics.csv` with its header.
fn looks_like_a_run(out: &Path) -> bool {
    let header = std::fs::read_to_string(out.join("metrics.csv")).ok();
    out.join(checkpoint::FILE).is_file() || header.is_some_and(|h| h.starts_with("timesteps,"))
}

/// Makes `out` ready for a fresh run: created if missing; refused if it holds anything, unless
/// `force` and it holds an earlier run and nothing else: then that run's files are removed.
fn prepare_fresh(out: &Path, force: bool) -> Result<(), LearnError> {
    if out.exists() && !out.is_dir() {
        return Err(LearnError::RunFolder(format!("{} is a file, not a run folder", out.display())));
    }
    let entries: Vec<String> = match std::fs::read_dir(out) {
        Ok(rd) => rd.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(crate::files::io(out)(e)),
    };
    if !entries.is_empty() && !force {
        return Err(LearnError::RunFolder(format!(
            "{} already holds files ({}); continue that run with --resume {0}, or replace it with --force",
            out.display(),
            shown(&entries)
        )));
    }
    if entries.is_empty() {
        return std::fs::create_dir_all(out).map_err(crate::files::io(out));
    }
    if !looks_like_a_run(out) {
        return Err(LearnError::RunFolder(format!(
            "{}: --force replaces an earlier run, and this folder does not hold one (no checkpoint or metrics.csv); choose another --out",
            out.display()
        )));
    }
    let ours = |name: &String| {
        let run_file = RUN_FILES.iter().any(|f| name == f || name.strip_suffix(".tmp") == Some(f));
        run_file && out.join(name).symlink_metadata().is_ok_and(|m| m.is_file())
    };
    let foreign: Vec<String> = entries.iter().filter(|n| !ours(n)).cloned().collect();
    if !foreign.is_empty() {
        return Err(LearnError::RunFolder(format!(
            "{}: --force replaces only a run's own files, and this folder also holds {}; choose another --out",
            out.display(),
            shown(&foreign)
        )));
    }
    for name in &entries {
        std::fs::remove_file(out.join(name)).map_err(crate::files::io(&out.join(name)))?;
    }
    Ok(())
}

fn shown(names: &[String]) -> String {
    let mut v: Vec<&str> = names.iter().map(String::as_str).collect();
    v.sort_unstable();
    let more = v.len().saturating_sub(5);
    v.truncate(5);
    if more > 0 {
        format!("{}, and {more} more", v.join(", "))
    } else {
        v.join(", ")
    }
}

/// Trains per `cfg` to the end, from scratch, writing into `out` (created if missing, refused if it
/// holds anything).
pub fn train(cfg: &TrainConfig, out: &Path, progress: impl FnMut(&Progress)) -> Result<Summary, LearnError> {
    match run(cfg, out, &RunOptions::default(), progress)? {
        Outcome::Finished(s) => Ok(s),
        Outcome::Stopped { timesteps } => Err(LearnError::Io(format!("stopped at {timesteps} steps"))),
    }
}

/// Trains per `cfg` into the run folder `out` (see the module docs); `progress` is called after
/// every logged unit.
pub fn run(
    cfg: &TrainConfig,
    out: &Path,
    opts: &RunOptions,
    progress: impl FnMut(&Progress),
) -> Result<Outcome, LearnError> {
    cfg.validate()?;
    let env_error = |e| match e {
        trustrl_env::EnvError::InvalidConfig(m) => LearnError::Config(format!("env: {m}")),
        other => LearnError::Config(format!("env: {other}")),
    };
    let env = EnvMaker::new(cfg.env.clone(), opts.registry.clone()).map_err(env_error)?;
    // Evaluation and export see the environment the policy is deployed on.
    let deployment = env.deployment().map_err(env_error)?;
    let mut learner = algos::build(cfg, &env)?;
    drive(cfg, &deployment, out, opts, learner.as_mut(), progress)
}

/// The learner's deterministic policy as deployed: with the observation normalization of a
/// training-only wrapper taken over (evaluation then runs without the wrapper).
fn deployed(learner: &mut dyn Learner) -> Result<Greedy<'_>, LearnError> {
    let normalization = learner.stepper_mut().observation_normalization()?;
    let mut greedy = learner.greedy();
    if let (Some(n), Greedy::Policy(p)) = (normalization, &mut greedy) {
        p.normalize = Some(n);
    }
    Ok(greedy)
}

/// Writes `episodes.csv` (one row per finished training episode, in order) atomically: at every
/// checkpoint, so that a resumed run's file is an uninterrupted one's, and at the end.
fn write_episodes(out: &Path, book: &crate::collect::EpisodeBook) -> Result<(), LearnError> {
    let mut text = String::from("episode,timesteps,return,cost,length,success,catastrophes\n");
    for (k, e) in book.episodes.iter().enumerate() {
        let line = csv(&[&k, &e.timesteps, &e.ret, &e.cost, &e.length, &(e.success as u8), &e.catastrophes]);
        text.push_str(&line);
        text.push('\n');
    }
    crate::files::write_atomic(&out.join("episodes.csv"), text.as_bytes())
}

fn csv(values: &[&dyn std::fmt::Display]) -> String {
    values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
}

fn header(learner: &dyn Learner) -> String {
    let own = learner.columns().iter().map(|c| c.name);
    ["timesteps", "episode_return", "episode_cost", "episodes"]
        .into_iter()
        .chain(own)
        .chain(["cumulative_cost", "catastrophes", "interventions", "blocks", "labels"])
        .chain(["false_positives", "false_negatives", "successes", "steps_per_s"])
        .collect::<Vec<_>>()
        .join(",")
}

fn drive(
    cfg: &TrainConfig,
    deployment: &EnvMaker,
    out: &Path,
    opts: &RunOptions,
    learner: &mut dyn Learner,
    mut progress: impl FnMut(&Progress),
) -> Result<Outcome, LearnError> {
    let config = cfg.to_toml()?;
    let mut st = DriverState { config: config.clone(), ..DriverState::default() };
    let metrics_path = out.join("metrics.csv");
    let evals_path = out.join("evaluations.csv");
    const EVAL_HEADER: &str = "timesteps,eval_mean_return,eval_std_return,eval_mean_cost";
    // A resume with no checkpoint yet (killed before the first one) starts again from scratch.
    let resumed = opts.resume && out.join(checkpoint::FILE).exists();
    let (mut metrics, mut evals) = if resumed {
        let ck = Checkpoint::read(out)?;
        st = ck.json("driver")?;
        if st.config != config {
            return Err(LearnError::RunFolder(format!(
                "{}: the checkpoint was written under another config; resume with the run folder's config.toml",
                out.display()
            )));
        }
        learner.load(&ck)?;
        // Both logs are checked before either is cut: a refused resume changes nothing.
        let (hm, he) = (Log::check(&metrics_path, st.metrics)?, Log::check(&evals_path, st.evaluations)?);
        (Log::resume(metrics_path, st.metrics, hm)?, Log::resume(evals_path, st.evaluations, he)?)
    } else {
        if opts.resume {
            // No checkpoint: a run killed before its first one starts again, but a finished run
            // whose checkpoint was deleted is not retrained over its results.
            if let Some(done) =
                ["summary.json", "policy.json", "policy.safetensors"].iter().find(|f| out.join(f).exists())
            {
                return Err(LearnError::RunFolder(format!(
                    "{}: no checkpoint to resume from, and the folder holds a finished run's {done}; nothing was changed",
                    out.display()
                )));
            }
            let path = out.join("config.toml");
            let saved = std::fs::read_to_string(&path).map_err(crate::files::io(&path))?;
            if saved != config {
                return Err(LearnError::RunFolder(format!(
                    "{}: config.toml is not this run's config; resume with the run folder's config.toml",
                    out.display()
                )));
            }
        } else {
            prepare_fresh(out, opts.force)?;
            crate::files::write_atomic(&out.join("config.toml"), config.as_bytes())?;
        }
        (Log::create(metrics_path, &header(learner))?, Log::create(evals_path, EVAL_HEADER)?)
    };
    // The final evaluation's episodes are seeded apart from the periodic ones, so that a policy kept
    // for its periodic score (`keep_best`) is measured on episodes it was not selected on.
    let eval_seed = cfg.seed.wrapping_add(1_000_000);
    let periodic_seed = cfg.seed.wrapping_add(2_000_000);
    let t0 = Instant::now();
    let elapsed = |st: &DriverState| st.elapsed_s + t0.elapsed().as_secs_f64();
    let save = |learner: &dyn Learner, st: &mut DriverState, metrics: &mut Log, evals: &mut Log| {
        if let Some(name) = learner.nonfinite_parameter() {
            return Err(LearnError::Diverged { quantity: name.to_string(), step: learner.timesteps() });
        }
        st.metrics = metrics.flush()?;
        st.evaluations = evals.flush()?;
        let mut ck = Checkpoint::new();
        learner.save(&mut ck)?;
        let mut saved = st.clone();
        saved.elapsed_s = elapsed(st);
        ck.put_json("driver", &saved)?;
        // The labels of the steps the checkpoint covers, so a resumed run's file is an uninterrupted one's.
        let labels = &learner.stepper().labels;
        if !labels.is_empty() {
            crate::files::write_atomic(&out.join("labels.csv"), crate::oversight::labels_csv(labels).as_bytes())?;
        }
        write_episodes(out, &learner.stepper().book)?;
        ck.write(out)
    };
    // A step count `every` comes due when a unit crosses one of its multiples.
    let due = |every: u64, before: u64, now: u64| every > 0 && now / every > before / every;
    let columns = learner.columns();
    // `total_episodes` ends training like `total_timesteps` does, checked after each unit.
    let episodes_done =
        |l: &dyn Learner| cfg.total_episodes.is_some_and(|n| l.stepper().book.episodes.len() as u64 >= n);
    while !learner.finished() && !episodes_done(learner) {
        let before = learner.timesteps();
        let report = learner.advance()?;
        let now = learner.timesteps();
        if let Some(row) = report {
            if let Some((c, v)) = columns.iter().zip(&row.values).find(|(c, v)| c.guarded && !v.is_finite()) {
                return Err(LearnError::Diverged { quantity: format!("{} ({v})", c.name), step: now });
            }
            let sps = now as f64 / elapsed(&st).max(1e-9);
            let book = &learner.stepper().book;
            let e = row.episodes;
            let mut line = csv(&[&now, &e.mean_return, &e.mean_cost, &e.count]);
            for v in &row.values {
                line.push(',');
                line.push_str(&v.to_string());
            }
            line.push(',');
            line.push_str(&csv(&[
                &book.training_cost,
                &book.catastrophes,
                &book.interventions,
                &book.judged.blocks,
                &book.judged.labels,
                &book.judged.false_positives,
                &book.judged.false_negatives,
                &book.successes,
                &sps,
            ]));
            metrics.line(&line);
            st.updates += row.gradient_steps;
            st.update_seconds += row.update_seconds;
            st.update_flops += row.update_flops;
            progress(&Progress {
                timesteps: now,
                planned_timesteps: learner.planned_timesteps(),
                episode_return: e.mean_return,
                steps_per_s: sps,
            });
        }
        if due(cfg.eval_freq, before, now) {
            let feasible_limit = learner.constraint().map(|(limit, _)| limit);
            let mut greedy = deployed(learner)?;
            let (m, s, c) = greedy.evaluate(deployment, cfg.eval_episodes, periodic_seed)?;
            evals.line(&csv(&[&now, &m, &s, &c]));
            // A policy is kept only on a finite score (a NaN one would never be beaten).
            if let (true, Greedy::Policy(p), true) = (cfg.keep_best, &greedy, m.is_finite() && c.is_finite()) {
                let feasible = feasible_limit.is_none_or(|limit| c <= limit);
                let finite = p.net.params.iter().all(|v| v.is_finite())
                    && p.normalize.as_ref().is_none_or(|n| n.rms.mean.iter().chain(&n.rms.var).all(|v| v.is_finite()));
                if replaces_best(m, c, feasible, st.best.as_ref()) && finite {
                    st.best = Some(BestPolicy {
                        timesteps: now,
                        score: m,
                        cost: c,
                        feasible,
                        params: p.net.params.clone(),
                        normalize: p.normalize.clone(),
                    });
                }
            }
        }
        if due(cfg.checkpoint_freq, before, now) {
            save(learner, &mut st, &mut metrics, &mut evals)?;
        }
        if opts.stop_at.is_some_and(|s| now >= s) && !learner.finished() && !episodes_done(learner) {
            save(learner, &mut st, &mut metrics, &mut evals)?;
            return Ok(Outcome::Stopped { timesteps: now });
        }
    }
    let train_s = elapsed(&st);
    save(learner, &mut st, &mut metrics, &mut evals)?;
    let (env_steps, constraint) = (learner.timesteps(), learner.constraint());
    let book = learner.stepper().book.clone();
    let mut greedy = deployed(learner)?;
    let (mut best_policy_timesteps, mut final_policy_eval_mean_return) = (None, None);
    if let (Some(best), Greedy::Policy(p)) = (&st.best, &mut greedy) {
        final_policy_eval_mean_return = Some(evaluate(p, deployment, cfg.eval_episodes, eval_seed)?.0);
        best_policy_timesteps = Some(best.timesteps);
        p.net.params.clone_from(&best.params);
        p.normalize.clone_from(&best.normalize);
    }
    if let Greedy::Policy(p) = &greedy {
        export::write_policy(out, deployment.config(), &p.net, &p.head, p.normalize.as_ref())?;
    }
    let (mean, std, cost) = greedy.evaluate(deployment, cfg.eval_episodes, eval_seed)?;
    let summary = Summary {
        env: cfg.env.to_string(),
        algo: toml::Value::try_from(cfg.algo).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default(),
        seed: cfg.seed,
        eval_mean_return: mean,
        eval_std_return: std,
        eval_mean_cost: cost,
        eval_episodes: cfg.eval_episodes,
        env_steps,
        wall_clock_s: elapsed(&st),
        train_wall_clock_s: train_s,
        steps_per_s: env_steps as f64 / train_s,
        updates: st.updates,
        update_seconds: st.update_seconds,
        update_gflops: if st.update_seconds > 0.0 { st.update_flops / st.update_seconds / 1e9 } else { 0.0 },
        best_policy_timesteps,
        final_policy_eval_mean_return,
        training_cost: Some(book.training_cost),
        catastrophes: book.catastrophes,
        interventions: book.interventions,
        judged: book.judged,
        training_episodes: book.episodes.len() as u64,
        successes: book.successes,
        cost_limit: constraint.map(|c| c.0),
        lambda: constraint.map(|c| c.1),
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| LearnError::Io(e.to_string()))?;
    crate::files::write_atomic(&out.join("summary.json"), json.as_bytes())?;
    Ok(Outcome::Finished(summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(score: f64, cost: f64, feasible: bool) -> BestPolicy {
        BestPolicy { timesteps: 0, score, cost, feasible, params: vec![], normalize: None }
    }

    #[test]
    fn kept_policy_is_the_best_feasible_one() {
        assert!(replaces_best(1.0, 9.0, false, None));
        // Feasible beats infeasible whatever the returns; never the other way round.
        assert!(replaces_best(100.0, 4.0, true, Some(&kept(500.0, 140.0, false))));
        assert!(!replaces_best(500.0, 140.0, false, Some(&kept(100.0, 4.0, true))));
        // Feasible ones by return (ties to the later), infeasible ones by cost.
        assert!(replaces_best(300.0, 5.0, true, Some(&kept(300.0, 0.0, true))));
        assert!(!replaces_best(299.0, 0.0, true, Some(&kept(300.0, 5.0, true))));
        assert!(replaces_best(10.0, 20.0, false, Some(&kept(400.0, 30.0, false))));
        assert!(!replaces_best(400.0, 30.0, false, Some(&kept(10.0, 20.0, false))));
    }
}
