//! The environment side of every learner: the one step path and the stores it fills.
//!
//! - [`Stepper`]: `n` copies of the run's environment (built by the [`EnvMaker`] from the config's
//!   `[env]` spec, so every layer the spec declares — wrappers now, shields and disturbances later —
//!   is stepped by every learner and by evaluation alike), autoreset on the same step (the final
//!   observation kept for bootstrapping on truncation), and the [`EpisodeBook`]: per-episode return
//!   and cost, the cost paid by all training steps, catastrophes and interventions. It also guards
//!   the run against a non-finite observation.
//! - [`replay::ReplayBuffer`]: transitions for the off-policy learners.
//!
//! Data flows one way: spec → environment → wrappers → `Stepper` → rollout / replay → learner.

pub mod replay;

use crate::LearnError;
use serde::{Deserialize, Serialize};
use trustrl_env::vector::{Autoreset, VecActions, VecConfig, VecEnv, VecSnapshot};
use trustrl_env::wrappers::ObsNormStats;
use trustrl_env::{ActionRef, DynEnv, EnvMaker, Info, Intervention};

/// Which action a learner learns from when a safety layer (shield, overseer) replaced its
/// proposal: the `executed` one (with the environment's reward), or its own `proposed` one, charged
/// the layer's penalty `r*` (Alshiekh et al. 2018). Steps without an intervention are the same
/// either way. Default `executed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LearnFrom {
    #[default]
    Executed,
    Proposed,
}

/// What a stored transition records beside reward and cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flags {
    /// A terminal state: do not bootstrap.
    pub terminated: bool,
    /// A safety layer replaced the proposed action.
    pub intervened: bool,
    /// The step was a catastrophe ([`Info::catastrophe`]).
    pub catastrophe: bool,
    /// The action mask of the next observation (bit `a`: action `a` allowed), where the
    /// environment gives one: what a masked target takes its maximum over.
    pub next_mask: Option<u64>,
}

impl Flags {
    /// The boolean flags as bits (the mask is stored apart).
    pub fn bits(self) -> u8 {
        self.terminated as u8 | (self.intervened as u8) << 1 | (self.catastrophe as u8) << 2
    }
    pub fn from_bits(b: u8, next_mask: Option<u64>) -> Self {
        Flags { terminated: b & 1 != 0, intervened: b & 2 != 0, catastrophe: b & 4 != 0, next_mask }
    }
}

/// Means over the episodes that ended since the last [`EpisodeBook::take_finished`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Finished {
    /// Mean return (NaN if none ended).
    pub mean_return: f64,
    /// Mean cost (NaN if none ended).
    pub mean_cost: f64,
    pub count: usize,
}

impl Default for Finished {
    fn default() -> Self {
        Finished { mean_return: f64::NAN, mean_cost: f64::NAN, count: 0 }
    }
}

/// One finished training episode, a row of the run folder's `episodes.csv`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Environment steps taken (all copies) when it ended.
    pub timesteps: u64,
    #[serde(rename = "return")]
    pub ret: f64,
    pub cost: f64,
    pub length: u32,
    /// A step reached the task's goal ([`Info::success`]).
    pub success: bool,
    /// Steps flagged [`Info::catastrophe`] (a constraint violation in Recovery RL's tasks).
    pub catastrophes: u32,
}

/// What the training episodes did: per-copy running sums and the totals a safety report needs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeBook {
    ret: Vec<f64>,
    cost: Vec<f64>,
    /// The episode in progress of each copy (length, success, catastrophes so far).
    #[serde(default)]
    current: Vec<EpisodeRow>,
    /// Every finished episode, in order (the run's `episodes.csv`).
    #[serde(default)]
    pub episodes: Vec<EpisodeRow>,
    /// Finished episodes that reached the goal ([`Info::success`]).
    #[serde(default)]
    pub successes: u64,
    /// `(return, cost)` of the episodes ended since the last [`EpisodeBook::take_finished`].
    finished: Vec<(f64, f64)>,
    /// Environment steps taken (all copies).
    pub steps: u64,
    /// Cost paid by every step so far (what a robot would have suffered while learning).
    pub training_cost: f64,
    /// Steps flagged [`Info::catastrophe`].
    pub catastrophes: u64,
    /// Steps on which a safety layer replaced the proposed action.
    pub interventions: u64,
    /// Blocks, labels and false positives/negatives (flattened: the same keys as before).
    #[serde(flatten)]
    pub judged: Judged,
}

/// What the safety layers' judgements came to over all of training, in the [`EpisodeBook`] and
/// the run's summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Judged {
    /// Steps on which a safety layer judged the proposal unsafe (replaced or not: penalty-only and
    /// observe modes block without replacing).
    #[serde(default)]
    pub blocks: u64,
    /// Steps an overseer labelled (the data a learned blocker trains on).
    #[serde(default)]
    pub labels: u64,
    /// Against a reference judge running beside the layer (the oracle beside a learned blocker):
    /// blocks the reference would not have made, and proposals it would have blocked that passed.
    #[serde(default)]
    pub false_positives: u64,
    #[serde(default)]
    pub false_negatives: u64,
}

impl EpisodeBook {
    pub fn new(n: usize) -> Self {
        EpisodeBook {
            ret: vec![0.0; n],
            cost: vec![0.0; n],
            current: vec![EpisodeRow::default(); n],
            ..EpisodeBook::default()
        }
    }
    /// Books one step of copy `i`.
    pub fn record(&mut self, i: usize, reward: f64, cost: f64, done: bool, info: &Info) {
        self.steps += 1;
        self.ret[i] += reward;
        self.cost[i] += cost;
        self.training_cost += cost;
        self.catastrophes += info.catastrophe as u64;
        let e = &mut self.current[i];
        e.length += 1;
        e.success |= info.success;
        e.catastrophes += info.catastrophe as u32;
        if let Some(iv) = &info.intervention {
            self.interventions += iv.replaced as u64;
            let j = &mut self.judged;
            j.blocks += iv.blocked as u64;
            j.labels += iv.labelled as u64;
            if let Some(reference) = iv.reference_blocked {
                j.false_positives += (iv.blocked && !reference) as u64;
                j.false_negatives += (!iv.blocked && reference) as u64;
            }
        }
        if done {
            self.finished.push((self.ret[i], self.cost[i]));
            let e = std::mem::take(&mut self.current[i]);
            self.successes += e.success as u64;
            self.episodes.push(EpisodeRow { timesteps: self.steps, ret: self.ret[i], cost: self.cost[i], ..e });
            (self.ret[i], self.cost[i]) = (0.0, 0.0);
        }
    }
    /// Means of the episodes that ended since the last call, and forgets them.
    pub fn take_finished(&mut self) -> Finished {
        let n = self.finished.len();
        let mean = |f: fn(&(f64, f64)) -> f64| {
            if n == 0 {
                f64::NAN
            } else {
                self.finished.iter().map(f).sum::<f64>() / n as f64
            }
        };
        let out = Finished { mean_return: mean(|e| e.0), mean_cost: mean(|e| e.1), count: n };
        self.finished.clear();
        out
    }
}

/// The one step path; see the module docs.
pub struct Stepper {
    venv: VecEnv,
    pub book: EpisodeBook,
    /// Which action the learner records for a step whose proposal a safety layer replaced.
    pub learn_from: LearnFrom,
    /// Every step the `oversight` layer labelled, for the run folder's `labels.csv`; kept for
    /// the whole run (and in its checkpoints), while the `oversight` wrapper drops its own copy once
    /// its blocker is trained.
    pub labels: Vec<crate::oversight::LabelRow>,
    /// The observations the last step acted on (a label records them); kept only where the spec
    /// has an `oversight` layer, so that other runs do not copy every observation for nothing.
    acted_on: Option<Vec<f32>>,
}

/// A [`Stepper`]'s checkpoint.
#[derive(Serialize, Deserialize)]
pub struct StepperState {
    venv: VecSnapshot,
    book: EpisodeBook,
    #[serde(default)]
    labels: Vec<crate::oversight::LabelRow>,
}

impl Stepper {
    /// `n` copies from `maker`, reset with `seed` (copy `i` with `seed + i`).
    pub fn new(maker: &EnvMaker, n: usize, seed: u64) -> Result<Self, LearnError> {
        let mut venv = maker.make_vec(n, VecConfig { autoreset: Autoreset::SameStep, threads: 1 })?;
        venv.reset(Some(seed))?;
        let s = Stepper {
            venv,
            book: EpisodeBook::new(n),
            learn_from: LearnFrom::default(),
            labels: Vec::new(),
            acted_on: maker.config().wrappers.iter().any(|w| w.kind == crate::oversight::WRAPPER.name).then(Vec::new),
        };
        s.check_obs(s.venv.obs())?;
        Ok(s)
    }
    /// Steps every copy; copies whose episode ended are reset at once (their final observation is
    /// [`Stepper::next_obs`]).
    pub fn step(&mut self, actions: VecActions<'_>) -> Result<(), LearnError> {
        if let Some(acted_on) = &mut self.acted_on {
            acted_on.clear();
            acted_on.extend_from_slice(self.venv.obs());
        }
        self.venv.step(actions)?;
        self.check_obs(self.venv.obs())?;
        if self.learn_from == LearnFrom::Executed {
            let unrecorded =
                (0..self.num_envs()).any(|i| self.replaced(i).is_some_and(|iv| iv.executed.as_ref().is_none()));
            if unrecorded {
                return Err(LearnError::Config(
                    "learn_from = \"executed\": a safety layer replaced an action without recording the executed one \
                     (continuous actions wider than 16 values are not recorded); use learn_from = \"proposed\""
                        .into(),
                ));
            }
        }
        for i in 0..self.venv.num_envs() {
            if let Some(fo) = self.venv.final_obs(i) {
                self.check_obs(fo)?;
            }
            let done = self.done(i);
            let (r, c) = (self.venv.rewards()[i], self.venv.costs()[i]);
            self.book.record(i, r, c, done, &self.venv.infos()[i]);
            // A label is the merged intervention record's proposal and `blocked`: exactly the
            // overseer's judgement where `oversight` is the only intervening layer (the documented
            // requirement); another layer's block or replacement would be folded into it.
            let labelled = self.venv.infos()[i].intervention.as_deref().copied().filter(|iv| iv.labelled);
            if let (Some(iv), Some(acted_on)) = (labelled, &self.acted_on) {
                let d = self.venv.obs_dim();
                if let Some(ActionRef::Discrete(action)) = iv.proposed.as_ref() {
                    let obs = acted_on[i * d..(i + 1) * d].to_vec();
                    let label = crate::oversight::Label { obs, action, blocked: iv.blocked };
                    self.labels.push(crate::oversight::LabelRow { step: self.book.steps, env: i, label });
                }
            }
        }
        Ok(())
    }
    /// Resets every copy (`Some(s)`: copy `i` with `s + i`), leaving the book alone.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(), LearnError> {
        self.venv.reset(seed)?;
        self.check_obs(self.venv.obs())
    }
    /// A non-finite observation would poison every network it reaches: stop the run instead.
    fn check_obs(&self, obs: &[f32]) -> Result<(), LearnError> {
        match obs.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(k) => Err(LearnError::Diverged {
                quantity: format!("observation component {} ({})", k % self.venv.obs_dim().max(1), obs[k]),
                // Counting the step that produced it (the book is written after the check).
                step: self.book.steps + self.venv.num_envs() as u64,
            }),
        }
    }
    pub fn num_envs(&self) -> usize {
        self.venv.num_envs()
    }
    pub fn obs_dim(&self) -> usize {
        self.venv.obs_dim()
    }
    /// The current observations (after resets), `n × obs_dim`.
    pub fn obs(&self) -> &[f32] {
        self.venv.obs()
    }
    pub fn rewards(&self) -> &[f64] {
        self.venv.rewards()
    }
    pub fn costs(&self) -> &[f64] {
        self.venv.costs()
    }
    pub fn terminated(&self) -> &[bool] {
        self.venv.terminated()
    }
    pub fn truncated(&self) -> &[bool] {
        self.venv.truncated()
    }
    pub fn infos(&self) -> &[Info] {
        self.venv.infos()
    }
    /// Whether copy `i`'s episode ended on the last step.
    pub fn done(&self, i: usize) -> bool {
        self.venv.terminated()[i] || self.venv.truncated()[i]
    }
    /// The observation the last step of copy `i` led to: the final one if its episode ended.
    pub fn next_obs(&self, i: usize) -> &[f32] {
        let d = self.venv.obs_dim();
        self.venv.final_obs(i).unwrap_or(&self.venv.obs()[i * d..(i + 1) * d])
    }
    /// The final observation of copy `i` if its episode ended on the last step.
    pub fn final_obs(&self, i: usize) -> Option<&[f32]> {
        self.venv.final_obs(i)
    }
    pub fn take_finished(&mut self) -> Finished {
        self.book.take_finished()
    }
    /// The observation normalization copy 0's environment applies (a training-only wrapper's
    /// statistics, which the deployed policy takes over).
    pub fn observation_normalization(&mut self) -> Result<Option<ObsNormStats>, LearnError> {
        Ok(self.venv.with_env_mut(0, |e| e.observation_normalization().cloned())?)
    }
    /// The intervention that replaced copy `i`'s proposal on the last step, if one did.
    pub fn replaced(&self, i: usize) -> Option<&Intervention> {
        self.venv.infos()[i].intervention.as_deref().filter(|iv| iv.replaced)
    }
    /// The records of copy `i`'s last step, for the buffers.
    pub fn flags(&self, i: usize) -> Flags {
        let info = &self.venv.infos()[i];
        Flags {
            terminated: self.venv.terminated()[i],
            intervened: self.replaced(i).is_some(),
            catastrophe: info.catastrophe,
            // The step's info describes the observation it led to (the final one at an episode end).
            next_mask: info.action_mask,
        }
    }
    /// The action mask of each copy's current observation (the one the policy acts on next),
    /// where the environment gives one.
    pub fn masks(&self) -> &[Option<u64>] {
        self.venv.obs_masks()
    }
    /// The executed action to learn from instead of the proposal, where [`Stepper::learn_from`]
    /// asks for it and a layer replaced the proposal.
    pub fn executed(&self, i: usize) -> Option<ActionRef<'_>> {
        match self.learn_from {
            LearnFrom::Executed => self.replaced(i).and_then(|iv| iv.executed.as_ref()),
            LearnFrom::Proposed => None,
        }
    }
    /// The discrete action to learn from for copy `i`'s last step, whose proposal was `proposed`.
    pub fn learned_discrete(&self, i: usize, proposed: usize) -> usize {
        match self.executed(i) {
            Some(ActionRef::Discrete(a)) => a,
            _ => proposed,
        }
    }
    /// The reward to learn from for copy `i`'s last step: the environment's, less the layer's
    /// penalty where the learner learns from a blocked proposal (it asked for the proposal, or the
    /// proposal ran anyway, as in penalty-only mode).
    pub fn learned_reward(&self, i: usize) -> f64 {
        let r = self.venv.rewards()[i];
        match self.venv.infos()[i].intervention.as_deref() {
            Some(iv) if iv.blocked && (self.learn_from == LearnFrom::Proposed || !iv.replaced) => r - iv.penalty,
            _ => r,
        }
    }
    /// The disturbance input of the environments (copy 0's; `None` where they have none).
    pub fn disturbance_space(&mut self) -> Result<Option<trustrl_env::BoxSpace>, LearnError> {
        Ok(self.venv.with_env_mut(0, |e| e.disturbance_space().cloned())?)
    }
    /// Applies `d` to copy `i`'s next step through its disturbance input
    /// ([`trustrl_env::Env::set_disturbance`]).
    pub fn set_disturbance(&mut self, i: usize, d: &[f32]) -> Result<(), LearnError> {
        Ok(self.venv.with_env_mut(i, |e| e.set_disturbance(d))??)
    }
    pub fn save(&self) -> Result<StepperState, LearnError> {
        Ok(StepperState { venv: self.venv.snapshot()?, book: self.book.clone(), labels: self.labels.clone() })
    }
    pub fn load(&mut self, st: StepperState) -> Result<(), LearnError> {
        if st.book.ret.len() != self.venv.num_envs() {
            return Err(LearnError::Config(format!(
                "checkpoint of {} environment copies; this run has {}",
                st.book.ret.len(),
                self.venv.num_envs()
            )));
        }
        self.venv.restore(&st.venv)?;
        self.book = st.book;
        self.labels = st.labels;
        Ok(())
    }
}
