use super::{ActOf, ObsOf, Wrapper};
use crate::{from_snapshot, to_snapshot, BoxSpace, Env, EnvError, Reset, Result, Snapshot, Space, Step};
use serde::{Deserialize, Serialize};

/// Running mean and variance, merged batch-wise (Chan et al.'s parallel algorithm), as Gymnasium's and
/// SB3's `RunningMeanStd`: starts at mean 0, variance 1, count `epsilon`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
}

impl RunningMeanStd {
    /// Default `epsilon` (initial count) is 1e-4, as in Gymnasium.
    pub fn new(dim: usize, epsilon: f64) -> Self {
        RunningMeanStd { mean: vec![0.0; dim], var: vec![1.0; dim], count: epsilon }
    }
    /// Adds a batch of samples (`rows.len()` a multiple of the dimension), merged as one batch with
    /// its population mean and variance, as SB3's `VecNormalize` does with each step of a vector env.
    pub fn update_batch(&mut self, rows: &[f32]) {
        let d = self.mean.len();
        let n = rows.len() / d.max(1);
        if n == 0 {
            return;
        }
        let nf = n as f64;
        let tot = self.count + nf;
        for i in 0..d {
            let col = rows.iter().skip(i).step_by(d).map(|&x| x as f64);
            let bmean = col.clone().sum::<f64>() / nf;
            let bvar = col.map(|x| (x - bmean).powi(2)).sum::<f64>() / nf;
            let delta = bmean - self.mean[i];
            let m2 = self.var[i] * self.count + bvar * nf + delta * delta * self.count * nf / tot;
            self.mean[i] += delta * nf / tot;
            self.var[i] = m2 / tot;
        }
        self.count = tot;
    }

    /// Adds one sample.
    pub fn update_one(&mut self, x: impl IntoIterator<Item = f64>) {
        // A batch of one: batch mean = x, batch variance = 0.
        let tot = self.count + 1.0;
        for ((m, v), xi) in self.mean.iter_mut().zip(&mut self.var).zip(x) {
            let delta = xi - *m;
            let new_mean = *m + delta * 1.0 / tot;
            let m2 = *v * self.count + 0.0 + delta * delta * self.count * 1.0 / tot;
            *m = new_mean;
            *v = m2 / tot;
        }
        self.count = tot;
    }
}

/// Normalization statistics of an observation normalizer, exportable with a policy.
///
/// Applied as `clip((obs - mean) / sqrt(var + epsilon), -clip, clip)` (no clipping when `clip` is `None`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormStats {
    pub rms: RunningMeanStd,
    pub epsilon: f64,
    pub clip: Option<f64>,
}

impl ObsNormStats {
    pub fn normalize(&self, obs: &mut [f32]) {
        for ((o, m), v) in obs.iter_mut().zip(&self.rms.mean).zip(&self.rms.var) {
            let mut z = (*o as f64 - m) / (v + self.epsilon).sqrt();
            if let Some(c) = self.clip {
                z = z.clamp(-c, c);
            }
            *o = z as f32;
        }
    }
}

/// Normalizes observations with running statistics (Gymnasium's `NormalizeObservation`; with `clip`,
/// SB3's `VecNormalize`). Statistics update on every reset and step unless frozen with
/// [`NormalizeObservation::set_update`] (do that for evaluation).
#[derive(Debug, Clone)]
pub struct NormalizeObservation<E> {
    env: E,
    stats: ObsNormStats,
    update: bool,
    space: Space,
}

impl<E: Env> NormalizeObservation<E>
where
    E::Obs: AsMut<[f32]> + AsRef<[f32]>,
{
    /// `epsilon` default 1e-8; `clip` default `None` (Gymnasium) or `Some(10.0)` (SB3).
    pub fn new(env: E, epsilon: f64, clip: Option<f64>) -> Result<Self> {
        if epsilon.is_nan() || epsilon <= 0.0 {
            return Err(EnvError::InvalidConfig(format!("epsilon must be > 0, got {epsilon}")));
        }
        let dim = env
            .observation_space()
            .as_box()
            .map(|b| b.dim())
            .ok_or_else(|| EnvError::InvalidConfig("NormalizeObservation needs a Box observation space".into()))?;
        let c = clip.map_or(f32::INFINITY, |c| c as f32);
        let space = Space::Box(BoxSpace::uniform(dim, -c, c));
        Ok(NormalizeObservation {
            env,
            stats: ObsNormStats { rms: RunningMeanStd::new(dim, 1e-4), epsilon, clip },
            update: true,
            space,
        })
    }
    pub fn stats(&self) -> &ObsNormStats {
        &self.stats
    }
    /// Replaces the statistics (e.g. loaded from a checkpoint).
    pub fn set_stats(&mut self, stats: ObsNormStats) -> Result<()> {
        if stats.rms.mean.len() != self.stats.rms.mean.len() || stats.rms.var.len() != stats.rms.mean.len() {
            return Err(EnvError::InvalidConfig("normalization statistics have the wrong dimension".into()));
        }
        self.stats = stats;
        Ok(())
    }
    /// Whether statistics keep updating.
    pub fn set_update(&mut self, update: bool) {
        self.update = update;
    }
    fn apply(&mut self, obs: &mut E::Obs) {
        if self.update {
            self.stats.rms.update_one(obs.as_ref().iter().map(|&v| v as f64));
        }
        self.stats.normalize(obs.as_mut());
    }
}

impl<E: Env> Wrapper for NormalizeObservation<E>
where
    E::Obs: AsMut<[f32]> + AsRef<[f32]>,
{
    inner_env!();
    fn wrapped_observation_space(&self) -> &Space {
        &self.space
    }
    fn on_reset(&mut self, seed: Option<u64>) -> Result<Reset<ObsOf<Self>>> {
        let mut r = self.env.reset(seed)?;
        self.apply(&mut r.obs);
        Ok(r)
    }
    fn on_step(&mut self, action: &ActOf<Self>) -> Result<Step<ObsOf<Self>>> {
        let mut s = self.env.step(action)?;
        self.apply(&mut s.obs);
        Ok(s)
    }
    fn wrapped_observe(&self) -> Option<ObsOf<Self>> {
        let mut o = self.env.observe()?;
        self.stats.normalize(o.as_mut());
        Some(o)
    }
    fn wrapped_observation_normalization(&self) -> Option<&ObsNormStats> {
        Some(&self.stats)
    }
    fn on_snapshot(&self) -> Result<Snapshot> {
        to_snapshot(&(self.env.snapshot()?, &self.stats.rms, &self.update))
    }
    fn on_restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        let inner: Snapshot;
        (inner, self.stats.rms, self.update) = from_snapshot(snapshot)?;
        self.env.restore(&inner)
    }
}

/// Scales rewards so that their discounted sum has roughly unit variance (Gymnasium's
/// `NormalizeReward`): `r / sqrt(var(G) + epsilon)` with `G ← γ·G·(1 − terminated) + r`. Costs pass
/// through unscaled.
#[derive(Debug, Clone)]
pub struct NormalizeReward<E> {
    env: E,
    pub return_rms: RunningMeanStd,
    discounted: f64,
    gamma: f64,
    epsilon: f64,
    update: bool,
}

impl<E: Env> NormalizeReward<E> {
    /// Gymnasium's defaults: `gamma` 0.99, `epsilon` 1e-8.
    pub fn new(env: E, gamma: f64, epsilon: f64) -> Result<Self> {
        if !(0.0..=1.0).contains(&gamma) || epsilon.is_nan() || epsilon <= 0.0 {
            return Err(EnvError::InvalidConfig(format!(
                "need 0 <= gamma <= 1 and epsilon > 0, got {gamma}, {epsilon}"
            )));
        }
        Ok(NormalizeReward {
            env,
            return_rms: RunningMeanStd::new(1, 1e-4),
            discounted: 0.0,
            gamma,
            epsilon,
            update: true,
        })
    }
    pub fn set_update(&mut self, update: bool) {
        self.update = update;
    }
}

impl<E: Env> Wrapper for NormalizeReward<E> {
    inner_env!();
    fn on_step(&mut self, action: &ActOf<Self>) -> Result<Step<ObsOf<Self>>> {
        let mut s = self.env.step(action)?;
        let not_term = if s.terminated { 0.0 } else { 1.0 };
        self.discounted = self.discounted * self.gamma * not_term + s.reward;
        if self.update {
            self.return_rms.update_one([self.discounted]);
        }
        s.reward /= (self.return_rms.var[0] + self.epsilon).sqrt();
        Ok(s)
    }
    fn on_snapshot(&self) -> Result<Snapshot> {
        to_snapshot(&(self.env.snapshot()?, &self.return_rms, &self.discounted, &self.update))
    }
    fn on_restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        let inner: Snapshot;
        (inner, self.return_rms, self.discounted, self.update) = from_snapshot(snapshot)?;
        self.env.restore(&inner)
    }
}
