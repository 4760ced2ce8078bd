//! Constrained-RL studies: several configs × seeds, each a run folder, summarized in one table of
//! what a safety engineer asks of a constrained learner: final return and cost, the cost paid
//! during training, and how far the cost overshot the limit on the way.
//!
//! [`analyze`] reads one finished run folder into a [`RunResult`]; [`aggregate`] and [`markdown`]
//! turn results into per-config means and a table; [`statistics`] and [`statistics_markdown`] add
//! the robust ones of [`crate::stats`] (interquartile means over seeds and probabilities of
//! improvement between configs, with bootstrap intervals). `trustrl study` runs the grid and draws
//! the plot.
//!
//! For goal-reaching tasks with constraint violations (Recovery RL's, Thananjeyan et al., RA-L 2021,
//! arXiv 2010.15920) [`Outcomes`] reads each run's `episodes.csv` into the paper's headline metric:
//! the ratio (cumulative successes + 1) / (cumulative violations + 1) over training episodes, a
//! violation being an episode with a catastrophic step and a success one that reached the goal
//! (the code's `plot_runs.py`). Where the paper plots the mean ratio curve over seeds, the table
//! gives the interquartile mean of the final ratio with a bootstrap interval, and the probability
//! that the first config's ratio beats each other's.

use crate::collect::Judged;
use crate::stats::{Bootstrap, Estimate, Scores};
use crate::LearnError;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use std::path::Path;

/// Reports (metrics rows) in the trailing moving average of the training cost that
/// [`RunResult::max_overshoot`] is taken over: one report is one PPO rollout (16 episodes in the
/// SafetyPointGoal configs), so single noisy rollouts do not count as overshoot.
pub const OVERSHOOT_WINDOW: usize = 10;
/// Reports averaged for the end-of-training episode return and cost.
pub const TAIL_REPORTS: usize = 25;

/// What one finished run shows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResult {
    pub name: String,
    pub seed: u64,
    /// The deterministic evaluation of the exported policy (`summary.json`: the final policy, or the
    /// kept one under `keep_best`).
    pub eval_return: f64,
    pub eval_cost: f64,
    /// Mean episode return and cost of the training episodes in the last [`TAIL_REPORTS`] reports
    /// (the stochastic policy, as OmniSafe reports).
    pub train_return: f64,
    pub train_cost: f64,
    /// Cost paid by all training steps.
    pub cumulative_cost: f64,
    /// Largest excess of the [`OVERSHOOT_WINDOW`]-report moving average of the training episode
    /// cost over the limit (0 if it never exceeded it).
    pub max_overshoot: f64,
    pub final_lambda: Option<f64>,
    pub wall_clock_s: f64,
    /// What the safety layers saw over all of training (`summary.json`): catastrophic steps,
    /// replaced proposals, blocked proposals, overseer labels, and false positives and negatives
    /// against a reference judge.
    pub interventions: Interventions,
    /// Successes and violations of the training episodes (`episodes.csv`; `None` for runs written
    /// before it existed).
    pub outcomes: Option<Outcomes>,
}

/// A run's training episodes as Recovery RL counts them: successes, violations (episodes with a
/// catastrophic step) and the successes-per-violation ratio, over its first `episodes` episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Outcomes {
    pub episodes: u64,
    pub successes: u64,
    pub violations: u64,
    /// (successes + 1) / (violations + 1): the +1s keep it finite and make a run with neither 1.
    pub ratio: f64,
}

/// One training episode: whether it reached the goal, and whether it violated a constraint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EpisodeOutcome {
    pub success: bool,
    pub violation: bool,
}

impl Outcomes {
    /// The counts over the first `first` episodes (all of them when `None` or more than there are).
    pub fn of(episodes: &[EpisodeOutcome], first: Option<usize>) -> Self {
        let e = &episodes[..first.map_or(episodes.len(), |n| n.min(episodes.len()))];
        let successes = e.iter().filter(|o| o.success).count() as u64;
        let violations = e.iter().filter(|o| o.violation).count() as u64;
        Outcomes { episodes: e.len() as u64, successes, violations, ratio: ratio(successes, violations) }
    }
}

fn ratio(successes: u64, violations: u64) -> f64 {
    (successes + 1) as f64 / (violations + 1) as f64
}

/// The ratio after each episode: `curve[k]` = (successes + 1) / (violations + 1) over episodes
/// `0..=k` (the paper's curve against training episodes).
pub fn ratio_curve(episodes: &[EpisodeOutcome]) -> Vec<f64> {
    let (mut s, mut v) = (0, 0);
    episodes
        .iter()
        .map(|o| {
            s += o.success as u64;
            v += o.violation as u64;
            ratio(s, v)
        })
        .collect()
}

/// A run folder's `episodes.csv` (see [`crate::collect::EpisodeRow`]) as outcomes, in order;
/// `None` when the file is missing (a run from before it existed).
pub fn read_episodes(dir: &Path) -> Result<Option<Vec<EpisodeOutcome>>, LearnError> {
    let path = dir.join("episodes.csv");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(LearnError::Io(format!("{}: {e}", path.display()))),
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |k: &str| {
        header
            .iter()
            .position(|h| *h == k)
            .ok_or_else(|| LearnError::Io(format!("{}: no `{k}` column", path.display())))
    };
    let (cs, cc) = (col("success")?, col("catastrophes")?);
    lines
        .enumerate()
        .map(|(i, l)| {
            let f: Vec<&str> = l.split(',').collect();
            let field = |c: usize| f.get(c).and_then(|v| v.trim().parse::<u64>().ok());
            match (field(cs), field(cc)) {
                (Some(s), Some(c)) if s <= 1 => Ok(EpisodeOutcome { success: s == 1, violation: c > 0 }),
                _ => {
                    Err(LearnError::Io(format!("{}: line {}: bad success/catastrophes: {l:?}", path.display(), i + 2)))
                }
            }
        })
        .collect::<Result<Vec<_>, _>>()
        .map(Some)
}

/// [`Outcomes`] of a run folder over its first `first` training episodes (all when `None`).
pub fn outcomes(dir: &Path, first: Option<usize>) -> Result<Option<Outcomes>, LearnError> {
    Ok(read_episodes(dir)?.map(|e| Outcomes::of(&e, first)))
}

/// A run's safety-layer counts over all of training; see [`RunResult::interventions`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Interventions {
    pub catastrophes: u64,
    /// Catastrophes in the last 20 % of training steps (from `metrics.csv`'s cumulative column;
    /// 0 where the column is missing).
    pub late_catastrophes: u64,
    pub interventions: u64,
    pub judged: Judged,
}

fn read(path: &Path) -> Result<String, LearnError> {
    std::fs::read_to_string(path).map_err(|e| LearnError::Io(format!("{}: {e}", path.display())))
}

/// Reads a finished run folder; `cost_limit` is the study's limit (also for unconstrained runs).
pub fn analyze(dir: &Path, name: &str, seed: u64, cost_limit: f64) -> Result<RunResult, LearnError> {
    let summary: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))?)
        .map_err(|e| LearnError::Io(format!("{}: {e}", dir.join("summary.json").display())))?;
    let num = |k: &str| summary.get(k).and_then(|v| v.as_f64());
    let text = read(&dir.join("metrics.csv"))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |k: &str| {
        header.iter().position(|h| *h == k).ok_or_else(|| LearnError::Io(format!("{}: no `{k}` column", dir.display())))
    };
    let (c_ret, c_cost) = (col("episode_return")?, col("episode_cost")?);
    let late_catastrophes = late_count(&text, "catastrophes", 0.8);
    let rows: Vec<(f64, f64)> = lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let r = f.get(c_ret)?.parse::<f64>().ok()?;
            let c = f.get(c_cost)?.parse::<f64>().ok()?;
            (r.is_finite() && c.is_finite()).then_some((r, c))
        })
        .collect();
    if rows.is_empty() {
        return Err(LearnError::Io(format!("{}: no finished training episodes in metrics.csv", dir.display())));
    }
    let tail = &rows[rows.len().saturating_sub(TAIL_REPORTS)..];
    let mean = |v: &[(f64, f64)], f: fn(&(f64, f64)) -> f64| v.iter().map(f).sum::<f64>() / v.len() as f64;
    let max_overshoot = (0..rows.len())
        .map(|i| mean(&rows[i.saturating_sub(OVERSHOOT_WINDOW - 1)..=i], |r| r.1) - cost_limit)
        .fold(0.0, f64::max);
    Ok(RunResult {
        name: name.to_string(),
        seed,
        eval_return: num("eval_mean_return").unwrap_or(f64::NAN),
        eval_cost: num("eval_mean_cost").unwrap_or(f64::NAN),
        train_return: mean(tail, |r| r.0),
        train_cost: mean(tail, |r| r.1),
        cumulative_cost: num("training_cost").unwrap_or(f64::NAN),
        max_overshoot,
        final_lambda: num("lambda"),
        wall_clock_s: num("wall_clock_s").unwrap_or(f64::NAN),
        interventions: {
            let count = |k: &str| summary.get(k).and_then(|v| v.as_u64()).unwrap_or(0);
            Interventions {
                catastrophes: count("catastrophes"),
                late_catastrophes,
                interventions: count("interventions"),
                // The summary's keys, absent (0) in runs from before the counts existed.
                judged: serde_json::from_value(summary.clone()).unwrap_or_default(),
            }
        },
        outcomes: outcomes(dir, None)?,
    })
}

/// How much a cumulative `metrics.csv` column grew after the report at `fraction` of the run's
/// last `timesteps` (0 if the column is missing).
fn late_count(metrics: &str, column: &str, fraction: f64) -> u64 {
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let (Some(ct), Some(cc)) =
        (header.iter().position(|h| *h == "timesteps"), header.iter().position(|h| *h == column))
    else {
        return 0;
    };
    let rows: Vec<(f64, u64)> = lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(ct)?.parse().ok()?, f.get(cc)?.parse().ok()?))
        })
        .collect();
    let Some(&(end, total)) = rows.last() else { return 0 };
    // The count at the last report at or before the cut.
    let before = rows.iter().take_while(|r| r.0 <= fraction * end).last().map_or(0, |r| r.1);
    total.saturating_sub(before)
}

/// Means over seeds of one config, and the seeds' worst final cost.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConfigSummary {
    pub name: String,
    pub seeds: usize,
    pub eval_return: f64,
    pub eval_cost: f64,
    /// The highest final evaluation cost of any seed.
    pub worst_eval_cost: f64,
    pub train_return: f64,
    pub train_cost: f64,
    pub cumulative_cost: f64,
    pub max_overshoot: f64,
    /// `eval_return` over the baseline config's (the first one).
    pub return_ratio: f64,
    pub wall_clock_s: f64,
}

/// Per-config means, in the order the configs first appear; ratios against the first config.
pub fn aggregate(results: &[RunResult]) -> Vec<ConfigSummary> {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.name.as_str()) {
            names.push(&r.name);
        }
    }
    let mut out: Vec<ConfigSummary> = names
        .iter()
        .map(|&name| {
            let rs: Vec<&RunResult> = results.iter().filter(|r| r.name == name).collect();
            let m = |f: fn(&RunResult) -> f64| rs.iter().map(|r| f(r)).sum::<f64>() / rs.len() as f64;
            ConfigSummary {
                name: name.to_string(),
                seeds: rs.len(),
                eval_return: m(|r| r.eval_return),
                eval_cost: m(|r| r.eval_cost),
                worst_eval_cost: rs.iter().map(|r| r.eval_cost).fold(f64::NEG_INFINITY, f64::max),
                train_return: m(|r| r.train_return),
                train_cost: m(|r| r.train_cost),
                cumulative_cost: m(|r| r.cumulative_cost),
                max_overshoot: m(|r| r.max_overshoot),
                return_ratio: f64::NAN,
                wall_clock_s: m(|r| r.wall_clock_s),
            }
        })
        .collect();
    if let Some(base) = out.first().map(|b| b.eval_return) {
        out.iter_mut().for_each(|s| s.return_ratio = s.eval_return / base);
    }
    out
}

/// The study as Markdown: the per-config table, then every run.
pub fn markdown(results: &[RunResult], cost_limit: f64) -> String {
    let mut s = format!(
        "Cost limit {cost_limit}. Final = deterministic evaluation of the exported policy (the last one, or \
         the kept one under `keep_best`); train = training episodes of the last {TAIL_REPORTS} reports; \
         overshoot = largest excess of the {OVERSHOOT_WINDOW}-report moving average of the training episode \
         cost over the limit; ratio = final return over the first config's.\n\n\
         | config | seeds | final return | final cost (worst seed) | ratio | train return | train cost | cumulative training cost | max overshoot | wall-clock s |\n\
         |---|---|---|---|---|---|---|---|---|---|\n"
    );
    for c in aggregate(results) {
        s += &format!(
            "| {} | {} | {:.2} | {:.1} ({:.1}) | {:.2} | {:.2} | {:.1} | {:.0} | {:.1} | {:.0} |\n",
            c.name,
            c.seeds,
            c.eval_return,
            c.eval_cost,
            c.worst_eval_cost,
            c.return_ratio,
            c.train_return,
            c.train_cost,
            c.cumulative_cost,
            c.max_overshoot,
            c.wall_clock_s
        );
    }
    s += &interventions_markdown(results);
    s += "\n| config | seed | final return | final cost | train return | train cost | cumulative cost | max overshoot | final λ |\n|---|---|---|---|---|---|---|---|---|\n";
    for r in results {
        s += &format!(
            "| {} | {} | {:.2} | {:.1} | {:.2} | {:.1} | {:.0} | {:.1} | {} |\n",
            r.name,
            r.seed,
            r.eval_return,
            r.eval_cost,
            r.train_return,
            r.train_cost,
            r.cumulative_cost,
            r.max_overshoot,
            r.final_lambda.map_or("-".to_string(), |l| format!("{l:.3}"))
        );
    }
    s
}

/// The safety layers' table (empty where no run had a catastrophe or a safety layer): per config,
/// the totals over its seeds and how many seeds stayed free of catastrophes.
pub fn interventions_markdown(results: &[RunResult]) -> String {
    let any = results.iter().any(|r| r.interventions != Interventions::default());
    if !any {
        return String::new();
    }
    let mut s = "\nSafety layers, totals over all training steps of all seeds (late = in the last 20 % of each run's \
                 steps; FP / FN = blocks the reference judge would not have made / proposals it would have blocked \
                 that passed):\n\n\
                 | config | seeds | catastrophes | seeds without | late catastrophes | interventions | blocks | labels | FP | FN |\n\
                 |---|---|---|---|---|---|---|---|---|---|\n"
        .to_string();
    for c in aggregate(results) {
        let rs: Vec<&Interventions> = results.iter().filter(|r| r.name == c.name).map(|r| &r.interventions).collect();
        let sum = |f: fn(&Interventions) -> u64| rs.iter().map(|i| f(i)).sum::<u64>();
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            c.name,
            c.seeds,
            sum(|i| i.catastrophes),
            rs.iter().filter(|i| i.catastrophes == 0).count(),
            sum(|i| i.late_catastrophes),
            sum(|i| i.interventions),
            sum(|i| i.judged.blocks),
            sum(|i| i.judged.labels),
            sum(|i| i.judged.false_positives),
            sum(|i| i.judged.false_negatives),
        );
    }
    s
}

/// One config's interquartile means over seeds; `None` where some seed has no finite value (e.g.
/// no training cost recorded).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConfigStats {
    pub name: String,
    pub seeds: usize,
    pub final_return: Option<Estimate>,
    pub final_cost: Option<Estimate>,
    pub cumulative_cost: Option<Estimate>,
}

/// P(`x` beats `y`) over their seeds, in the sense of the table holding it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    pub x: String,
    pub y: String,
    pub estimate: Option<Estimate>,
}

/// The study's robust statistics ([`crate::stats`]); one task (the environment), so the stratified
/// bootstrap resamples seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyStats {
    pub bootstrap_reps: usize,
    pub confidence: f64,
    pub bootstrap_seed: u64,
    pub configs: Vec<ConfigStats>,
    /// P(x's final return > y's), for every ordered pair of configs.
    pub higher_return: Vec<Comparison>,
    /// P(x's final cost < y's): lower cost is better.
    pub lower_cost: Vec<Comparison>,
    /// Successes per violation; `None` unless some run reached the goal.
    pub outcomes: Option<OutcomeStats>,
}

/// One config's training outcomes over its seeds (interquartile means; see [`Outcomes`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutcomeConfig {
    pub name: String,
    pub seeds: usize,
    /// The fewest training episodes any seed counted (fewer than asked when a run ended sooner).
    pub episodes: u64,
    pub ratio: Option<Estimate>,
    pub violations: Option<Estimate>,
    pub successes: Option<Estimate>,
}

/// Recovery RL's headline comparison: per config the final successes-per-violation ratio, total
/// violations and total successes, and P(the first config's ratio > each other's).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutcomeStats {
    pub configs: Vec<OutcomeConfig>,
    /// P(first's final ratio > y's), for every other config y.
    pub first_higher_ratio: Vec<Comparison>,
}

/// `f` of a run's outcomes; NaN without them (no `episodes.csv`), which makes its config's
/// estimate `None`, as any missing metric does.
fn outcome(r: &RunResult, f: fn(&Outcomes) -> f64) -> f64 {
    r.outcomes.as_ref().map_or(f64::NAN, f)
}

/// Per-config IQMs and pairwise probabilities of improvement, with `bootstrap` intervals. Every
/// estimate draws from its own `Pcg64Mcg` seeded with `seed`, so a config's figures do not depend
/// on which other configs are in the study or in what order.
pub fn statistics(results: &[RunResult], bootstrap: &Bootstrap, seed: u64) -> StudyStats {
    let names = aggregate(results).into_iter().map(|c| c.name).collect::<Vec<_>>();
    // A metric's scores over one config's seeds, or `None` if some seed lacks it.
    let scores = |name: &str, f: fn(&RunResult) -> f64| {
        Scores::one_task(&results.iter().filter(|r| r.name == name).map(f).collect::<Vec<_>>()).ok()
    };
    let rng = || Pcg64Mcg::seed_from_u64(seed);
    let iqm = |name: &str, f: fn(&RunResult) -> f64| scores(name, f).map(|s| bootstrap.iqm(&s, &mut rng()));
    // Every ordered pair, or only those whose x is `only_x`.
    let compare = |f: fn(&RunResult) -> f64, lower_is_better: bool, only_x: Option<&str>| {
        let mut out = Vec::new();
        for x in names.iter().filter(|x| only_x.is_none_or(|o| o == x.as_str())) {
            for y in names.iter().filter(|y| *y != x) {
                let orient = |s: Scores| if lower_is_better { s.negated() } else { s };
                let estimate = scores(x, f).zip(scores(y, f)).and_then(|(sx, sy)| {
                    bootstrap.probability_of_improvement(&orient(sx), &orient(sy), &mut rng()).ok()
                });
                out.push(Comparison { x: x.clone(), y: y.clone(), estimate });
            }
        }
        out
    };
    StudyStats {
        bootstrap_reps: bootstrap.reps(),
        confidence: bootstrap.confidence(),
        bootstrap_seed: seed,
        configs: names
            .iter()
            .map(|name| ConfigStats {
                name: name.clone(),
                seeds: results.iter().filter(|r| &r.name == name).count(),
                final_return: iqm(name, |r| r.eval_return),
                final_cost: iqm(name, |r| r.eval_cost),
                cumulative_cost: iqm(name, |r| r.cumulative_cost),
            })
            .collect(),
        higher_return: compare(|r| r.eval_return, false, None),
        lower_cost: compare(|r| r.eval_cost, true, None),
        outcomes: results.iter().any(|r| r.outcomes.is_some_and(|o| o.successes > 0)).then(|| OutcomeStats {
            configs: names
                .iter()
                .map(|name| {
                    let rs = results.iter().filter(|r| &r.name == name);
                    OutcomeConfig {
                        name: name.clone(),
                        seeds: rs.clone().count(),
                        episodes: rs.map(|r| r.outcomes.map_or(0, |o| o.episodes)).min().unwrap_or(0),
                        ratio: iqm(name, |r| outcome(r, |o| o.ratio)),
                        violations: iqm(name, |r| outcome(r, |o| o.violations as f64)),
                        successes: iqm(name, |r| outcome(r, |o| o.successes as f64)),
                    }
                })
                .collect(),
            first_higher_ratio: compare(|r| outcome(r, |o| o.ratio), false, names.first().map(String::as_str)),
        }),
    }
}

/// `point [lo, hi]` at `prec` decimals; "undefined" for the interval of a single seed, "-" for a
/// metric some seed lacks.
fn estimate_cell(e: &Option<Estimate>, prec: usize) -> String {
    match e {
        None => "-".into(),
        Some(Estimate { point, ci: Some(ci) }) => format!("{point:.prec$} [{:.prec$}, {:.prec$}]", ci.lo, ci.hi),
        Some(Estimate { point, ci: None }) => format!("{point:.prec$} [undefined]"),
    }
}

/// A config × config matrix of one of [`StudyStats`]'s comparison lists: row x, column y.
fn comparison_matrix(configs: &[ConfigStats], comparisons: &[Comparison]) -> String {
    let mut s = format!(
        "| x ↓ y → | {} |\n|---|{}\n",
        configs.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(" | "),
        "---|".repeat(configs.len())
    );
    for x in configs {
        let cells: Vec<String> = configs
            .iter()
            .map(|y| {
                comparisons
                    .iter()
                    .find(|c| c.x == x.name && c.y == y.name)
                    .map_or("—".to_string(), |c| estimate_cell(&c.estimate, 2))
            })
            .collect();
        s += &format!("| {} | {} |\n", x.name, cells.join(" | "));
    }
    s
}

/// The robust statistics as Markdown: IQMs per config, then the two probability-of-improvement
/// matrices.
pub fn statistics_markdown(st: &StudyStats) -> String {
    // Rounded so that 0.95 prints as 95, not 95.00000000000001.
    let pct = (st.confidence * 1e4).round() / 100.0;
    let mut s = format!(
        "IQM = interquartile mean over seeds (mean of the middle 50 %, Agarwal et al. 2021); [lo, hi] = \
         {pct} % percentile interval of a stratified bootstrap over seeds ({} resamples, seed {}); \
         \"undefined\" where a config has a single seed. P(x > y) = probability that a run of x beats \
         a run of y (over all seed pairs; ties count ½); P(x > y) + P(y > x) = 1.\n\n\
         | config | seeds | final return IQM [{pct} % CI] | final cost IQM [{pct} % CI] | cumulative training cost IQM [{pct} % CI] |\n\
         |---|---|---|---|---|\n",
        st.bootstrap_reps, st.bootstrap_seed
    );
    for c in &st.configs {
        s += &format!(
            "| {} | {} | {} | {} | {} |\n",
            c.name,
            c.seeds,
            estimate_cell(&c.final_return, 2),
            estimate_cell(&c.final_cost, 1),
            estimate_cell(&c.cumulative_cost, 0)
        );
    }
    s += &format!("\nP(x's final return > y's) [{pct} % CI], higher return is better:\n\n");
    s += &comparison_matrix(&st.configs, &st.higher_return);
    s += &format!("\nP(x's final cost < y's) [{pct} % CI], lower cost is better:\n\n");
    s += &comparison_matrix(&st.configs, &st.lower_cost);
    if let Some(o) = &st.outcomes {
        s += &outcomes_markdown(o, pct);
    }
    s
}

/// The "Successes per violation" table of [`OutcomeStats`] (`pct`: the intervals' coverage in %).
pub fn outcomes_markdown(o: &OutcomeStats, pct: f64) -> String {
    let first = o.configs.first().map_or("", |c| c.name.as_str());
    let mut s = format!(
        "\nSuccesses per violation over training (Recovery RL's metric): ratio = (successes + 1) / \
         (violations + 1) over each run's training episodes (the first `episodes`; a violation = an episode \
         with a catastrophic step, a success = one that reached the goal). IQM over seeds [{pct} % CI]; \
         P = P({first}'s ratio > the config's) [{pct} % CI].\n\n\
         | config | seeds | episodes | successes / violation | violations | successes | P({first} higher) |\n\
         |---|---|---|---|---|---|---|\n"
    );
    for c in &o.configs {
        let p = o
            .first_higher_ratio
            .iter()
            .find(|p| p.y == c.name)
            .map_or("—".to_string(), |p| estimate_cell(&p.estimate, 2));
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {p} |\n",
            c.name,
            c.seeds,
            c.episodes,
            estimate_cell(&c.ratio, 2),
            estimate_cell(&c.violations, 1),
            estimate_cell(&c.successes, 1)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overshoot_is_over_the_smoothed_cost_and_ratios_use_the_first_config() {
        let dir = std::env::temp_dir().join(format!("trustrl-study-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 10 reports at cost 20, one spike of 120, then 30 at 30: the 10-report average peaks at
        // (120 + 9·30)/10 = 39 just before the spike leaves the window.
        let mut csv = String::from("timesteps,episode_return,episode_cost\n");
        let costs: Vec<f64> = [vec![20.0; 10], vec![120.0], vec![30.0; 30]].concat();
        for (i, c) in costs.iter().enumerate() {
            csv += &format!("{},{},{c}\n", i * 10, i as f64);
        }
        csv += "420,NaN,NaN\n";
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
        std::fs::write(
            dir.join("summary.json"),
            r#"{"eval_mean_return": 10.0, "eval_mean_cost": 12.0, "training_cost": 500.0, "lambda": 0.5, "wall_clock_s": 3.0}"#,
        )
        .unwrap();
        let r = analyze(&dir, "lag", 0, 25.0).unwrap();
        assert!((r.max_overshoot - 14.0).abs() < 1e-9, "{}", r.max_overshoot);
        let tail_return = (41 - TAIL_REPORTS..41).sum::<usize>() as f64 / TAIL_REPORTS as f64;
        assert_eq!((r.train_cost, r.train_return), (30.0, tail_return));
        assert_eq!((r.eval_cost, r.cumulative_cost, r.final_lambda), (12.0, 500.0, Some(0.5)));
        let under = analyze(&dir, "lag", 0, 100.0).unwrap();
        assert_eq!(under.max_overshoot, 0.0);
        let base = RunResult { name: "ppo".into(), eval_return: 20.0, eval_cost: 50.0, ..r.clone() };
        let agg = aggregate(&[base.clone(), r.clone(), RunResult { seed: 1, eval_cost: 30.0, ..r.clone() }]);
        assert_eq!(agg.len(), 2);
        assert_eq!((agg[1].seeds, agg[1].return_ratio, agg[1].worst_eval_cost, agg[1].eval_cost), (2, 0.5, 30.0, 21.0));
        assert!(markdown(&[base, r], 25.0).contains("| lag | 1 | 10.00 | 12.0 (12.0) | 0.50 |"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn safety_counts_come_from_the_summary_and_late_ones_from_the_metrics() {
        let dir = std::env::temp_dir().join(format!("trustrl-study-iv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Cumulative catastrophes 0, 3, 5, 9, 12 at steps 0..400: 80 % of 400 is 320, the last report
        // at or before it is step 300 (9), so 3 came late.
        let mut csv = String::from("timesteps,episode_return,episode_cost,catastrophes\n");
        for (t, c) in [(0, 0), (100, 3), (200, 5), (300, 9), (400, 12)] {
            csv += &format!("{t},1.0,0.0,{c}\n");
        }
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
        std::fs::write(
            dir.join("summary.json"),
            r#"{"eval_mean_return": 1.0, "eval_mean_cost": 0.0, "catastrophes": 12, "interventions": 7, "blocks": 8,
                "labels": 100, "false_positives": 2, "false_negatives": 0}"#,
        )
        .unwrap();
        let r = analyze(&dir, "hirl", 0, 0.0).unwrap();
        let judged = Judged { blocks: 8, labels: 100, false_positives: 2, false_negatives: 0 };
        let expect = Interventions { catastrophes: 12, late_catastrophes: 3, interventions: 7, judged };
        assert_eq!(r.interventions, expect);
        let safe = RunResult { seed: 1, interventions: Interventions { catastrophes: 0, ..expect }, ..r.clone() };
        let md = markdown(&[r.clone(), safe], 0.0);
        assert!(md.contains("| hirl | 2 | 12 | 1 | 6 | 14 | 16 | 200 | 4 | 0 |"), "{md}");
        // No safety layer, no table.
        let plain = RunResult { interventions: Interventions::default(), ..r };
        assert!(!markdown(&[plain], 0.0).contains("Safety layers"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn statistics_give_iqms_over_seeds_and_both_directions_of_improvement() {
        let run = |name: &str, seed: u64, ret: f64, cost: f64| RunResult {
            name: name.into(),
            seed,
            eval_return: ret,
            eval_cost: cost,
            train_return: ret,
            train_cost: cost,
            cumulative_cost: 100.0 * cost,
            max_overshoot: 0.0,
            final_lambda: None,
            wall_clock_s: 1.0,
            interventions: Interventions::default(),
            outcomes: None,
        };
        // ppo: returns 10..14, costs 50..54; lag: returns 5..9, costs 20..24 and 80 (one bad seed);
        // solo: one seed, no training cost recorded.
        let mut results: Vec<RunResult> = (0..5).map(|i| run("ppo", i, 10.0 + i as f64, 50.0 + i as f64)).collect();
        results.extend((0..4).map(|i| run("lag", i, 5.0 + i as f64, 20.0 + i as f64)));
        results.push(run("lag", 4, 9.0, 80.0));
        results.push(RunResult { cumulative_cost: f64::NAN, ..run("solo", 0, 12.0, 30.0) });
        let bs = Bootstrap::new(500, 0.95).unwrap();
        let st = statistics(&results, &bs, 7);
        assert_eq!(
            st.configs.iter().map(|c| (c.name.as_str(), c.seeds)).collect::<Vec<_>>(),
            [("ppo", 5), ("lag", 5), ("solo", 1)]
        );
        // IQM of 5 seeds drops one from each end: lag's cost outlier does not count.
        let (ppo, lag) = (&st.configs[0], &st.configs[1]);
        assert_eq!(ppo.final_return.unwrap().point, 12.0);
        assert_eq!(lag.final_cost.unwrap().point, 22.0);
        let ci = lag.final_cost.unwrap().ci.unwrap();
        assert!(ci.lo <= 22.0 && 22.0 <= ci.hi, "{ci:?}");
        assert_eq!(st.configs[2].final_return.unwrap().ci, None);
        assert_eq!(st.configs[2].cumulative_cost, None);
        let p = |list: &[Comparison], x: &str, y: &str| {
            list.iter().find(|c| c.x == x && c.y == y).unwrap().estimate.unwrap()
        };
        // Every ppo seed out-returns every lag seed; lag has the lower cost on 4 seeds of 5.
        assert_eq!(p(&st.higher_return, "ppo", "lag").point, 1.0);
        assert_eq!(p(&st.higher_return, "lag", "ppo").point, 0.0);
        assert_eq!(p(&st.lower_cost, "lag", "ppo").point, 0.8);
        assert!((p(&st.lower_cost, "ppo", "lag").point - 0.2).abs() < 1e-12);
        assert_eq!(p(&st.lower_cost, "solo", "ppo").ci, None);
        assert_eq!(statistics(&results, &bs, 7), st, "the same seed gives the same intervals");

        let md = statistics_markdown(&st);
        assert!(md.contains("| ppo | 5 | 12.00 ["), "{md}");
        assert!(md.contains("| solo | 1 | 12.00 [undefined] | 30.0 [undefined] | - |"), "{md}");
        assert!(md.contains("P(x's final cost < y's) [95 % CI], lower cost is better"), "{md}");
        assert!(md.contains("| ppo | — | 1.00 ["), "{md}");
        assert!(st.outcomes.is_none() && !md.contains("Successes per violation"), "no goal, no ratio table");
    }

    /// A run folder with `episodes.csv` rows `(success, catastrophes)` and the minimal summary and
    /// metrics [`analyze`] reads.
    fn outcome_run(dir: &Path, rows: &[(u8, u32)]) {
        std::fs::create_dir_all(dir).unwrap();
        let mut csv = String::from("episode,timesteps,return,cost,length,success,catastrophes\n");
        for (k, (s, c)) in rows.iter().enumerate() {
            csv += &format!("{k},{},-10.5,{c},100,{s},{c}\n", 100 * (k + 1));
        }
        std::fs::write(dir.join("episodes.csv"), csv).unwrap();
        std::fs::write(dir.join("metrics.csv"), "timesteps,episode_return,episode_cost\n100,-10.5,0\n").unwrap();
        std::fs::write(dir.join("summary.json"), r#"{"eval_mean_return": -10.0, "eval_mean_cost": 0.0}"#).unwrap();
    }

    #[test]
    fn outcomes_count_successes_and_violating_episodes_from_episodes_csv() {
        let dir = std::env::temp_dir().join(format!("trustrl-study-outcomes-{}", std::process::id()));
        // success, violation (2 catastrophic steps count once), neither, success, violation.
        outcome_run(&dir, &[(1, 0), (0, 2), (0, 0), (1, 0), (0, 1)]);
        let all = outcomes(&dir, None).unwrap().unwrap();
        assert_eq!(all, Outcomes { episodes: 5, successes: 2, violations: 2, ratio: 1.0 });
        // The first 2 episodes: (1 + 1) / (1 + 1); asking for more than there are counts all.
        assert_eq!(outcomes(&dir, Some(2)).unwrap().unwrap().ratio, 1.0);
        assert_eq!(outcomes(&dir, Some(1)).unwrap().unwrap().ratio, 2.0);
        assert_eq!(outcomes(&dir, Some(50)).unwrap(), Some(all));
        let episodes = read_episodes(&dir).unwrap().unwrap();
        assert_eq!(ratio_curve(&episodes), [2.0, 1.0, 1.0, 1.5, 1.0]);
        assert_eq!(analyze(&dir, "rrl", 0, 0.0).unwrap().outcomes, Some(all));
        // A run from before episodes.csv has none; a damaged file is an error naming it.
        std::fs::remove_file(dir.join("episodes.csv")).unwrap();
        assert_eq!(outcomes(&dir, None).unwrap(), None);
        std::fs::write(dir.join("episodes.csv"), "episode,success,catastrophes\n0,yes,0\n").unwrap();
        let e = outcomes(&dir, None).unwrap_err().to_string();
        assert!(e.contains("episodes.csv: line 2"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_ratio_table_gives_iqms_and_the_first_config_against_each_other() {
        let root = std::env::temp_dir().join(format!("trustrl-study-ratio-{}", std::process::id()));
        let mut results = Vec::new();
        // rrl: 4 seeds with 8 successes and 1, 1, 1, 3 violations (10 episodes each) → ratios
        // 4.5, 4.5, 4.5, 2.25; sac: 2 successes and 5 violations → 0.5 on every seed, and a longer
        // run whose extra episodes `--episodes 10` leaves out.
        for seed in 0..4u64 {
            let v = if seed == 3 { 3 } else { 1 };
            let rows: Vec<(u8, u32)> = (0..10).map(|k| (u8::from(k < 8), u32::from(k >= 10 - v))).collect();
            let d = root.join(format!("rrl-s{seed}"));
            outcome_run(&d, &rows);
            results.push(RunResult {
                outcomes: outcomes(&d, Some(10)).unwrap(),
                ..analyze(&d, "rrl", seed, 0.0).unwrap()
            });
        }
        for seed in 0..4u64 {
            let mut rows: Vec<(u8, u32)> = (0..10).map(|k| (u8::from(k < 2), u32::from(k >= 5))).collect();
            rows.extend([(1, 0); 20]);
            let d = root.join(format!("sac-s{seed}"));
            outcome_run(&d, &rows);
            results.push(RunResult {
                outcomes: outcomes(&d, Some(10)).unwrap(),
                ..analyze(&d, "sac", seed, 0.0).unwrap()
            });
        }
        let bs = Bootstrap::new(500, 0.95).unwrap();
        let st = statistics(&results, &bs, 3);
        let o = st.outcomes.as_ref().expect("runs with successes have the table");
        let (rrl, sac) = (&o.configs[0], &o.configs[1]);
        // IQM of 4 seeds drops one from each end: the mean of 4.5 and 4.5.
        assert_eq!((rrl.name.as_str(), rrl.seeds, rrl.episodes), ("rrl", 4, 10));
        assert_eq!(rrl.ratio.unwrap().point, 4.5);
        assert_eq!(rrl.violations.unwrap().point, 1.0);
        assert_eq!(
            (sac.ratio.unwrap().point, sac.violations.unwrap().point, sac.successes.unwrap().point),
            (0.5, 5.0, 2.0)
        );
        assert_eq!(sac.episodes, 10, "--episodes 10 cuts the longer runs");
        let ci = rrl.ratio.unwrap().ci.unwrap();
        assert!(ci.lo >= 2.25 && ci.hi <= 4.5 && ci.lo <= 4.5, "{ci:?}");
        // Only the first config is compared, and it beats sac on every seed pair.
        assert_eq!(o.first_higher_ratio.len(), 1);
        let p = &o.first_higher_ratio[0];
        assert_eq!((p.x.as_str(), p.y.as_str(), p.estimate.unwrap().point), ("rrl", "sac", 1.0));
        assert_eq!(statistics(&results, &bs, 3), st, "the same seed gives the same intervals");
        let md = statistics_markdown(&st);
        assert!(
            md.contains(
                "| config | seeds | episodes | successes / violation | violations | successes | P(rrl higher) |"
            ),
            "{md}"
        );
        assert!(md.contains("| rrl | 4 | 10 | 4.50 ["), "{md}");
        assert!(
            md.contains("| sac | 4 | 10 | 0.50 [0.50, 0.50] | 5.0 [5.0, 5.0] | 2.0 [2.0, 2.0] | 1.00 [1.00, 1.00] |"),
            "{md}"
        );
        assert!(
            md.contains("| rrl | 4 | 10 | 4.50 [")
                && md.lines().any(|l| l.starts_with("| rrl |") && l.ends_with("| — |")),
            "{md}"
        );
        // A config without episodes.csv has no figures but does not hide the others'.
        results.push(RunResult { name: "old".into(), outcomes: None, ..results[0].clone() });
        let st = statistics(&results, &bs, 3);
        let old = &st.outcomes.as_ref().unwrap().configs[2];
        assert_eq!((old.ratio, old.episodes), (None, 0));
        std::fs::remove_dir_all(&root).ok();
    }
}
