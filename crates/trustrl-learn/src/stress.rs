//! Stress tests: a policy evaluated over a grid of shifted environments (`trustrl stress`).
//!
//! An [`Axis`] names one thing to vary and its values: a physical parameter (values are **scales**
//! of the nominal value, the spec's or the environment's default), an action or observation delay
//! (integer steps), observation or action noise (a standard deviation), an actuator gain, or a
//! disturbance strength (a fraction of the environment's disturbance bound; each random push is
//! held [`StressGrid::disturbance_duration`] steps, 1 by default). A [`StressGrid`] is the product
//! of its axes' values; each cell is the run's deployment spec with the cell's values applied
//! ([`StressGrid::config`]): parameters set in `params`, the robustness wrappers
//! (`action_delay`, `observation_delay`, `observation_noise`, `action_noise`, `actuator_gain`,
//! `disturbance`) appended after the spec's own wrappers, closest to the policy. A value at its
//! nominal (delay 0, noise 0, gain 1, strength 0) appends no wrapper, so the nominal cell is the
//! run's own environment exactly.
//!
//! Cells run their `N` episodes at once ([`evaluate_cells`]): the environments of a batch of
//! ⌈[`BATCH_ROWS`] / N⌉ cells stepped together, one batched forward of the policy per step over
//! the episodes still running ([`crate::policy::Policy::act_batch`]); the batches (of every run)
//! are spread over `std::thread::scope` workers. Episode `i` of every cell and run is reset with
//! seed `S + i` (common random numbers), and the batches depend on `N` alone, so results do not
//! depend on the number of threads.
//!
//! Per cell: mean return, mean cost, catastrophe rate (episodes with any step flagged
//! [`trustrl_env::Info::catastrophe`]) and the CVaR of the return at 10 % (the mean of the worst
//! ⌈N/10⌉ episode returns; Rockafellar & Uryasev 2000). Per run: the nominal cell (evaluated even
//! where the grid does not hold it), the worst cell and the mean over the cells. Across runs:
//! Spearman's rank correlation between the runs' nominal scores and their scores in each cell, in
//! the worst cell and over the grid: policies that look equal (or ranked) under the nominal
//! environment may rank differently under shift — the under-specification view of D'Amour et al.
//! 2020, "Underspecification Presents Challenges for Credibility in Modern Machine Learning".
//!
//! Departures: with no axis the grid is the nominal cell alone (a batched evaluation with the
//! statistics above); the score the correlations rank is the mean return; rank correlations need
//! two runs at least and are undefined (`None`) where either side has no spread.

use crate::policy::{BatchActions, Policy, EVAL_MAX_STEPS};
use crate::LearnError;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use trustrl_env::{ActionRef, EnvConfig, EnvError, Registry, WrapperConfig};

/// What an axis varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisKind {
    /// A physical parameter (the axis's name): values are scales of its nominal value.
    Param,
    /// `action_delay` wrapper, `steps = n` (integers ≥ 0).
    ActionDelay,
    /// `observation_delay` wrapper, `steps = n` (integers ≥ 0).
    ObservationDelay,
    /// `observation_noise` wrapper, `std` ≥ 0.
    ObservationNoise,
    /// `action_noise` wrapper, `std` ≥ 0.
    ActionNoise,
    /// `actuator_gain` wrapper, `gain` ≥ 0.
    ActuatorGain,
    /// `disturbance` wrapper, `strength` in [0, 1].
    Disturbance,
}

impl AxisKind {
    /// The kind an axis name denotes: a wrapper axis's name, else a physical parameter.
    pub fn of(name: &str) -> AxisKind {
        match name {
            "action_delay" => AxisKind::ActionDelay,
            "observation_delay" => AxisKind::ObservationDelay,
            "observation_noise" => AxisKind::ObservationNoise,
            "action_noise" => AxisKind::ActionNoise,
            "actuator_gain" => AxisKind::ActuatorGain,
            "disturbance" => AxisKind::Disturbance,
            _ => AxisKind::Param,
        }
    }
    /// The nominal value: scale 1, delay 0, noise 0, gain 1, strength 0.
    pub fn nominal(self) -> f64 {
        match self {
            AxisKind::Param | AxisKind::ActuatorGain => 1.0,
            _ => 0.0,
        }
    }
    /// The wrapper kind and its option a value sets (`None` for a parameter).
    pub fn wrapper(self) -> Option<(&'static str, &'static str)> {
        match self {
            AxisKind::Param => None,
            AxisKind::ActionDelay => Some(("action_delay", "steps")),
            AxisKind::ObservationDelay => Some(("observation_delay", "steps")),
            AxisKind::ObservationNoise => Some(("observation_noise", "std")),
            AxisKind::ActionNoise => Some(("action_noise", "std")),
            AxisKind::ActuatorGain => Some(("actuator_gain", "gain")),
            AxisKind::Disturbance => Some(("disturbance", "strength")),
        }
    }
    /// Checks one value; the reason it is refused.
    fn check(self, v: f64) -> Result<(), String> {
        match self {
            AxisKind::Param if v < 0.0 => Err(format!("{v} is negative (values are scales ≥ 0 of the nominal value)")),
            AxisKind::ActionDelay | AxisKind::ObservationDelay if v < 0.0 || v.fract() != 0.0 => {
                Err(format!("{v} is not a delay (whole steps ≥ 0)"))
            }
            AxisKind::ObservationNoise | AxisKind::ActionNoise if v < 0.0 => {
                Err(format!("{v} is negative (a standard deviation ≥ 0)"))
            }
            AxisKind::ActuatorGain if v < 0.0 => Err(format!("{v} is negative (a gain ≥ 0)")),
            AxisKind::Disturbance if !(0.0..=1.0).contains(&v) => {
                Err(format!("{v} is outside [0, 1] (a fraction of the disturbance bound)"))
            }
            _ => Ok(()),
        }
    }
}

/// One axis of a stress grid: `NAME=lo:hi:n` (`n` evenly spaced values, both ends included) or
/// `NAME=v1,v2,...` (sorted ascending); see the module docs for the names.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Axis {
    pub name: String,
    pub kind: AxisKind,
    /// Ascending, distinct.
    pub values: Vec<f64>,
}

impl Axis {
    /// Parses `NAME=RANGE`; errors name the axis text and what is wrong.
    pub fn parse(text: &str) -> Result<Axis, LearnError> {
        let bad = |why: String| LearnError::Config(format!("axis `{text}`: {why}"));
        let Some((name, range)) = text.split_once('=') else {
            return Err(bad("expected NAME=lo:hi:n or NAME=v1,v2,...".into()));
        };
        let (name, range) = (name.trim(), range.trim());
        if name.is_empty() {
            return Err(bad("no name before `=`".into()));
        }
        if range.is_empty() {
            return Err(bad("empty range (expected lo:hi:n or v1,v2,...)".into()));
        }
        let number = |s: &str| -> Result<f64, LearnError> {
            let s = s.trim();
            if s.is_empty() {
                return Err(bad("an empty value".into()));
            }
            s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| bad(format!("`{s}` is not a finite number")))
        };
        let mut values = if range.contains(':') {
            let parts: Vec<&str> = range.split(':').collect();
            let [lo, hi, n] = parts[..] else {
                return Err(bad(format!("`{range}` is not lo:hi:n")));
            };
            let (lo, hi) = (number(lo)?, number(hi)?);
            let n: usize = n.trim().parse().map_err(|_| bad(format!("n = `{}` is not a whole number", n.trim())))?;
            if n == 0 {
                return Err(bad("n = 0 gives no values".into()));
            }
            if lo > hi {
                return Err(bad(format!("lo {lo} > hi {hi}")));
            }
            if n == 1 && lo != hi {
                return Err(bad(format!("n = 1 takes lo = hi, got {lo} and {hi}")));
            }
            if n > 1 && lo == hi {
                return Err(bad(format!("lo = hi = {lo} gives the same value {n} times")));
            }
            let mut v: Vec<f64> = (0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1).max(1) as f64).collect();
            if let Some(last) = v.last_mut() {
                *last = hi;
            }
            v
        } else {
            range.split(',').map(number).collect::<Result<Vec<f64>, _>>()?
        };
        values.sort_by(f64::total_cmp);
        if let Some(w) = values.windows(2).find(|w| w[0] == w[1]) {
            return Err(bad(format!("the value {} appears twice", w[0])));
        }
        let kind = AxisKind::of(name);
        for v in &mut values {
            if matches!(kind, AxisKind::ActionDelay | AxisKind::ObservationDelay) && (*v - v.round()).abs() < 1e-9 {
                // lo:hi:n spacing can land a hair off an integer (0:3:4 → 1.0000000000000002).
                *v = v.round();
            }
            kind.check(*v).map_err(bad)?;
        }
        Ok(Axis { name: name.to_string(), kind, values })
    }
    /// The axis's nominal value (see [`AxisKind::nominal`]).
    pub fn nominal(&self) -> f64 {
        self.kind.nominal()
    }
}

impl std::str::FromStr for Axis {
    type Err = LearnError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Axis::parse(s)
    }
}

/// The product of the axes' values; cell `c` in row-major order (the last axis fastest). With no
/// axis, one cell: the nominal environment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StressGrid {
    pub axes: Vec<Axis>,
    /// Steps each random push of a `disturbance` axis lasts (the wrapper's `duration`): 1, the
    /// default, draws a new push every step (white noise, which a controller averages out); longer
    /// pushes are sustained, like a gust or a shove (see [`StressGrid::with_disturbance_duration`]).
    pub disturbance_duration: u32,
}

/// One run's environment as the grid shifts it: the run's spec and each axis's nominal parameter
/// value (`None` for wrapper axes), checked by [`StressGrid::target`].
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    pub base: EnvConfig,
    nominals: Vec<Option<f64>>,
}

impl StressGrid {
    /// A grid of `axes`; the same name twice is an error.
    pub fn new(axes: Vec<Axis>) -> Result<Self, LearnError> {
        for (i, a) in axes.iter().enumerate() {
            if axes[..i].iter().any(|b| b.name == a.name) {
                return Err(LearnError::Config(format!("axis `{}` is given twice", a.name)));
            }
        }
        Ok(StressGrid { axes, disturbance_duration: 1 })
    }
    /// The same grid with the pushes of its `disturbance` axis held `steps` ≥ 1 steps each.
    pub fn with_disturbance_duration(self, steps: u32) -> Result<Self, LearnError> {
        if steps == 0 {
            return Err(LearnError::Config("the disturbance duration must be at least 1 step".into()));
        }
        Ok(StressGrid { disturbance_duration: steps, ..self })
    }
    /// Number of cells (1 with no axis).
    pub fn cells(&self) -> usize {
        self.axes.iter().map(|a| a.values.len()).product()
    }
    /// The axis values of cell `c`.
    pub fn values(&self, mut c: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.axes.len()];
        for (k, a) in self.axes.iter().enumerate().rev() {
            out[k] = a.values[c % a.values.len()];
            c /= a.values.len();
        }
        out
    }
    /// Every axis at its nominal value.
    pub fn nominal(&self) -> Vec<f64> {
        self.axes.iter().map(Axis::nominal).collect()
    }
    /// The cell holding the nominal values, if the grid has one.
    pub fn nominal_cell(&self) -> Option<usize> {
        let mut c = 0;
        for a in &self.axes {
            c = c * a.values.len() + a.values.iter().position(|&v| v == a.nominal())?;
        }
        Some(c)
    }

    /// Checks the axes against a run's spec `base` and resolves the parameters' nominal values:
    /// every parameter must exist (the error lists the known ones) and every scaled value be
    /// within its range; a disturbance axis needs an environment with a disturbance input; a
    /// wrapper axis needs its kind registered; and every axis value, the others nominal, must give
    /// a spec the registry builds.
    pub fn target(&self, base: &EnvConfig, registry: &Registry) -> Result<Target, LearnError> {
        let env = registry.make(base)?;
        let id = &base.id;
        let mut nominals = Vec::new();
        for a in &self.axes {
            let bad = |why: String| LearnError::Config(format!("axis `{}`: {why}", a.name));
            match a.kind {
                AxisKind::Param => {
                    let nominal = match env.param(&a.name) {
                        Ok(v) => v,
                        Err(EnvError::UnknownParam { known, .. }) => {
                            return Err(bad(format!("{id} has no physical parameter `{}`; its parameters: {known}; other axes: action_delay, observation_delay, observation_noise, action_noise, actuator_gain, disturbance", a.name)))
                        }
                        Err(e) => return Err(e.into()),
                    };
                    if let Some(s) = env.param_specs().iter().find(|s| s.name == a.name) {
                        for &v in &a.values {
                            let x = v * nominal;
                            if !(s.min..=s.max).contains(&x) {
                                return Err(bad(format!(
                                    "scale {v} of the nominal {nominal} is {x}, outside the valid [{}, {}]",
                                    s.min, s.max
                                )));
                            }
                        }
                    }
                    nominals.push(Some(nominal));
                }
                kind => {
                    if kind == AxisKind::Disturbance && env.disturbance_space().is_none() {
                        return Err(bad(format!(
                            "{id} has no disturbance input (environments with one: CartPole-v1, Pendulum-v1, TwoLinkArm-v0, SafetyPointGoal1-v0)"
                        )));
                    }
                    let (wrapper, _) = kind.wrapper().unwrap_or(("", ""));
                    if registry.wrapper(wrapper).is_err() {
                        let known: Vec<&str> = registry.wrappers().iter().map(|k| k.name).collect();
                        return Err(bad(format!(
                            "the wrapper kind `{wrapper}` is not registered (kinds: {})",
                            known.join(", ")
                        )));
                    }
                    nominals.push(None);
                }
            }
        }
        let target = Target { base: base.clone(), nominals };
        for (k, a) in self.axes.iter().enumerate() {
            for &v in &a.values {
                let mut values = self.nominal();
                values[k] = v;
                registry
                    .make(&self.config(&target, &values))
                    .map_err(|e| LearnError::Config(format!("axis `{}` = {v} on {id}: {e}", a.name)))?;
            }
        }
        Ok(target)
    }

    /// The spec of the cell with axis values `values` for `target`: parameters set to scale ×
    /// nominal, wrapper axes off their nominal value appended in axis order (a `disturbance`
    /// wrapper with `duration` where [`StressGrid::disturbance_duration`] is not 1).
    pub fn config(&self, target: &Target, values: &[f64]) -> EnvConfig {
        let mut cfg = target.base.clone();
        for ((a, &v), nominal) in self.axes.iter().zip(values).zip(&target.nominals) {
            match (a.kind.wrapper(), nominal) {
                // Scale 1 keeps the spec's own value (or absence) bit for bit.
                (None, Some(nominal)) if v != 1.0 => {
                    cfg.params.insert(a.name.clone(), v * nominal);
                }
                (Some((kind, key)), _) if v != a.nominal() => {
                    let value = if key == "steps" { serde_json::json!(v as u64) } else { serde_json::json!(v) };
                    let mut options = serde_json::Map::new();
                    options.insert(key.to_string(), value);
                    if a.kind == AxisKind::Disturbance && self.disturbance_duration != 1 {
                        options.insert("duration".into(), serde_json::json!(self.disturbance_duration));
                    }
                    cfg.wrappers.push(WrapperConfig { kind: kind.to_string(), options });
                }
                _ => {}
            }
        }
        cfg
    }
}

/// Fraction of the worst episodes the CVaR of the return averages.
pub const CVAR_FRACTION: f64 = 0.1;

/// The mean of the worst ⌈N/10⌉ of `returns` (CVaR at 10 %); NaN for none.
pub fn cvar10(returns: &[f64]) -> f64 {
    let mut v = returns.to_vec();
    v.sort_by(f64::total_cmp);
    // Integer arithmetic: 0.1 × 30 is 3.0000000000000004 in floating point.
    let k = v.len().div_ceil(10);
    if k == 0 {
        return f64::NAN;
    }
    v[..k].iter().sum::<f64>() / k as f64
}

/// Spearman's rank correlation of `x` and `y` (ties get their average rank): the Pearson
/// correlation of the ranks. `None` with fewer than two pairs, lengths that differ, a non-finite
/// value, or no spread on either side.
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 2 || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    let ranks = |v: &[f64]| -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        let mut i = 0;
        while i < idx.len() {
            let mut j = i;
            while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
                j += 1;
            }
            let avg = (i + j) as f64 / 2.0 + 1.0;
            idx[i..=j].iter().for_each(|&k| r[k] = avg);
            i = j + 1;
        }
        r
    };
    let (rx, ry) = (ranks(x), ranks(y));
    let n = x.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let cov: f64 = rx.iter().zip(&ry).map(|(a, b)| (a - mx) * (b - my)).sum();
    let (vx, vy): (f64, f64) = (rx.iter().map(|a| (a - mx).powi(2)).sum(), ry.iter().map(|b| (b - my).powi(2)).sum());
    if vx == 0.0 || vy == 0.0 {
        return None;
    }
    Some(cov / (vx * vy).sqrt())
}

/// One cell's episodes and statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellResult {
    /// The axis values (in the grid's axis order).
    pub values: Vec<f64>,
    pub mean_return: f64,
    pub mean_cost: f64,
    /// Fraction of episodes with a step flagged `catastrophe`.
    pub catastrophe_rate: f64,
    /// Mean of the worst ⌈N/10⌉ returns ([`cvar10`]).
    pub cvar10_return: f64,
    pub episodes: usize,
    /// Environment steps taken.
    pub steps: u64,
    /// Episode returns, episode `i` reset with seed `S + i`.
    pub returns: Vec<f64>,
    pub costs: Vec<f64>,
}

/// Runs `episodes` deterministic episodes of `policy` on the spec `cfg` at once; see
/// [`evaluate_cells`].
pub fn evaluate_cell(
    policy: &Policy,
    registry: &Registry,
    cfg: &EnvConfig,
    episodes: usize,
    seed: u64,
) -> Result<CellResult, LearnError> {
    let mut out = evaluate_cells(policy, registry, std::slice::from_ref(cfg), episodes, seed)?;
    out.pop().ok_or_else(|| LearnError::Config("no cell evaluated".into()))
}

/// Runs `episodes` deterministic episodes of `policy` on each spec of `cfgs` (of one observation
/// and action space), all at once: episode `i` of every cell reset with `seed + i`, each cut at
/// its time limit or [`EVAL_MAX_STEPS`], one batched forward per step over the episodes of every
/// cell still running (a larger batch than one cell's keeps the product efficient). A
/// non-finite observation is an error naming the cell.
pub fn evaluate_cells(
    policy: &Policy,
    registry: &Registry,
    cfgs: &[EnvConfig],
    episodes: usize,
    seed: u64,
) -> Result<Vec<CellResult>, LearnError> {
    if episodes == 0 {
        return Err(LearnError::Config("episodes must be at least 1".into()));
    }
    // Episode g is episode g % episodes of cell g / episodes.
    let mut envs = Vec::with_capacity(cfgs.len() * episodes);
    let mut limits = Vec::with_capacity(cfgs.len());
    for cfg in cfgs {
        let first = registry.make(cfg)?;
        limits.push(first.max_episode_steps().unwrap_or(EVAL_MAX_STEPS));
        envs.push(first);
        for _ in 1..episodes {
            envs.push(registry.make(cfg)?);
        }
    }
    let total = envs.len();
    let Some(d) = envs.first().map(|e| e.observation_space().flat_dim()) else { return Ok(Vec::new()) };
    let seed_of = |g: usize| seed.wrapping_add((g % episodes) as u64);
    let (mut obs, mut masks) = (vec![0.0f32; total * d], vec![None; total]);
    for (g, env) in envs.iter_mut().enumerate() {
        if env.observation_space().flat_dim() != d {
            return Err(LearnError::Config(format!("{}: observations of another width", cfgs[g / episodes])));
        }
        masks[g] = env.reset_into(Some(seed_of(g)), &mut obs[g * d..(g + 1) * d])?.action_mask;
    }
    let mut uses_masks = masks.iter().any(Option::is_some);
    let (mut rets, mut costs, mut hit) = (vec![0.0; total], vec![0.0; total], vec![false; total]);
    let (mut lengths, mut live): (Vec<u32>, Vec<usize>) = (vec![0; total], (0..total).collect());
    let (mut batch, mut batch_masks) = (vec![0.0f32; total * d], Vec::with_capacity(total));
    let mut scratch = policy.batch_scratch(total);
    while !live.is_empty() {
        for (k, &g) in live.iter().enumerate() {
            batch[k * d..(k + 1) * d].copy_from_slice(&obs[g * d..(g + 1) * d]);
        }
        batch_masks.clear();
        if uses_masks {
            batch_masks.extend(live.iter().map(|&g| masks[g]));
        }
        let actions = policy.act_batch(&mut scratch, &batch[..live.len() * d], &batch_masks)?;
        let mut still = 0;
        for k in 0..live.len() {
            let g = live[k];
            let action = match actions {
                BatchActions::Discrete(a) => ActionRef::Discrete(a[k]),
                BatchActions::Continuous(a) => {
                    let o = a.len() / live.len();
                    ActionRef::Continuous(&a[k * o..(k + 1) * o])
                }
            };
            let row = &mut obs[g * d..(g + 1) * d];
            let tr = envs[g].step_into(action, row)?;
            lengths[g] += 1;
            if let Some(j) = row.iter().position(|v| !v.is_finite()) {
                return Err(LearnError::Config(format!(
                    "{}: observation component {j} is {} at step {} of episode {} (seed {})",
                    cfgs[g / episodes],
                    row[j],
                    lengths[g],
                    g % episodes,
                    seed_of(g)
                )));
            }
            rets[g] += tr.reward;
            costs[g] += tr.cost;
            hit[g] |= tr.info.catastrophe;
            masks[g] = tr.info.action_mask;
            uses_masks |= tr.info.action_mask.is_some();
            if !(tr.terminated || tr.truncated) && lengths[g] < limits[g / episodes] {
                live[still] = g;
                still += 1;
            }
        }
        live.truncate(still);
    }
    let n = episodes as f64;
    Ok((0..cfgs.len())
        .map(|c| {
            let at = c * episodes..(c + 1) * episodes;
            let hits = hit[at.clone()].iter().filter(|h| **h).count();
            CellResult {
                values: Vec::new(),
                mean_return: rets[at.clone()].iter().sum::<f64>() / n,
                mean_cost: costs[at.clone()].iter().sum::<f64>() / n,
                catastrophe_rate: hits as f64 / n,
                cvar10_return: cvar10(&rets[at.clone()]),
                episodes,
                steps: lengths[at.clone()].iter().map(|&l| u64::from(l)).sum(),
                returns: rets[at.clone()].to_vec(),
                costs: costs[at].to_vec(),
            }
        })
        .collect())
}

/// Rows (episodes) a stress worker's batch aims at: cells are grouped into batches of
/// ⌈ROWS / episodes⌉ cells. The grouping depends on the episode count only, never on the threads.
pub const BATCH_ROWS: usize = 256;

/// A policy to stress: its name in the report, the policy, and its deployment spec.
pub struct StressRun<'a> {
    pub name: String,
    pub policy: &'a Policy,
    pub env: EnvConfig,
}

/// How to run a stress test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StressOptions {
    /// Episodes per cell (≥ 1).
    pub episodes: usize,
    /// Seed of episode 0 (episode `i`: `seed + i`).
    pub seed: u64,
    /// Worker threads (≥ 1); the results do not depend on it.
    pub threads: usize,
}

/// One run's stress results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunStress {
    pub name: String,
    /// The run's deployment spec (every cell's starting point).
    pub env: EnvConfig,
    /// In the grid's cell order.
    pub cells: Vec<CellResult>,
    /// Every axis at its nominal value (the grid's cell if it holds it).
    pub nominal: CellResult,
    /// The cell of the lowest mean return (the first of equals).
    pub worst_cell: usize,
    /// Mean over the cells of their mean returns.
    pub mean_over_cells: f64,
}

/// Spearman correlations across runs between the nominal mean return and the mean return in each
/// cell, in each run's worst cell, and over the grid (see [`spearman`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RankCorrelation {
    pub cells: Vec<Option<f64>>,
    pub worst: Option<f64>,
    pub mean_over_cells: Option<f64>,
}

/// Everything a stress test found (what `stress.json` holds, beside provenance).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StressReport {
    pub grid: StressGrid,
    pub episodes: usize,
    pub seed: u64,
    pub runs: Vec<RunStress>,
    /// With two runs or more.
    pub rank_correlation: Option<RankCorrelation>,
    /// Environment steps taken over all cells and runs.
    pub steps: u64,
}

/// Evaluates every run on every cell (and its nominal cell where the grid lacks it), cells spread
/// over `opts.threads` workers. The axes are checked against each run's spec first
/// ([`StressGrid::target`]).
pub fn run(
    grid: &StressGrid,
    runs: &[StressRun<'_>],
    registry: &Registry,
    opts: &StressOptions,
) -> Result<StressReport, LearnError> {
    if opts.episodes == 0 {
        return Err(LearnError::Config("episodes must be at least 1".into()));
    }
    if opts.threads == 0 {
        return Err(LearnError::Config("threads must be at least 1".into()));
    }
    let targets = runs
        .iter()
        .map(|r| grid.target(&r.env, registry).map_err(|e| LearnError::Config(format!("{}: {e}", r.name))))
        .collect::<Result<Vec<_>, _>>()?;
    let cells = grid.cells();
    let nominal_cell = grid.nominal_cell();
    // Per run the cells 0..cells, and `cells` standing for the nominal where the grid lacks it,
    // grouped into batches; a job is one run's batch.
    let per_run = cells + usize::from(nominal_cell.is_none());
    let group = BATCH_ROWS.div_ceil(opts.episodes).max(1);
    let jobs: Vec<(usize, std::ops::Range<usize>)> = (0..runs.len())
        .flat_map(|r| (0..per_run).step_by(group).map(move |c| (r, c..(c + group).min(per_run))))
        .collect();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let job = |(r, range): &(usize, std::ops::Range<usize>)| -> Result<Vec<CellResult>, LearnError> {
        let values: Vec<Vec<f64>> =
            range.clone().map(|c| if c < cells { grid.values(c) } else { grid.nominal() }).collect();
        let cfgs: Vec<EnvConfig> = values.iter().map(|v| grid.config(&targets[*r], v)).collect();
        let mut res = evaluate_cells(runs[*r].policy, registry, &cfgs, opts.episodes, opts.seed)
            .map_err(|e| LearnError::Config(format!("{}: {e}", runs[*r].name)))?;
        for (cell, v) in res.iter_mut().zip(values) {
            cell.values = v;
        }
        Ok(res)
    };
    let mut done: Vec<(usize, Result<Vec<CellResult>, LearnError>)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..opts.threads.min(jobs.len()).max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut out = Vec::new();
                    while !failed.load(Ordering::Relaxed) {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        let Some(spec) = jobs.get(j) else { break };
                        let res = job(spec);
                        failed.fetch_or(res.is_err(), Ordering::Relaxed);
                        out.push((j, res));
                    }
                    out
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().unwrap_or_default()).collect()
    });
    done.sort_by_key(|d| d.0);
    let mut results: Vec<Option<CellResult>> = vec![None; runs.len() * per_run];
    for (j, res) in done {
        let (r, range) = &jobs[j];
        for (c, cell) in range.clone().zip(res?) {
            results[r * per_run + c] = Some(cell);
        }
    }
    let mut out = Vec::new();
    for (r, run) in runs.iter().enumerate() {
        let mut take = |c: usize| {
            results[r * per_run + c]
                .take()
                .ok_or_else(|| LearnError::Config(format!("{}: cell {c} was not evaluated", run.name)))
        };
        let cells_r: Vec<CellResult> = (0..cells).map(&mut take).collect::<Result<_, _>>()?;
        let nominal = match nominal_cell {
            Some(c) => cells_r[c].clone(),
            None => take(cells)?,
        };
        let worst_cell = (0..cells).fold(0, |w, c| if cells_r[c].mean_return < cells_r[w].mean_return { c } else { w });
        let mean_over_cells = cells_r.iter().map(|c| c.mean_return).sum::<f64>() / cells as f64;
        out.push(RunStress {
            name: run.name.clone(),
            env: run.env.clone(),
            cells: cells_r,
            nominal,
            worst_cell,
            mean_over_cells,
        });
    }
    let rank_correlation = (out.len() >= 2).then(|| {
        let nominal: Vec<f64> = out.iter().map(|r| r.nominal.mean_return).collect();
        let column = |f: &dyn Fn(&RunStress) -> f64| spearman(&nominal, &out.iter().map(f).collect::<Vec<_>>());
        RankCorrelation {
            cells: (0..cells).map(|c| column(&|r| r.cells[c].mean_return)).collect(),
            worst: column(&|r| r.cells[r.worst_cell].mean_return),
            mean_over_cells: column(&|r| r.mean_over_cells),
        }
    });
    let steps = out
        .iter()
        .map(|r| {
            r.cells.iter().map(|c| c.steps).sum::<u64>() + if nominal_cell.is_none() { r.nominal.steps } else { 0 }
        })
        .sum();
    Ok(StressReport {
        grid: grid.clone(),
        episodes: opts.episodes,
        seed: opts.seed,
        runs: out,
        rank_correlation,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(s: &str) -> Axis {
        Axis::parse(s).unwrap_or_else(|e| panic!("{s}: {e}"))
    }
    fn axis_err(s: &str) -> String {
        match Axis::parse(s) {
            Err(e @ LearnError::Config(_)) => e.to_string(),
            Err(e) => panic!("{s}: not a config error: {e}"),
            Ok(a) => panic!("{s} parsed: {a:?}"),
        }
    }

    #[test]
    fn ranges_and_lists_parse_to_sorted_values() {
        let a = axis("masspole=0.5:1.5:11");
        assert_eq!((a.name.as_str(), a.kind, a.values.len()), ("masspole", AxisKind::Param, 11));
        assert_eq!((a.values[0], a.values[5], a.values[10]), (0.5, 1.0, 1.5));
        assert_eq!(axis("length = 2, 0.5,1").values, vec![0.5, 1.0, 2.0]);
        assert_eq!(axis("action_delay=0:3:4").values, vec![0.0, 1.0, 2.0, 3.0]);
        assert_eq!(axis("action_delay=0:3:4").kind, AxisKind::ActionDelay);
        assert_eq!(axis("disturbance=0:1:3").values, vec![0.0, 0.5, 1.0]);
        assert_eq!(axis("gravity=1:1:1").values, vec![1.0]);
        assert_eq!(axis("actuator_gain=0.5,1").kind.nominal(), 1.0);
    }

    #[test]
    fn bad_axes_are_named_errors() {
        let cases = [
            ("masspole", "expected NAME=lo:hi:n"),
            ("=1,2", "no name"),
            ("masspole=", "empty range"),
            ("masspole=1,,2", "an empty value"),
            ("masspole=1,x", "`x` is not a finite number"),
            ("masspole=1:2", "is not lo:hi:n"),
            ("masspole=1:2:3:4", "is not lo:hi:n"),
            ("masspole=1:2:0", "n = 0"),
            ("masspole=1:2:-1", "not a whole number"),
            ("masspole=1:2:2.5", "not a whole number"),
            ("masspole=2:1:3", "lo 2 > hi 1"),
            ("masspole=1:2:1", "n = 1 takes lo = hi"),
            ("masspole=1:1:3", "the same value 3 times"),
            ("masspole=1,1", "appears twice"),
            ("masspole=-0.5,1", "negative"),
            ("masspole=inf,1", "not a finite number"),
            ("action_delay=-1,0", "not a delay"),
            ("observation_delay=0.5", "not a delay"),
            ("action_delay=0:3:3", "1.5 is not a delay"),
            ("observation_noise=-0.1,0", "negative"),
            ("action_noise=-1", "negative"),
            ("actuator_gain=-1,1", "negative"),
            ("disturbance=0,1.5", "outside [0, 1]"),
            ("disturbance=-0.1", "outside [0, 1]"),
        ];
        for (text, says) in cases {
            let e = axis_err(text);
            assert!(e.contains(&format!("axis `{text}`")) && e.contains(says), "{text}: {e}");
        }
        let e = StressGrid::new(vec![axis("length=1,2"), axis("length=0.5")]).unwrap_err().to_string();
        assert!(e.contains("axis `length` is given twice"), "{e}");
    }

    #[test]
    fn cells_are_row_major_and_the_nominal_cell_is_found() {
        let g = StressGrid::new(vec![axis("masspole=0.5,1,1.5"), axis("action_delay=0,2")]).unwrap();
        assert_eq!(g.cells(), 6);
        assert_eq!(g.values(0), vec![0.5, 0.0]);
        assert_eq!(g.values(1), vec![0.5, 2.0]);
        assert_eq!(g.values(5), vec![1.5, 2.0]);
        assert_eq!(g.nominal(), vec![1.0, 0.0]);
        assert_eq!(g.nominal_cell(), Some(2));
        let off = StressGrid::new(vec![axis("masspole=0.5,1.5")]).unwrap();
        assert_eq!(off.nominal_cell(), None);
        let none = StressGrid::new(vec![]).unwrap();
        assert_eq!((none.cells(), none.values(0), none.nominal_cell()), (1, vec![], Some(0)));
    }

    /// The builtin registry with every robustness wrapper kind registered as the identity, so that
    /// the mapping and the checks can be tested before the real wrappers exist.
    fn with_stand_in_wrappers() -> Registry {
        fn identity(
            _: &WrapperConfig,
            env: Box<dyn trustrl_env::DynEnv>,
        ) -> trustrl_env::Result<Box<dyn trustrl_env::DynEnv>> {
            Ok(env)
        }
        let mut r = crate::registry();
        for name in
            ["action_delay", "observation_delay", "observation_noise", "action_noise", "actuator_gain", "disturbance"]
        {
            r.register_wrapper(trustrl_env::WrapperKind {
                name,
                description: "stand-in",
                apply: identity,
                training_only: false,
            });
        }
        r
    }

    fn wrapper(kind: &str, key: &str, value: serde_json::Value) -> WrapperConfig {
        let mut options = serde_json::Map::new();
        options.insert(key.into(), value);
        WrapperConfig { kind: kind.into(), options }
    }

    #[test]
    fn sustained_pushes_set_the_disturbance_wrappers_duration() {
        let r = with_stand_in_wrappers();
        let base = EnvConfig::new("Pendulum-v1");
        let g = StressGrid::new(vec![axis("disturbance=0,0.5"), axis("action_noise=0,0.1")]).unwrap();
        assert!(g.clone().with_disturbance_duration(0).is_err(), "a push lasts at least a step");
        let g = g.with_disturbance_duration(10).unwrap();
        let t = g.target(&base, &r).unwrap();
        let mut push = wrapper("disturbance", "strength", serde_json::json!(0.5));
        push.options.insert("duration".into(), serde_json::json!(10));
        let cfg = g.config(&t, &[0.5, 0.1]);
        assert_eq!(cfg.wrappers, vec![push, wrapper("action_noise", "std", serde_json::json!(0.1))]);
        // Nominal strength: no wrapper at all, whatever the duration.
        assert_eq!(g.config(&t, &g.nominal()), base);
    }

    #[test]
    fn every_axis_maps_to_its_spec_change() {
        let r = with_stand_in_wrappers();
        let mut base = EnvConfig::new("CartPole-v1");
        base.params.insert("length".into(), 0.6);
        let names = [
            "length=0.5,1",
            "masspole=2",
            "action_delay=0,3",
            "observation_delay=2",
            "observation_noise=0,0.1",
            "action_noise=0.2",
            "actuator_gain=0.8,1",
            "disturbance=0,0.5",
        ];
        let g = StressGrid::new(names.iter().map(|s| axis(s)).collect()).unwrap();
        let t = g.target(&base, &r).unwrap();
        // Off-nominal everywhere: every parameter scaled, every wrapper appended in axis order.
        let cfg = g.config(&t, &[0.5, 2.0, 3.0, 2.0, 0.1, 0.2, 0.8, 0.5]);
        assert_eq!(cfg.params["length"], 0.3, "scale of the spec's own value");
        assert!((cfg.params["masspole"] - 0.2).abs() < 1e-12, "scale of the default 0.1");
        assert_eq!(
            cfg.wrappers,
            vec![
                wrapper("action_delay", "steps", serde_json::json!(3)),
                wrapper("observation_delay", "steps", serde_json::json!(2)),
                wrapper("observation_noise", "std", serde_json::json!(0.1)),
                wrapper("action_noise", "std", serde_json::json!(0.2)),
                wrapper("actuator_gain", "gain", serde_json::json!(0.8)),
                wrapper("disturbance", "strength", serde_json::json!(0.5)),
            ]
        );
        // Nominal everywhere: the spec itself.
        let nominal = g.config(&t, &g.nominal());
        assert_eq!(nominal, base);
        // A spec's own wrappers stay, the axis's come after them.
        let mut wrapped = base.clone();
        wrapped.wrappers.push(wrapper("observation_noise", "std", serde_json::json!(0.01)));
        let g1 = StressGrid::new(vec![axis("action_delay=1")]).unwrap();
        let cfg = g1.config(&g1.target(&wrapped, &r).unwrap(), &[1.0]);
        assert_eq!(cfg.wrappers[0].kind, "observation_noise");
        assert_eq!(cfg.wrappers[1], wrapper("action_delay", "steps", serde_json::json!(1)));
    }

    #[test]
    fn axes_are_checked_against_the_environment() {
        let r = with_stand_in_wrappers();
        let err = |axes: &[&str], id: &str, reg: &Registry| {
            let g = StressGrid::new(axes.iter().map(|s| axis(s)).collect()).unwrap();
            match g.target(&EnvConfig::new(id), reg) {
                Err(e @ LearnError::Config(_)) => e.to_string(),
                Err(e) => panic!("not a config error: {e}"),
                Ok(_) => panic!("{axes:?} accepted on {id}"),
            }
        };
        let e = err(&["mass_pole=1,2"], "CartPole-v1", &r);
        assert!(
            e.contains("CartPole-v1 has no physical parameter `mass_pole`") && e.contains("masspole, length"),
            "{e}"
        );
        let e = err(&["disturbance=0.5"], "MountainCar-v0", &r);
        assert!(e.contains("axis `disturbance`: MountainCar-v0 has no disturbance input"), "{e}");
        let e = err(&["gravity=0.5:200:3"], "CartPole-v1", &r);
        assert!(e.contains("axis `gravity`") && e.contains("outside the valid [0, 1000]"), "{e}");
        // A registry without a wrapper axis's kind (the builtin one before the robustness wrappers
        // are merged): a clear error.
        if crate::registry().wrapper("action_delay").is_err() {
            let e = err(&["action_delay=1"], "CartPole-v1", &crate::registry());
            assert!(e.contains("the wrapper kind `action_delay` is not registered (kinds: clip_action"), "{e}");
        }
        // The disturbance check comes first: it is about the environment, not the registry.
        let e = err(&["disturbance=0.5"], "Acrobot-v1", &crate::registry());
        assert!(e.contains("no disturbance input"), "{e}");
        // Parameter axes work with the builtin registry.
        let g = StressGrid::new(vec![axis("masspole=0.5,1.5")]).unwrap();
        assert!(g.target(&EnvConfig::new("CartPole-v1"), &crate::registry()).is_ok());
    }

    #[test]
    fn cvar_and_spearman() {
        assert_eq!(cvar10(&[5.0, 1.0, 3.0]), 1.0, "⌈3/10⌉ = 1 worst");
        let v: Vec<f64> = (0..30).map(f64::from).collect();
        assert_eq!(cvar10(&v), 1.0, "⌈30/10⌉ = 3 worst: 0, 1, 2");
        assert_eq!(cvar10(&(0..11).map(f64::from).collect::<Vec<_>>()), 0.5, "⌈11/10⌉ = 2");
        assert!(cvar10(&[]).is_nan());
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]), Some(1.0));
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]), Some(-1.0));
        // Monotone but not linear: still 1.
        assert_eq!(spearman(&[1.0, 2.0, 3.0, 4.0], &[1.0, 8.0, 27.0, 1000.0]), Some(1.0));
        // Ties take average ranks: x ranks (1.5, 1.5, 3), y ranks (1, 2, 3) → ρ = √3/2.
        let rho = spearman(&[1.0, 1.0, 2.0], &[1.0, 2.0, 3.0]).unwrap();
        assert!((rho - 3f64.sqrt() / 2.0).abs() < 1e-12, "{rho}");
        assert_eq!(spearman(&[1.0, 1.0], &[1.0, 2.0]), None, "no spread");
        assert_eq!(spearman(&[1.0], &[1.0]), None);
        assert_eq!(spearman(&[1.0, 2.0], &[1.0]), None);
    }

    /// A CartPole policy that pushes towards the side the pole falls to (angle + angular velocity),
    /// as an exported 4 → 2 identity-activation network.
    fn balancer() -> Policy {
        use trustrl_nn::{Activation, Mlp};
        let mut net = Mlp::<f32>::new(&[4, 2], &[Activation::Identity]).unwrap();
        // Row 0 (left) = −(θ + θ̇), row 1 (right) = θ + θ̇.
        net.params[..8].copy_from_slice(&[0.0, 0.0, -1.0, -1.0, 0.0, 0.0, 1.0, 1.0]);
        Policy::new(net, None, crate::export::ActionHead::Argmax)
    }

    #[test]
    fn a_batched_cell_equals_sequential_evaluation() {
        let r = crate::registry();
        let mut policy = balancer();
        let mut cfg = EnvConfig::new("CartPole-v1");
        cfg.params.insert("length".into(), 0.3);
        let cell = evaluate_cell(&policy, &r, &cfg, 7, 40).unwrap();
        let maker = trustrl_env::EnvMaker::new(cfg.clone(), std::sync::Arc::new(r.clone())).unwrap();
        let (mean, _, cost) = crate::policy::evaluate(&mut policy, &maker, 7, 40).unwrap();
        assert_eq!((cell.mean_return, cell.mean_cost), (mean, cost));
        assert_eq!(cell.steps as f64, cell.returns.iter().sum::<f64>(), "CartPole pays 1 a step");
        assert!(cell.mean_return > 100.0, "the balancer balances: {}", cell.mean_return);
        assert!(evaluate_cell(&policy, &r, &EnvConfig::new("CartPole-v1"), 0, 0).is_err());
    }

    #[test]
    fn catastrophes_and_costs_are_counted_per_episode() {
        // SafeNavigation-v0: a point starting at (−50, 0) in a corridor |y| < 5; touching a wall is
        // a catastrophe (cost 1) and ends the episode. Pushing up hits it; standing still never.
        use trustrl_nn::{Activation, Mlp};
        let r = crate::registry();
        let push = |up: f32| {
            let mut net = Mlp::<f32>::new(&[2, 2], &[Activation::Identity]).unwrap();
            let b = net.layers()[0].bias;
            net.params[b + 1] = up;
            let head = crate::export::ActionHead::Clip { low: vec![-1.0; 2], high: vec![1.0; 2] };
            Policy::new(net, None, head)
        };
        let cfg = EnvConfig::new("SafeNavigation-v0");
        let hit = evaluate_cell(&push(1.0), &r, &cfg, 4, 0).unwrap();
        assert_eq!((hit.catastrophe_rate, hit.mean_cost), (1.0, 1.0));
        assert!(hit.steps < 4 * 20, "each episode ends at the wall: {} steps", hit.steps);
        let calm = evaluate_cell(&push(0.0), &r, &cfg, 4, 0).unwrap();
        assert_eq!((calm.catastrophe_rate, calm.mean_cost, calm.steps), (0.0, 0.0, 400), "truncated at 100");
        assert_eq!(calm.cvar10_return, calm.returns.iter().copied().fold(f64::INFINITY, f64::min));
    }

    fn report(threads: usize, axes: &[&str], policies: &[&Policy]) -> StressReport {
        let g = StressGrid::new(axes.iter().map(|s| axis(s)).collect()).unwrap();
        let runs: Vec<StressRun> = policies
            .iter()
            .enumerate()
            .map(|(i, p)| StressRun { name: format!("run{i}"), policy: p, env: EnvConfig::new("CartPole-v1") })
            .collect();
        run(&g, &runs, &crate::registry(), &StressOptions { episodes: 6, seed: 7, threads }).unwrap()
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let (a, b) = (balancer(), {
            let mut p = balancer();
            p.net.params[6] = 0.2; // a weaker balancer: a different policy, a different ranking
            p
        });
        let one = report(1, &["length=0.5:1.5:3", "masspole=0.5,2"], &[&a, &b]);
        let three = report(3, &["length=0.5:1.5:3", "masspole=0.5,2"], &[&a, &b]);
        assert_eq!(one, three);
        // A grid of several batches per run (⌈256 / 6⌉ = 43 cells a batch): 3 jobs per run.
        let big = ["length=0.5:1.5:3", "masspole=0.5:2:30"];
        let (b1, b2) = (report(1, &big, &[&a, &b]), report(2, &big, &[&a, &b]));
        assert_eq!(b1.runs[0].cells.len(), 90);
        assert_eq!(b1, b2);
        assert_eq!(b1, report(4, &big, &[&a, &b]));
        assert_eq!(one.runs[0].cells.len(), 6);
        assert_eq!(one.runs[0].cells[1].values, vec![0.5, 2.0]);
        // The nominal (1, 1) is not on this grid: evaluated apart, and equal to a grid that holds it.
        let with = report(2, &["length=1", "masspole=1"], &[&a]);
        assert_eq!(one.runs[0].nominal.returns, with.runs[0].cells[0].returns);
        let worst = &one.runs[0].cells[one.runs[0].worst_cell];
        assert!(one.runs[0].cells.iter().all(|c| c.mean_return >= worst.mean_return));
        let rc = one.rank_correlation.as_ref().unwrap();
        assert_eq!(rc.cells.len(), 6);
        assert!(with.rank_correlation.is_none(), "one run: no rank table");
        let steps: u64 = one.runs.iter().map(|r| r.cells.iter().map(|c| c.steps).sum::<u64>() + r.nominal.steps).sum();
        assert_eq!(one.steps, steps);
        // No axis: the nominal cell alone.
        let none = report(2, &[], &[&a]);
        assert_eq!(none.runs[0].cells.len(), 1);
        assert_eq!(none.runs[0].nominal, none.runs[0].cells[0]);
        assert_eq!(none.runs[0].nominal.returns, with.runs[0].nominal.returns);
    }

    #[test]
    fn common_random_numbers_seed_episode_i_with_s_plus_i() {
        let a = balancer();
        let g = StressGrid::new(vec![]).unwrap();
        let runs = [StressRun { name: "a".into(), policy: &a, env: EnvConfig::new("CartPole-v1") }];
        let opts = |seed, episodes| StressOptions { episodes, seed, threads: 1 };
        let r5 = run(&g, &runs, &crate::registry(), &opts(5, 4)).unwrap();
        let r6 = run(&g, &runs, &crate::registry(), &opts(6, 3)).unwrap();
        assert_eq!(r5.runs[0].nominal.returns[1..], r6.runs[0].nominal.returns[..]);
        assert!(run(&g, &runs, &crate::registry(), &opts(5, 0)).is_err());
        assert!(run(&g, &runs, &crate::registry(), &StressOptions { threads: 0, ..opts(5, 1) }).is_err());
    }

    /// End-to-end cells of the wrapper axes, on the real wrappers (merged from the wrappers branch).
    #[test]
    fn wrapper_axes_run_end_to_end() {
        let a = balancer();
        let r = crate::registry();
        for axes in [
            &["action_delay=0:4:5"][..],
            &["observation_delay=0,1,3"],
            &["observation_noise=0,0.05,0.5"],
            &["disturbance=0:1:3"],
            &["action_delay=0,2", "masspole=0.5,1.5"],
        ] {
            let g = StressGrid::new(axes.iter().map(|s| axis(s)).collect()).unwrap();
            let runs = [StressRun { name: "a".into(), policy: &a, env: EnvConfig::new("CartPole-v1") }];
            let rep = run(&g, &runs, &r, &StressOptions { episodes: 5, seed: 1, threads: 2 }).unwrap();
            let cells = &rep.runs[0].cells;
            // The nominal value is the plain environment; the strongest shift hurts.
            let nominal = &rep.runs[0].nominal;
            assert!(cells.last().unwrap().mean_return <= nominal.mean_return, "{axes:?}");
            assert_eq!(rep.runs[0].cells.len(), g.cells());
        }
        // Action noise needs continuous actions: Pendulum with a zero policy.
        use trustrl_nn::{Activation, Mlp};
        let zero = Policy::new(
            Mlp::<f32>::new(&[3, 1], &[Activation::Identity]).unwrap(),
            None,
            crate::export::ActionHead::Clip { low: vec![-2.0], high: vec![2.0] },
        );
        let g = StressGrid::new(vec![axis("action_noise=0,0.5"), axis("disturbance=0,1")]).unwrap();
        let runs = [StressRun { name: "z".into(), policy: &zero, env: EnvConfig::new("Pendulum-v1") }];
        let rep = run(&g, &runs, &r, &StressOptions { episodes: 3, seed: 1, threads: 2 }).unwrap();
        assert_eq!(rep.runs[0].cells.len(), 4);
        assert_ne!(rep.runs[0].cells[0].returns, rep.runs[0].cells[3].returns);
        // Actuator gain, also continuous only; a zero action is the same at any gain.
        let g = StressGrid::new(vec![axis("actuator_gain=0.5,1"), axis("disturbance=0,1")]).unwrap();
        let rep = run(&g, &runs, &r, &StressOptions { episodes: 3, seed: 1, threads: 2 }).unwrap();
        assert_eq!(rep.runs[0].cells[0].returns, rep.runs[0].cells[2].returns);
        assert_ne!(rep.runs[0].cells[0].returns, rep.runs[0].cells[1].returns);
    }
}
