//! # trustrl-report
//!
//! What a study of trustrl runs reports, shared by `trustrl study` and the Python package
//! (`trustrl.study`, `python -m trustrl.sweep` on Ray), so that a study gives the same files
//! however its runs were trained.
//!
//! Principal items: [`write_study`] takes one [`RunResult`] per run folder (from
//! [`trustrl_learn::study::analyze`]) and writes `study.md` (means, then interquartile means with
//! bootstrap intervals and probabilities of improvement; Recovery RL's successes-per-violation
//! table where a run reached its goal), `study.json` and the plots of [`plot`]: `study.png`
//! (return and cost against steps), `catastrophes.png` and `ratio.png` where they apply.
//! [`analyze_runs`] builds the results from `(config name, seed, folder)` triples.
//! Errors are [`ReportError`]s: [`ReportError::Input`] for run folders that cannot be read as runs.

pub mod plot;

use std::path::{Path, PathBuf};
use trustrl_learn::stats::Bootstrap;
use trustrl_learn::study::{analyze, markdown, outcomes, statistics, statistics_markdown, RunResult};
use trustrl_learn::LearnError;

/// Errors of a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A run folder that is not a readable run (missing or malformed metrics).
    #[error("{0}")]
    Input(String),
    /// A plot could not be drawn or written.
    #[error("drawing {0}")]
    Draw(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Learn(#[from] LearnError),
}

pub type Result<T, E = ReportError> = std::result::Result<T, E>;

/// One run of a study: its config's name, seed and run folder.
#[derive(Debug, Clone)]
pub struct StudyRun {
    pub name: String,
    pub seed: u64,
    pub dir: PathBuf,
}

/// The results of finished runs ([`analyze`]), with successes and violations counted over the
/// first `episodes` training episodes of each (`None`: all).
pub fn analyze_runs(runs: &[StudyRun], cost_limit: f64, episodes: Option<usize>) -> Result<Vec<RunResult>> {
    runs.iter()
        .map(|r| {
            let mut res = analyze(&r.dir, &r.name, r.seed, cost_limit)?;
            if episodes.is_some() {
                res.outcomes = outcomes(&r.dir, episodes)?;
            }
            Ok(res)
        })
        .collect()
}

/// What [`write_study`] wrote.
#[derive(Debug, Clone)]
pub struct StudyReport {
    /// `study.md`'s text.
    pub table: String,
    /// Whether `catastrophes.png` and `ratio.png` were drawn (they are only where they apply).
    pub catastrophes: bool,
    pub ratio: bool,
}

/// Writes `study.md`, `study.json` and the plots of `results` (one per folder of `dirs`, in the
/// same order) into `out`. `cost_limit` is the table's overshoot column and the plot's line;
/// `episodes` bounds the ratio curve as in [`analyze_runs`].
pub fn write_study(
    results: &[RunResult],
    dirs: &[PathBuf],
    out: &Path,
    cost_limit: f64,
    episodes: Option<usize>,
    bootstrap: &Bootstrap,
    bootstrap_seed: u64,
) -> Result<StudyReport> {
    std::fs::create_dir_all(out)?;
    let stats = statistics(results, bootstrap, bootstrap_seed);
    let table = format!("{}\n{}", markdown(results, cost_limit), statistics_markdown(&stats));
    std::fs::write(out.join("study.md"), &table)?;
    let json = serde_json::json!({ "runs": results, "statistics": stats });
    let text = serde_json::to_string_pretty(&json).map_err(|e| ReportError::Input(format!("study.json: {e}")))?;
    std::fs::write(out.join("study.json"), text)?;
    plot::draw(dirs, &out.join("study.png"), 100, Some(cost_limit))?;
    let catastrophes = plot::draw_catastrophes(dirs, &out.join("catastrophes.png"), 100)?;
    let ratio = plot::draw_ratio(dirs, &out.join("ratio.png"), episodes)?;
    Ok(StudyReport { table, catastrophes, ratio })
}
