//! Robust aggregate statistics for few-run RL results, after Agarwal et al. 2021, "Deep
//! Reinforcement Learning at the Edge of the Statistical Precipice" (NeurIPS 2021,
//! arXiv:2108.13264) and their library rliable:
//!
//! - [`iqm`]: the interquartile mean of the pooled runs × tasks scores (`metrics.aggregate_iqm`,
//!   i.e. `scipy.stats.trim_mean(scores, 0.25)` on the flattened scores: `⌊n/4⌋` cut from each end);
//! - [`probability_of_improvement`]: P(X > Y), per task the Mann–Whitney U statistic over
//!   `n_x · n_y` (each pair counts 1 for a win, ½ for a tie), averaged over tasks
//!   (`metrics.probability_of_improvement`);
//! - [`Bootstrap`]: percentile confidence intervals from a stratified bootstrap — runs resampled with
//!   replacement within each task, and each method's runs independently of the other's when a
//!   statistic compares two (`library.get_interval_estimates` with `StratifiedBootstrap` /
//!   `StratifiedIndependentBootstrap`).
//!
//! Where this departs from rliable: the default is [`DEFAULT_REPS`] = 5000 resamples, not 50,000
//! (a study prints dozens of intervals, and with 5–10 seeds the resampling noise of the bounds is
//! small next to their width; callers can ask for more); only the percentile interval is offered (rliable's default; no BCa); there is no
//! task bootstrap; scores are used as given, with no normalization across tasks, so pooling several
//! tasks is only meaningful if the caller has put them on one scale (`trustrl study` has one task).
//! The resamples are drawn from the caller's seeded RNG, so an interval is reproducible.
//! With one run the bootstrap has nothing to resample, so no interval is returned rather than a
//! zero-width one; with a handful of runs the percentile interval is known to be too narrow, which
//! the paper accepts as the price of few runs.

use rand::Rng;
use serde::Serialize;

/// Resamples per interval unless configured otherwise (rliable's default is 50,000).
pub const DEFAULT_REPS: usize = 5000;

/// Malformed inputs to the statistics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    #[error("no scores: at least one run and one task are needed")]
    Empty,
    #[error("run {run} has {got} task scores where run 0 has {want}")]
    Ragged { run: usize, got: usize, want: usize },
    #[error("the score of run {run} on task {task} is {value}, not a finite number")]
    NotFinite { run: usize, task: usize, value: f64 },
    #[error("the compared methods have {x} and {y} tasks")]
    TaskMismatch { x: usize, y: usize },
    #[error("bootstrap: {0}")]
    Bootstrap(String),
}

/// One method's scores, `[run][task]` as in rliable: rectangular, finite, non-empty.
#[derive(Debug, Clone, PartialEq)]
pub struct Scores {
    runs: usize,
    /// Task-major (task `m`'s runs are contiguous), since every statistic and the resampling work
    /// one task at a time.
    by_task: Vec<f64>,
}

impl Scores {
    /// From `rows[run][task]`.
    pub fn new(rows: &[Vec<f64>]) -> Result<Self, StatsError> {
        let tasks = rows.first().map_or(0, Vec::len);
        if tasks == 0 {
            return Err(StatsError::Empty);
        }
        let mut by_task = vec![0.0; rows.len() * tasks];
        for (run, row) in rows.iter().enumerate() {
            if row.len() != tasks {
                return Err(StatsError::Ragged { run, got: row.len(), want: tasks });
            }
            for (task, &value) in row.iter().enumerate() {
                if !value.is_finite() {
                    return Err(StatsError::NotFinite { run, task, value });
                }
                by_task[task * rows.len() + run] = value;
            }
        }
        Ok(Self { runs: rows.len(), by_task })
    }

    /// One task's scores over runs (e.g. one environment over seeds).
    pub fn one_task(runs: &[f64]) -> Result<Self, StatsError> {
        Self::new(&runs.iter().map(|&v| vec![v]).collect::<Vec<_>>())
    }

    pub fn runs(&self) -> usize {
        self.runs
    }

    pub fn tasks(&self) -> usize {
        self.by_task.len() / self.runs
    }

    /// Task `m`'s scores over runs.
    pub fn task(&self, m: usize) -> &[f64] {
        &self.by_task[m * self.runs..(m + 1) * self.runs]
    }

    /// The same scores with every sign flipped, so that "lower is better" becomes "higher is better"
    /// (e.g. P(X has lower cost than Y) = P(−X > −Y)).
    pub fn negated(&self) -> Self {
        Self { runs: self.runs, by_task: self.by_task.iter().map(|v| -v).collect() }
    }

    /// Fills `self` (same shape as `from`) with `from`'s runs drawn with replacement, task by task.
    fn resample_from<R: Rng + ?Sized>(&mut self, from: &Scores, rng: &mut R) {
        for m in 0..from.tasks() {
            let src = from.task(m);
            for v in &mut self.by_task[m * self.runs..(m + 1) * self.runs] {
                *v = src[rng.random_range(0..src.len())];
            }
        }
    }
}

/// The interquartile mean of all runs × tasks scores pooled: `scipy.stats.trim_mean(x, 0.25)`,
/// which sorts and drops `⌊0.25·n⌋` scores from each end (so for n < 4 it is the plain mean).
pub fn iqm(scores: &Scores) -> f64 {
    let mut v = scores.by_task.clone();
    v.sort_unstable_by(f64::total_cmp);
    let cut = v.len() / 4;
    let middle = &v[cut..v.len() - cut];
    middle.iter().sum::<f64>() / middle.len() as f64
}

/// P(X > Y): per task, the fraction of run pairs `(x_i, y_j)` with `x_i > y_j`, ties counting ½
/// (the normalized Mann–Whitney U), averaged over tasks. P(X > Y) + P(Y > X) = 1.
pub fn probability_of_improvement(x: &Scores, y: &Scores) -> Result<f64, StatsError> {
    if x.tasks() != y.tasks() {
        return Err(StatsError::TaskMismatch { x: x.tasks(), y: y.tasks() });
    }
    let per_task = |m: usize| {
        // O(n_x · n_y) is nothing at the run counts RL affords, and needs no ranking.
        let (xs, ys) = (x.task(m), y.task(m));
        let wins: f64 = xs
            .iter()
            .flat_map(|a| {
                ys.iter().map(move |b| {
                    if a > b {
                        1.0
                    } else if a == b {
                        0.5
                    } else {
                        0.0
                    }
                })
            })
            .sum();
        wins / (xs.len() * ys.len()) as f64
    };
    Ok((0..x.tasks()).map(per_task).sum::<f64>() / x.tasks() as f64)
}

/// A confidence interval's bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

/// A point estimate and its bootstrap interval; `ci` is `None` where some method has a single run
/// and the interval is undefined.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    pub point: f64,
    pub ci: Option<Interval>,
}

/// The stratified percentile bootstrap: how many resamples, and the interval's coverage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bootstrap {
    reps: usize,
    confidence: f64,
}

impl Default for Bootstrap {
    /// [`DEFAULT_REPS`] resamples, 95 % intervals.
    fn default() -> Self {
        Self { reps: DEFAULT_REPS, confidence: 0.95 }
    }
}

impl Bootstrap {
    /// `reps` ≥ 1 resamples; `confidence` in (0, 1), e.g. 0.95 for the (2.5 %, 97.5 %) percentiles.
    pub fn new(reps: usize, confidence: f64) -> Result<Self, StatsError> {
        if reps == 0 {
            return Err(StatsError::Bootstrap("at least one resample is needed".into()));
        }
        if !(confidence > 0.0 && confidence < 1.0) {
            return Err(StatsError::Bootstrap(format!("confidence {confidence} is not in (0, 1)")));
        }
        Ok(Self { reps, confidence })
    }

    pub fn reps(&self) -> usize {
        self.reps
    }

    pub fn confidence(&self) -> f64 {
        self.confidence
    }

    /// `stat` on `samples` (one or more methods' scores) and its percentile interval: each
    /// resample draws every method's runs with replacement within each task, methods
    /// independently. No interval if any method has a single run.
    pub fn estimate<R: Rng + ?Sized>(
        &self,
        samples: &[&Scores],
        mut stat: impl FnMut(&[Scores]) -> f64,
        rng: &mut R,
    ) -> Estimate {
        let mut resample: Vec<Scores> = samples.iter().map(|&s| s.clone()).collect();
        let point = stat(&resample);
        if samples.iter().any(|s| s.runs() < 2) {
            return Estimate { point, ci: None };
        }
        let mut values: Vec<f64> = (0..self.reps)
            .map(|_| {
                for (r, s) in resample.iter_mut().zip(samples) {
                    r.resample_from(s, rng);
                }
                stat(&resample)
            })
            .collect();
        values.sort_unstable_by(f64::total_cmp);
        let tail = (1.0 - self.confidence) / 2.0;
        Estimate { point, ci: Some(Interval { lo: percentile(&values, tail), hi: percentile(&values, 1.0 - tail) }) }
    }

    /// The IQM of `scores` with its interval.
    pub fn iqm<R: Rng + ?Sized>(&self, scores: &Scores, rng: &mut R) -> Estimate {
        self.estimate(&[scores], |s| iqm(&s[0]), rng)
    }

    /// P(X > Y) with its interval.
    pub fn probability_of_improvement<R: Rng + ?Sized>(
        &self,
        x: &Scores,
        y: &Scores,
        rng: &mut R,
    ) -> Result<Estimate, StatsError> {
        // Checked once here, so the resamples (same shapes) cannot fail.
        probability_of_improvement(x, y)?;
        Ok(self.estimate(&[x, y], |s| probability_of_improvement(&s[0], &s[1]).unwrap_or(f64::NAN), rng))
    }
}

/// The `q`-quantile of sorted `v` with linear interpolation between order statistics (numpy's
/// default, which rliable's percentile intervals go through).
fn percentile(v: &[f64], q: f64) -> f64 {
    let h = q * (v.len() - 1) as f64;
    let (i, frac) = (h.floor() as usize, h - h.floor());
    match v.get(i + 1) {
        Some(next) => v[i] + frac * (next - v[i]),
        None => v[i],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    fn one(v: &[f64]) -> Scores {
        Scores::one_task(v).unwrap()
    }

    #[test]
    fn iqm_is_scipys_trim_mean_at_a_quarter_of_the_pooled_scores() {
        // n = 8: cut 2 each end, mean(3, 4, 5, 6).
        assert_eq!(iqm(&one(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0])), 4.5);
        // n = 10: int(2.5) = 2 cut each end, mean(3..=8) = 5.5, the outlier gone.
        assert_eq!(iqm(&one(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 1000.0])), 5.5);
        // n = 5: one cut each end; n = 3: none, the plain mean.
        assert_eq!(iqm(&one(&[100.0, 1.0, 2.0, 3.0, 4.0])), 3.0);
        assert_eq!(iqm(&one(&[1.0, 2.0, 6.0])), 3.0);
        // Runs × tasks are pooled: 4 runs × 2 tasks holding 1..=8.
        let rows = vec![vec![1.0, 5.0], vec![2.0, 6.0], vec![3.0, 7.0], vec![4.0, 8.0]];
        assert_eq!(iqm(&Scores::new(&rows).unwrap()), 4.5);
    }

    #[test]
    fn malformed_scores_are_refused() {
        assert_eq!(Scores::new(&[]), Err(StatsError::Empty));
        assert_eq!(Scores::new(&[vec![1.0], vec![]]), Err(StatsError::Ragged { run: 1, got: 0, want: 1 }));
        assert!(matches!(Scores::one_task(&[1.0, f64::NAN]), Err(StatsError::NotFinite { run: 1, task: 0, .. })));
        let two_tasks = Scores::new(&[vec![1.0, 2.0]]).unwrap();
        assert_eq!(probability_of_improvement(&one(&[1.0]), &two_tasks), Err(StatsError::TaskMismatch { x: 1, y: 2 }));
        assert!(Bootstrap::new(0, 0.95).is_err() && Bootstrap::new(10, 1.0).is_err());
    }

    #[test]
    fn probability_of_improvement_counts_wins_and_half_ties() {
        let (lo, hi) = (one(&[1.0, 2.0, 3.0]), one(&[4.0, 5.0]));
        assert_eq!(probability_of_improvement(&hi, &lo), Ok(1.0));
        assert_eq!(probability_of_improvement(&lo, &hi), Ok(0.0));
        assert_eq!(probability_of_improvement(&lo, &lo), Ok(0.5));
        // x = 1 beats 0; x = 2 ties 2 twice and beats 0; x = 3 beats all: (1 + 2 + 3) / 9.
        let (x, y) = (one(&[1.0, 2.0, 3.0]), one(&[2.0, 2.0, 0.0]));
        assert!((probability_of_improvement(&x, &y).unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert!((probability_of_improvement(&y, &x).unwrap() - 1.0 / 3.0).abs() < 1e-12);
        // Averaged over tasks: task 0 disjoint (1), task 1 identical (½).
        let x = Scores::new(&[vec![5.0, 1.0], vec![6.0, 2.0]]).unwrap();
        let y = Scores::new(&[vec![1.0, 1.0], vec![2.0, 2.0]]).unwrap();
        assert_eq!(probability_of_improvement(&x, &y), Ok(0.75));
        // Lower is better by negation.
        assert_eq!(probability_of_improvement(&lo.negated(), &hi.negated()), Ok(1.0));
    }

    #[test]
    fn intervals_contain_the_estimate_narrow_with_runs_and_repeat_under_a_seed() {
        let bs = Bootstrap::new(2000, 0.95).unwrap();
        let spread = |runs: usize| one(&(0..runs).map(|i| (i % 10) as f64).collect::<Vec<_>>());
        let width = |e: Estimate| e.ci.map(|c| c.hi - c.lo).unwrap();
        let few = bs.iqm(&spread(10), &mut Pcg64Mcg::seed_from_u64(1));
        let ci = few.ci.unwrap();
        assert_eq!(few.point, 4.5);
        assert!(ci.lo <= few.point && few.point <= ci.hi && ci.lo < ci.hi, "{few:?}");
        let many = bs.iqm(&spread(100), &mut Pcg64Mcg::seed_from_u64(1));
        assert!(width(many) < 0.6 * width(few), "{many:?} vs {few:?}");
        assert_eq!(bs.iqm(&spread(10), &mut Pcg64Mcg::seed_from_u64(1)), few);
        assert_ne!(bs.iqm(&spread(10), &mut Pcg64Mcg::seed_from_u64(2)), few);

        let (x, y) = (one(&[1.0, 3.0, 5.0, 7.0]), one(&[2.0, 4.0, 6.0]));
        let p = bs.probability_of_improvement(&x, &y, &mut Pcg64Mcg::seed_from_u64(3)).unwrap();
        let ci = p.ci.unwrap();
        assert_eq!(p.point, 0.5);
        assert!(0.0 <= ci.lo && ci.lo < 0.5 && 0.5 < ci.hi && ci.hi <= 1.0, "{p:?}");
        assert_eq!(bs.probability_of_improvement(&x, &y, &mut Pcg64Mcg::seed_from_u64(3)), Ok(p));
    }

    #[test]
    fn resampling_stays_within_each_task_and_one_run_has_no_interval() {
        // Task 0 is constant, so any resample that mixed tasks would move its mean off 0.
        let s = Scores::new(&[vec![0.0, 10.0], vec![0.0, 20.0], vec![0.0, 30.0]]).unwrap();
        let bs = Bootstrap::new(500, 0.9).unwrap();
        let e = bs.estimate(&[&s], |r| r[0].task(0).iter().sum(), &mut Pcg64Mcg::seed_from_u64(0));
        assert_eq!(e.ci, Some(Interval { lo: 0.0, hi: 0.0 }));
        let e = bs.estimate(&[&s], |r| r[0].task(1).iter().sum(), &mut Pcg64Mcg::seed_from_u64(0));
        let ci = e.ci.unwrap();
        assert!(e.point == 60.0 && ci.lo >= 30.0 && ci.hi <= 90.0 && ci.lo < ci.hi, "{e:?}");
        let single = bs.iqm(&one(&[3.0]), &mut Pcg64Mcg::seed_from_u64(0));
        assert_eq!(single, Estimate { point: 3.0, ci: None });
        let p = bs.probability_of_improvement(&one(&[3.0]), &one(&[1.0, 2.0]), &mut Pcg64Mcg::seed_from_u64(0));
        assert_eq!(p, Ok(Estimate { point: 1.0, ci: None }));
    }

    #[test]
    fn percentiles_interpolate_linearly_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        // np.percentile([1..5], [2.5, 97.5]) = [1.1, 4.9].
        assert!((percentile(&v, 0.025) - 1.1).abs() < 1e-12 && (percentile(&v, 0.975) - 4.9).abs() < 1e-12);
        assert_eq!((percentile(&v, 0.0), percentile(&v, 1.0), percentile(&[7.0], 0.5)), (1.0, 5.0, 7.0));
    }
}
