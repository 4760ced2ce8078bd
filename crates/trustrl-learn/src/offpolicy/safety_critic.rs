//! The safety critic `Q_risk(s, a)` of Recovery RL (Thananjeyan et al., RA-L 2021, "Recovery RL:
//! Safe Reinforcement Learning with Learned Recovery Zones", arXiv 2010.15920; code
//! abalakrishna123/recovery-rl, `recovery_rl/qrisk.py`, `model.py`): the discounted probability
//! of a future constraint violation when taking `a` in `s` and following the task policy after.
//!
//! - Twin ReLU MLPs on `(s, a)` with a sigmoid on their output: each is an [`offpolicy::Critic`]
//!   whose raw output `z` is read through `σ(z)` here (the sigmoid's derivative `σ(1 − σ)` is
//!   applied to the gradient before the network's backward pass), with Polyak targets.
//! - Target `y = c + (1 − c)(1 − terminated) γ_risk max(Q1', Q2')(s', a')`, `a' ~ π_task(s')`: the
//!   pessimistic max of the twins; `a'` comes from whatever actor the caller passes (Recovery RL:
//!   the task SAC policy, untrained during offline pre-training).
//! - Loss `MSE(Q1, y) + MSE(Q2, y)` (not cross-entropy, as the code), Adam; `risk(s, a) = max(Q1, Q2)`.
//! - Batches from a [`RiskBuffer`]: the offline data plus every online transition; with
//!   `pos_fraction = p` exactly `⌊p·batch⌋` rows are violations and the rest are not (the maze's
//!   0.3, `replay_memory.py` `sample_positive`), otherwise uniform.
//!
//! Departures from the code: the networks use PyTorch's default initialization (as every critic of
//! this crate) instead of Xavier; the critic sees actions scaled to `[-1, 1]` (the task policy's
//! units), where the code sees the environment's; the batch stays `batch_size` where the code
//! shrinks it to `(1 − p)·|D|` on tiny datasets.
//!
//! [`offpolicy::Critic`]: crate::offpolicy::Critic

use crate::collect::replay::ReplayBuffer;
use crate::collect::Flags;
use crate::config::{Keys, LEARNING_RATE, MAX_BATCH, UNIT, UNIT_POSITIVE};
use crate::offline::Dataset;
use crate::offpolicy::{critic_input, ActionScale, Critic};
use crate::runner::checkpoint::Checkpoint;
use crate::LearnError;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::ops::Bound::{Excluded, Included};
use std::path::PathBuf;
use trustrl_nn::Workspace;

/// Offline gradient steps at most (a typo guard).
pub const MAX_PRETRAIN_STEPS: u64 = 100_000_000;

/// The safety critic's settings: the `[risk]` section. Defaults are Recovery RL's code's
/// (`arg_utils.py`), with γ_risk and ε_risk of its Navigation 1 (`scripts/navigation1.sh`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RiskConfig {
    /// Discount γ_risk of the violation probability, in [0, 1]; default 0.8 (Navigation 1;
    /// Navigation 2: 0.65, maze: 0.5).
    pub gamma_risk: f64,
    /// Risk threshold ε_risk: an action with `Q_risk > eps_risk` is unsafe, in [0, 1]; default 0.3
    /// (Navigation 1; Navigation 2: 0.2, maze: 0.15).
    pub eps_risk: f64,
    /// Adam learning rate of the safety critic (and of the recovery policy), > 0 (finite); default 3e-4.
    pub learning_rate: f64,
    /// Polyak coefficient of the target networks, in (0, 1]; default 0.0002.
    pub tau: f64,
    /// Hidden widths (ReLU) of each twin, capped as [`crate::offpolicy::sac::SacConfig::hidden`];
    /// default [256, 256].
    pub hidden: Vec<usize>,
    /// Minibatch size, in [1, 2^20]; default 256.
    pub batch_size: usize,
    /// Gradient steps on the offline data before the first environment step, in [0, 10^8];
    /// default 10,000.
    pub pretrain_steps: u64,
    /// The offline constraint dataset (a file written by `trustrl dataset`); default none, but
    /// required by the algorithms that pre-train (`recovery_rl`, `sqrl`, ...).
    pub offline_data: Option<PathBuf>,
    /// The share of every batch drawn from violations (the rest from the other transitions), in
    /// [0, 1); default none (uniform batches; Recovery RL's maze uses 0.3).
    pub pos_fraction: Option<f64>,
}

impl Default for RiskConfig {
    fn default() -> Self {
        RiskConfig {
            gamma_risk: 0.8,
            eps_risk: 0.3,
            learning_rate: 3e-4,
            tau: 0.0002,
            hidden: vec![256, 256],
            batch_size: 256,
            pretrain_steps: 10_000,
            offline_data: None,
            pos_fraction: None,
        }
    }
}

impl RiskConfig {
    /// Checks every setting; errors name the key (`risk.gamma_risk`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("risk");
        k.float("gamma_risk", self.gamma_risk, UNIT)?;
        k.float("eps_risk", self.eps_risk, UNIT)?;
        k.float("learning_rate", self.learning_rate, LEARNING_RATE)?;
        k.float("tau", self.tau, UNIT_POSITIVE)?;
        k.int("batch_size", self.batch_size as u64, 1..=MAX_BATCH)?;
        k.network("hidden", &self.hidden, "batch_size", self.batch_size as u64)?;
        k.int("pretrain_steps", self.pretrain_steps, 0..=MAX_PRETRAIN_STEPS)?;
        k.opt_float("pos_fraction", self.pos_fraction, (Included(0.0), Excluded(1.0)))
    }

    /// The offline dataset, loaded and checked against the run's environment `env_id` and widths;
    /// `algo` names the algorithm that needs it (the error of an absent `risk.offline_data`).
    pub fn load_dataset(
        &self,
        algo: &str,
        env_id: &str,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<Dataset, LearnError> {
        let path = self.offline_data.as_ref().ok_or_else(|| {
            LearnError::Config(format!(
                "risk.offline_data is required by {algo} (the offline constraint data its safety critic pre-trains on); \
                 make one with `trustrl dataset ENV_ID --transitions N --seed S --out FILE`"
            ))
        })?;
        let data = Dataset::load(path)?;
        data.check("risk.offline_data", env_id, obs_dim, act_dim)?;
        Ok(data)
    }
}

/// The safety critic's transitions `(s, a, c, s', terminated)` (actions in `[-1, 1]`): the offline
/// data, then every online step. It never overwrites (its capacity is the data plus the run's steps),
/// so that the indices of violations stay valid for `pos_fraction` batches.
#[derive(Debug, Clone)]
pub struct RiskBuffer {
    pub buf: ReplayBuffer,
    /// Indices of the transitions with and without a cost.
    pos: Vec<usize>,
    neg: Vec<usize>,
}

impl RiskBuffer {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self, LearnError> {
        Ok(RiskBuffer { buf: ReplayBuffer::new(capacity, obs_dim, act_dim)?, pos: Vec::new(), neg: Vec::new() })
    }
    /// The dataset's transitions (actions mapped from the environment's units by `scale`), with
    /// room for `extra` more.
    pub fn from_dataset(data: &Dataset, scale: &ActionScale, extra: usize) -> Result<Self, LearnError> {
        let t = &data.data;
        let mut b = RiskBuffer::new(t.len().saturating_add(extra), t.obs_dim, t.act_dim)?;
        let mut unit = vec![0.0; t.act_dim];
        let (d, a) = (t.obs_dim, t.act_dim);
        for i in 0..t.len() {
            scale.to_unit(&t.act[i * a..(i + 1) * a], &mut unit);
            let (obs, next) = (&t.obs[i * d..(i + 1) * d], &t.next_obs[i * d..(i + 1) * d]);
            b.push(obs, &unit, t.cost[i], next, t.terminated[i])?;
        }
        Ok(b)
    }
    pub fn len(&self) -> usize {
        self.buf.len()
    }
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }
    /// Transitions with a cost.
    pub fn violations(&self) -> usize {
        self.pos.len()
    }
    /// Appends a transition; an error once full (a run never fills it).
    pub fn push(
        &mut self,
        obs: &[f32],
        unit_act: &[f32],
        cost: f32,
        next_obs: &[f32],
        terminated: bool,
    ) -> Result<(), LearnError> {
        let k = self.buf.len();
        if k == self.buf.capacity() {
            return Err(LearnError::Config(format!("the safety critic's buffer is full ({k} transitions)")));
        }
        let flags = Flags { terminated, catastrophe: cost > 0.0, ..Flags::default() };
        self.buf.push(obs, unit_act, 0.0, cost, next_obs, flags);
        if cost > 0.0 { &mut self.pos } else { &mut self.neg }.push(k);
        Ok(())
    }
    /// Fills `idx`: with `pos_fraction = Some(p)` (and both kinds present) `⌊p·len⌋` violations and
    /// the rest non-violations, each uniform with replacement; else uniform over everything.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, pos_fraction: Option<f64>, idx: &mut [usize]) {
        match pos_fraction {
            Some(p) if !self.pos.is_empty() && !self.neg.is_empty() => {
                let n_pos = (p * idx.len() as f64) as usize;
                let (pos, neg) = idx.split_at_mut(n_pos);
                pos.iter_mut().for_each(|k| *k = self.pos[rng.random_range(0..self.pos.len())]);
                neg.iter_mut().for_each(|k| *k = self.neg[rng.random_range(0..self.neg.len())]);
            }
            _ => self.buf.sample(rng, idx),
        }
    }
    pub fn save(&self, ck: &mut Checkpoint, name: &str) {
        self.buf.save(ck, name);
    }
    pub fn load(&mut self, ck: &Checkpoint, name: &str) -> Result<(), LearnError> {
        self.buf.load(ck, name)?;
        // The violation indices follow from the costs.
        (self.pos, self.neg) = (0..self.buf.len()).partition(|&k| self.buf.cost(k) > 0.0);
        Ok(())
    }
}

/// `σ(z)`.
#[inline]
pub fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// `max(σ(z1), σ(z2))` of `critics` at one `(obs, unit_act)`, in the memory of
/// [`SafetyCritic::workspace`].
pub fn risk_of(
    critics: &[Critic],
    ws: &mut Workspace<f32>,
    x: &mut [f32],
    obs: &[f32],
    unit_act: &[f32],
) -> Result<f32, LearnError> {
    let d = obs.len();
    x[..d].copy_from_slice(obs);
    x[d..].copy_from_slice(unit_act);
    let mut r = f32::NEG_INFINITY;
    for c in critics {
        r = r.max(sigmoid(c.net.forward(ws, x)?[0]));
    }
    Ok(r)
}

/// Twin sigmoid critics `Q_risk`, their targets and Adams, and minibatch memory.
pub struct SafetyCritic {
    pub cfg: RiskConfig,
    pub critics: Vec<Critic>,
    obs_dim: usize,
    act_dim: usize,
    /// Gradient steps taken (offline and online).
    pub updates: u64,
    ws1: Workspace<f32>,
    x1: Vec<f32>,
    idx: Vec<usize>,
    obs: Vec<f32>,
    act: Vec<f32>,
    next: Vec<f32>,
    a_next: Vec<f32>,
    x: Vec<f32>,
    x_next: Vec<f32>,
    y: Vec<f32>,
    /// Mean `max(Q1, Q2)` and loss `MSE(Q1, y) + MSE(Q2, y)` of the last update.
    pub mean_risk: f64,
    pub loss: f64,
}

impl SafetyCritic {
    /// Validates `cfg` and initializes the twins from `seed`.
    pub fn new(cfg: RiskConfig, obs_dim: usize, act_dim: usize, seed: u64) -> Result<Self, LearnError> {
        cfg.validate()?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x0051_5A1E);
        let b = cfg.batch_size;
        let critics = (0..2)
            .map(|_| Critic::new(obs_dim, act_dim, &cfg.hidden, cfg.learning_rate, b, &mut rng))
            .collect::<Result<Vec<_>, _>>()?;
        let x_w = obs_dim + act_dim;
        Ok(SafetyCritic {
            ws1: critics[0].net.workspace(1),
            x1: vec![0.0; x_w],
            idx: vec![0; b],
            obs: vec![0.0; b * obs_dim],
            act: vec![0.0; b * act_dim],
            next: vec![0.0; b * obs_dim],
            a_next: vec![0.0; b * act_dim],
            x: vec![0.0; b * x_w],
            x_next: vec![0.0; b * x_w],
            y: vec![0.0; b],
            critics,
            cfg,
            obs_dim,
            act_dim,
            updates: 0,
            mean_risk: f64::NAN,
            loss: f64::NAN,
        })
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// `risk(s, a) = max(Q1, Q2)(s, a)` for one observation and `[-1, 1]` action.
    pub fn risk(&mut self, obs: &[f32], unit_act: &[f32]) -> Result<f32, LearnError> {
        risk_of(&self.critics, &mut self.ws1, &mut self.x1, obs, unit_act)
    }
    /// A one-row workspace for [`risk_of`] (evaluation, which has the critic shared).
    pub fn workspace(&self) -> (Workspace<f32>, Vec<f32>) {
        (self.critics[0].net.workspace(1), vec![0.0; self.obs_dim + self.act_dim])
    }
    /// Whether `risk(s, a) > eps_risk` (Recovery RL's switch; `experiment.py:555`).
    pub fn unsafe_action(&mut self, obs: &[f32], unit_act: &[f32]) -> Result<bool, LearnError> {
        Ok(self.risk(obs, unit_act)? as f64 > self.cfg.eps_risk)
    }

    /// `risk` and `∂risk/∂a` at the rows `x_pi = [s, a]` (at most `batch_size`): into `risk` (one per
    /// row) and `d_act` (`act_dim` per row), through the twin that is larger on each row.
    pub fn risk_and_action_grad(
        &mut self,
        x_pi: &[f32],
        risk: &mut [f32],
        d_act: &mut [f32],
    ) -> Result<(), LearnError> {
        let (d, a) = (self.obs_dim, self.act_dim);
        for c in &mut self.critics {
            c.q_and_input_grad(x_pi)?;
        }
        let (c0, c1) = (&self.critics[0], &self.critics[1]);
        for (j, r) in risk.iter_mut().enumerate() {
            let k = if c1.q_pi[j] > c0.q_pi[j] { c1 } else { c0 };
            let q = sigmoid(k.q_pi[j]);
            *r = q;
            let ds = q * (1.0 - q);
            let row = &k.dq_dx[j * (d + a) + d..(j + 1) * (d + a)];
            d_act[j * a..(j + 1) * a].iter_mut().zip(row).for_each(|(g, &dz)| *g = ds * dz);
        }
        Ok(())
    }

    /// One gradient step on a batch of `buf`; `next_action(s', a', rng)` writes `a' ~ π(s')` (rows of
    /// `[-1, 1]` actions) for the target. Returns the batch's rows drawn (its indices) for a caller
    /// that trains on the same batch (the recovery policy).
    pub fn update<R, F>(&mut self, buf: &RiskBuffer, rng: &mut R, next_action: &mut F) -> Result<&[usize], LearnError>
    where
        R: Rng + ?Sized,
        F: FnMut(&[f32], &mut [f32], &mut R) -> Result<(), LearnError> + ?Sized,
    {
        let (d, a, b) = (self.obs_dim, self.act_dim, self.cfg.batch_size);
        buf.sample(rng, self.cfg.pos_fraction, &mut self.idx);
        buf.buf.gather(&self.idx, &mut self.obs, &mut self.act, &mut self.next);
        next_action(&self.next, &mut self.a_next, rng)?;
        critic_input(&self.next, &self.a_next, d, a, &mut self.x_next);
        critic_input(&self.obs, &self.act, d, a, &mut self.x);
        for c in &mut self.critics {
            c.target_q(&self.x_next)?;
        }
        let g = self.cfg.gamma_risk as f32;
        for j in 0..b {
            let k = self.idx[j];
            let (c, term) = (buf.buf.cost(k).min(1.0), buf.buf.flags(k).terminated);
            let q_next = sigmoid(self.critics[0].q_next[j]).max(sigmoid(self.critics[1].q_next[j]));
            self.y[j] = c + (1.0 - c) * if term { 0.0 } else { g * q_next };
        }
        let (y, mut loss) = (&self.y, 0.0);
        let mut max_q = vec![f32::NEG_INFINITY; b];
        for c in &mut self.critics {
            c.update_by(&self.x, |z, dz| {
                let mut l = 0.0f64;
                for (j, (g, &zj)) in dz.iter_mut().zip(z).enumerate() {
                    let q = sigmoid(zj);
                    max_q[j] = max_q[j].max(q);
                    let diff = q - y[j];
                    l += (diff as f64).powi(2);
                    *g = 2.0 * diff * q * (1.0 - q) / b as f32;
                }
                l / b as f64
            })?;
            loss += c.loss;
        }
        for c in &mut self.critics {
            c.polyak(self.cfg.tau);
        }
        self.updates += 1;
        self.loss = loss;
        self.mean_risk = max_q.iter().map(|&q| q as f64).sum::<f64>() / b as f64;
        Ok(&self.idx)
    }

    /// `steps` gradient steps on `buf` (offline pre-training); returns the last loss (NaN for 0 steps).
    pub fn pretrain<R, F>(
        &mut self,
        buf: &RiskBuffer,
        steps: u64,
        rng: &mut R,
        next_action: &mut F,
    ) -> Result<f64, LearnError>
    where
        R: Rng + ?Sized,
        F: FnMut(&[f32], &mut [f32], &mut R) -> Result<(), LearnError> + ?Sized,
    {
        if buf.is_empty() && steps > 0 {
            return Err(LearnError::Config("risk.offline_data: the dataset holds no transitions".into()));
        }
        for _ in 0..steps {
            self.update(buf, rng, next_action)?;
        }
        Ok(if steps == 0 { f64::NAN } else { self.loss })
    }

    /// The states of the last [`SafetyCritic::update`]'s batch (the recovery policy trains on them).
    pub fn batch_obs(&self) -> &[f32] {
        &self.obs
    }

    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        for (j, c) in self.critics.iter().enumerate() {
            c.save(ck, &format!("risk{j}"));
        }
        ck.put_json("risk_state", &self.updates)
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        for (j, c) in self.critics.iter_mut().enumerate() {
            c.load(ck, &format!("risk{j}"))?;
        }
        self.updates = ck.json("risk_state")?;
        Ok(())
    }
    pub fn nonfinite(&self) -> Option<&'static str> {
        crate::runner::nonfinite(self.critics.iter().map(|c| ("safety critic parameters", &c.net.params[..])))
    }
    /// Floating-point work of one [`SafetyCritic::update`] (both twins' steps and target passes;
    /// the caller's `a' ~ π(s')` pass is its own).
    pub fn update_flops(&self) -> f64 {
        let b = self.cfg.batch_size;
        self.critics.iter().map(|c| c.net.train_flops(b) + c.net.forward_flops(b)).sum()
    }
    /// Floating-point work of [`SafetyCritic::risk_and_action_grad`] on `rows` rows (each twin's
    /// forward pass and its input-gradient pass, counted as a second forward).
    pub fn action_grad_flops(&self, rows: usize) -> f64 {
        self.critics.iter().map(|c| 2.0 * c.net.forward_flops(rows)).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use trustrl_env::offline::Transitions;

    /// A 1-D toy: `s ∈ [0, 1]`, stepping right (`a > 0`) from `s > 0.8` violates.
    fn toy() -> Dataset {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        let mut t = Transitions::new(1, 1);
        for _ in 0..2000 {
            let s: f32 = rng.random_range(0.0..1.0);
            let a: f32 = rng.random_range(-1.0..1.0);
            let c = (s > 0.8 && a > 0.0) as u8 as f32;
            t.push(&[s], &[a], c, &[(s + 0.1 * a).clamp(0.0, 1.0)], c > 0.0);
        }
        Dataset::new("toy", "uniform", 1, t).unwrap()
    }

    #[test]
    fn learns_the_violation_probability_and_is_deterministic() {
        let data = toy();
        let scale = ActionScale { low: vec![-1.0], high: vec![1.0] };
        let buf = RiskBuffer::from_dataset(&data, &scale, 0).unwrap();
        assert_eq!(buf.violations(), data.meta.violations);
        let cfg =
            RiskConfig { hidden: vec![32, 32], batch_size: 64, tau: 0.005, learning_rate: 3e-3, ..Default::default() };
        let train = || {
            let mut q = SafetyCritic::new(cfg.clone(), 1, 1, 3).unwrap();
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(4);
            let mut actor = |_: &[f32], out: &mut [f32], r: &mut rand_pcg::Pcg64Mcg| {
                out.iter_mut().for_each(|a| *a = r.random_range(-1.0..1.0));
                Ok(())
            };
            q.pretrain(&buf, 4000, &mut rng, &mut actor).unwrap();
            q
        };
        let mut q = train();
        let into_wall = q.risk(&[0.95], &[0.9]).unwrap();
        let away = q.risk(&[0.1], &[-0.9]).unwrap();
        assert!(into_wall > 0.7 && away < 0.05, "risk into the wall {into_wall}, far away {away}");
        assert!(q.unsafe_action(&[0.95], &[0.9]).unwrap() && !q.unsafe_action(&[0.1], &[-0.9]).unwrap());
        assert_eq!(train().critics[0].net.params, q.critics[0].net.params, "same seed, same critic");
    }

    #[test]
    fn pos_fraction_batches_hold_that_share_of_violations() {
        let data = toy();
        let scale = ActionScale { low: vec![-1.0], high: vec![1.0] };
        let buf = RiskBuffer::from_dataset(&data, &scale, 0).unwrap();
        let mut idx = vec![0; 100];
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
        buf.sample(&mut rng, Some(0.3), &mut idx);
        assert_eq!(idx.iter().filter(|&&k| buf.buf.cost(k) > 0.0).count(), 30);
    }

    #[test]
    fn bad_values_name_their_key() {
        for (cfg, key) in [
            (RiskConfig { gamma_risk: 1.5, ..Default::default() }, "risk.gamma_risk"),
            (RiskConfig { eps_risk: -0.1, ..Default::default() }, "risk.eps_risk"),
            (RiskConfig { tau: 0.0, ..Default::default() }, "risk.tau"),
            (RiskConfig { pos_fraction: Some(1.0), ..Default::default() }, "risk.pos_fraction"),
            (RiskConfig { batch_size: 0, ..Default::default() }, "risk.batch_size"),
            (RiskConfig { hidden: vec![0], ..Default::default() }, "risk.hidden"),
        ] {
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        let e = RiskConfig::default().load_dataset("recovery_rl", "SafeNavigation-v0", 2, 2).unwrap_err().to_string();
        assert!(e.contains("risk.offline_data") && e.contains("trustrl dataset"), "{e}");
    }
}
