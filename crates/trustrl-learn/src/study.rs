//! Constrained-RL studies: several configs × seeds, each a run folder, summarized in one table of
//! what a safety engineer asks of a constrained learner: final return and cost, the cost paid
//! during training, and how far the cost overshot the limit on the way.
//!
//! [`analyze`] reads one finished run folder into a [`RunResult`]; [`aggregate`] and [`markdown`]
//! turn results into per-config means and a table. `trustrl study` runs the grid and draws the plot.

use crate::LearnError;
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
    })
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
}
