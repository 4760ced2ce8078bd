//! The shield seam: a layer between the policy and the environment that may restrict or replace
//! the policy's actions, declared in the environment spec like any wrapper.
//!
//! - [`Shield`]: the extension point (every method has a no-op default; `()` is the shield that
//!   allows everything). A shield judges a proposed action ([`Shield::check`], the *post-posed*
//!   form of Alshiekh et al., AAAI 2018, arXiv 1708.08611) and may list the allowed discrete
//!   actions of the current state ([`Shield::allowed`], the *pre-emptive* form). It sees the
//!   environment behind it (state, finite model, a clone to simulate on) and the observation.
//! - [`Shielded`]: the wrapper that applies a shield in one of four [`Mode`]s (HIRL's wrapper modes,
//!   Saunders et al. 2017, arXiv 1707.05173) and writes the [`crate::Intervention`] record of every
//!   step; with [`Mode::Prune`] it also narrows [`crate::Info::action_mask`], so that masked
//!   learners never propose a removed action.
//! - [`FiniteModel`]: the exact finite model an environment may expose
//!   ([`crate::Env::finite_model`]), for the safety-game and probabilistic shields.
//! - The shields: [`RuleShield`] (`rule_shield`: a named per-environment predicate),
//!   [`GameShield`] (`game_shield`: Alshiekh et al.'s safety game of an automaton and the finite
//!   model), [`ProbabilisticShield`] (`probabilistic_shield`: Jansen et al., CONCUR 2020), and
//!   [`LookaheadShield`] (`lookahead_shield`: a backup controller simulated on a clone); `()` as
//!   `noop_shield`.
//!
//! Every shield kind is a wrapper kind (`kind = "…_shield"`, and `oversight` in the learning
//! crate); the options every kind shares (`mode`, `penalty`) are split off by [`split_common`]
//! before the kind parses its own with unknown keys rejected.

mod finite;
mod game;
mod lookahead;
mod probabilistic;
mod rule;

pub use finite::FiniteModel;
pub use game::{AutomatonSpec, Edge, GameShield};
pub use lookahead::{
    backup, Backup, BackupSpec, LookaheadShield, LookaheadStats, Neutral, BACKUPS, MAX_HORIZON, MAX_PROJECT,
};
pub use probabilistic::{ProbabilisticShield, Threshold};
pub use rule::{Judge, Rule, RuleShield, CARTPOLE_BOUND, RULES, WALL_MARGIN};

use crate::maker::WrapperConfig;
use crate::{ActionRef, DynEnv, EnvError, FlatAction, Info, Intervention, RecordedAction, Result, Snapshot, Space};
use crate::{Transition, WrapperKind};
use serde::{Deserialize, Serialize};

/// A shield's judgement of a proposed action.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Verdict {
    /// `Some(safe)`: the proposal is unsafe; `safe` is what to execute instead.
    pub replacement: Option<FlatAction>,
    /// What a reference judge beside the shield decided (the oracle beside a learned blocker).
    pub reference_blocked: Option<bool>,
    /// The judgement is a label for a learned blocker.
    pub labelled: bool,
}

impl Verdict {
    /// Allow the proposal.
    pub fn allow() -> Self {
        Verdict::default()
    }
    /// Block the proposal and execute `safe` instead.
    pub fn block(safe: FlatAction) -> Self {
        Verdict { replacement: Some(safe), ..Verdict::default() }
    }
    pub fn blocked(&self) -> bool {
        self.replacement.is_some()
    }
}

/// A safety layer between policy and environment; see the module docs. `env` is the environment
/// behind the shield (its state, model and clones are the shield's to read) and `obs` its current
/// observation, i.e. the one the policy acted on.
pub trait Shield: Send {
    /// Called after every reset, before the policy acts (an automaton returns to its initial state).
    fn reset(&mut self, env: &dyn DynEnv, obs: &[f32]) -> Result<()> {
        let _ = (env, obs);
        Ok(())
    }
    /// The pre-emptive form: the discrete actions allowed now (bit `a` set: `a` allowed); `None`
    /// allows all. [`Mode::Prune`] asks each action's [`Shield::check`] where this returns `None`.
    fn allowed(&mut self, env: &dyn DynEnv, obs: &[f32]) -> Result<Option<u64>> {
        let _ = (env, obs);
        Ok(None)
    }
    /// The post-posed form: judge `proposed`.
    fn check(&mut self, env: &dyn DynEnv, obs: &[f32], proposed: ActionRef<'_>) -> Result<Verdict> {
        let _ = (env, obs, proposed);
        Ok(Verdict::allow())
    }
    /// Called after every executed step with the action that ran and what it led to (an automaton
    /// reads the new state's labels).
    fn stepped(&mut self, env: &dyn DynEnv, executed: ActionRef<'_>, obs: &[f32], step: &Transition) -> Result<()> {
        let _ = (env, executed, obs, step);
        Ok(())
    }
    /// A complete copy (for [`DynEnv::clone_box`] of the shielded environment).
    fn clone_shield(&self) -> Box<dyn Shield>;
    /// The shield's own state (automaton state, counters, learned weights), for checkpoints that
    /// resume bit for bit. A stateless shield keeps the default.
    fn snapshot(&self) -> Result<Snapshot> {
        crate::to_snapshot(&())
    }
    fn restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        let () = crate::from_snapshot(snapshot)?;
        Ok(())
    }
}

/// The shield that allows everything (what the no-op benchmark measures).
impl Shield for () {
    fn clone_shield(&self) -> Box<dyn Shield> {
        Box::new(())
    }
}

/// What [`Shielded`] does with a judgement (HIRL's wrapper modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Post-posed: execute the shield's safe action instead of a blocked proposal.
    #[default]
    Replace,
    /// Pre-emptive: remove the disallowed discrete actions from the action mask, so a masked
    /// learner never proposes them; a disallowed proposal that comes anyway is replaced.
    Prune,
    /// Execute the proposal anyway and charge the penalty where it was blocked (HIRL's ablation:
    /// catastrophes still happen).
    PenaltyOnly,
    /// Execute the proposal; the judgement is only recorded (oversight that collects labels).
    Observe,
}

/// The options every shield kind takes.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Common {
    /// `replace` (default), `prune`, `penalty_only` or `observe`.
    #[serde(default)]
    pub mode: Mode,
    /// The penalty `r*` (≥ 0) recorded for a blocked proposal (Alshiekh et al.'s `-n`); default 0.
    #[serde(default)]
    pub penalty: f64,
}

/// Splits the shared keys (`mode`, `penalty`) off a shield kind's entry; the rest is the kind's own.
pub fn split_common(w: &WrapperConfig) -> Result<(Common, WrapperConfig)> {
    let mut rest = w.clone();
    let mut common = serde_json::Map::new();
    for key in ["mode", "penalty"] {
        if let Some(v) = rest.options.remove(key) {
            common.insert(key.into(), v);
        }
    }
    let c: Common = WrapperConfig { kind: w.kind.clone(), options: common }.parse()?;
    if !(c.penalty >= 0.0 && c.penalty.is_finite()) {
        return Err(EnvError::InvalidConfig(format!("penalty must be finite and >= 0, got {}", c.penalty)));
    }
    Ok((c, rest))
}

/// Applies `shield` to `env` per `common`; what a shield kind's apply function returns.
pub fn apply(common: Common, env: Box<dyn DynEnv>, shield: Box<dyn Shield>) -> Result<Box<dyn DynEnv>> {
    Ok(Box::new(Shielded::new(env, shield, common)?))
}

/// The wrapper that applies a [`Shield`]; see the module docs.
pub struct Shielded {
    env: Box<dyn DynEnv>,
    shield: Box<dyn Shield>,
    common: Common,
    /// The inner environment's current observation (what the shield judges against).
    obs: Vec<f32>,
    /// Number of discrete actions (`None` for other spaces).
    n_actions: Option<usize>,
    /// The current mask in [`Mode::Prune`] (the environment's own narrowed by the shield).
    mask: Option<u64>,
    /// Whether the shield narrowed [`Shielded::mask`] (it leaves the environment's own where it
    /// would allow nothing, and then still judges each proposal).
    pruned: bool,
    /// Draws [`DynEnv::step_random_into`]'s proposals; reseeded by `reset(Some(seed))`.
    rng: crate::EnvRng,
}

impl Shielded {
    pub fn new(env: Box<dyn DynEnv>, shield: Box<dyn Shield>, common: Common) -> Result<Self> {
        let n_actions = match env.action_space() {
            Space::Discrete(d) => Some(d.n),
            _ => None,
        };
        if common.mode == Mode::Prune && n_actions.is_none_or(|n| n > 64) {
            return Err(EnvError::InvalidConfig(format!(
                "mode = \"prune\" needs a discrete action space of at most 64 actions, got {}; \
                 use mode = \"replace\" (a continuous shield projects the proposal)",
                env.action_space()
            )));
        }
        let obs = vec![0.0; env.observation_space().flat_dim()];
        Ok(Shielded {
            env,
            shield,
            common,
            obs,
            n_actions,
            mask: None,
            pruned: false,
            rng: rand::SeedableRng::seed_from_u64(0),
        })
    }

    /// The pruned mask of the current state: the shield's allowed set, or each action's check;
    /// sets [`Shielded::pruned`].
    fn prune(&mut self, env_mask: Option<u64>) -> Result<Option<u64>> {
        let n = self.n_actions.unwrap_or(0);
        let all = if n == 64 { u64::MAX } else { (1u64 << n) - 1 };
        let allowed = match self.shield.allowed(self.env.as_ref(), &self.obs)? {
            Some(m) => m,
            None => {
                let mut m = 0;
                for a in 0..n {
                    if !self.shield.check(self.env.as_ref(), &self.obs, ActionRef::Discrete(a))?.blocked() {
                        m |= 1 << a;
                    }
                }
                m
            }
        };
        let m = allowed & env_mask.unwrap_or(all) & all;
        // A state with no allowed action leaves the environment's own mask (the shield cannot
        // stop what follows; its `check` still replaces proposals).
        self.pruned = m != 0;
        Ok(Some(if m == 0 { env_mask.unwrap_or(all) } else { m }))
    }

    fn after_observation(&mut self, info: &mut Info) -> Result<()> {
        if self.common.mode == Mode::Prune {
            self.mask = self.prune(info.action_mask)?;
            info.action_mask = self.mask;
        }
        Ok(())
    }
}

impl Clone for Shielded {
    fn clone(&self) -> Self {
        Shielded {
            env: self.env.clone_box(),
            shield: self.shield.clone_shield(),
            common: self.common,
            obs: self.obs.clone(),
            n_actions: self.n_actions,
            mask: self.mask,
            pruned: self.pruned,
            rng: self.rng.clone(),
        }
    }
}

/// The recorded form of an action (`None` where it is too wide to record).
fn record(a: ActionRef<'_>) -> RecordedAction {
    RecordedAction::of(a).unwrap_or_default()
}

impl DynEnv for Shielded {
    fn observation_space(&self) -> &Space {
        self.env.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.env.action_space()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<Info> {
        if let Some(s) = seed {
            self.rng = rand::SeedableRng::seed_from_u64(s ^ 0x5_41E1D);
        }
        let mut info = self.env.reset_into(seed, &mut self.obs)?;
        self.shield.reset(self.env.as_ref(), &self.obs)?;
        self.after_observation(&mut info)?;
        obs.copy_from_slice(&self.obs);
        Ok(info)
    }
    fn step_into(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<Transition> {
        let pruned_away = match (action, self.mask) {
            (ActionRef::Discrete(a), Some(m)) if self.common.mode == Mode::Prune => a >= 64 || m & (1 << a) == 0,
            _ => false,
        };
        // A proposal inside a mask the shield narrowed was judged when the mask was made: judging
        // it again would double the cost of a simulating shield (lookahead) for nothing.
        let mut verdict = if self.common.mode == Mode::Prune && self.pruned && !pruned_away {
            Verdict::allow()
        } else {
            self.shield.check(self.env.as_ref(), &self.obs, action)?
        };
        if pruned_away && verdict.replacement.is_none() {
            // The learner ignored the mask: execute the lowest allowed action.
            let m = self.mask.unwrap_or(1);
            verdict.replacement = Some(FlatAction::Discrete(m.trailing_zeros() as usize));
        }
        let blocked = verdict.blocked();
        let acts = matches!(self.common.mode, Mode::Replace | Mode::Prune);
        let executed = match (&verdict.replacement, acts) {
            (Some(safe), true) => safe.as_action_ref(),
            _ => action,
        };
        let mut t = self.env.step_into(executed, &mut self.obs)?;
        self.shield.stepped(self.env.as_ref(), executed, &self.obs, &t)?;
        let replaced = acts && blocked && executed != action;
        let mut record = Intervention {
            proposed: record(action),
            executed: record(executed),
            replaced,
            blocked,
            penalty: if blocked && self.common.mode != Mode::Observe { self.common.penalty } else { 0.0 },
            reference_blocked: verdict.reference_blocked,
            labelled: verdict.labelled,
        };
        if let Some(inner) = t.info.intervention {
            // A layer closer to the environment intervened too: it executed what it executed.
            record.executed = inner.executed;
            record.replaced |= inner.replaced;
            record.blocked |= inner.blocked;
            record.penalty += inner.penalty;
            record.reference_blocked = record.reference_blocked.or(inner.reference_blocked);
            record.labelled |= inner.labelled;
        }
        t.info.intervention = Some(Box::new(record));
        self.after_observation(&mut t.info)?;
        obs.copy_from_slice(&self.obs);
        Ok(t)
    }
    fn step_random_into(&mut self, obs: &mut [f32]) -> Result<Transition> {
        // A random proposal goes through the shield like any other.
        let action = <FlatAction as crate::Action>::sample(self.env.action_space(), &mut self.rng);
        self.step_into(action.as_action_ref(), obs)
    }
    fn param_specs(&self) -> &'static [crate::ParamSpec] {
        self.env.param_specs()
    }
    fn param(&self, name: &str) -> Result<f64> {
        self.env.param(name)
    }
    fn set_param(&mut self, name: &str, value: f64) -> Result<()> {
        self.env.set_param(name, value)
    }
    fn state(&self) -> Vec<f64> {
        self.env.state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        self.env.set_state(state)?;
        if !self.env.observe_into(&mut self.obs) {
            return Err(EnvError::InvalidState("set_state left the environment without an observation".into()));
        }
        // The mask belongs to the state: the old one would judge the next proposal wrongly. (The
        // environment's own mask of the new state is not known without a step.)
        if self.common.mode == Mode::Prune {
            self.mask = self.prune(None)?;
        }
        Ok(())
    }
    fn observe_into(&self, obs: &mut [f32]) -> bool {
        self.env.observe_into(obs)
    }
    fn max_episode_steps(&self) -> Option<u32> {
        self.env.max_episode_steps()
    }
    fn observation_normalization(&self) -> Option<&crate::wrappers::ObsNormStats> {
        self.env.observation_normalization()
    }
    fn finite_model(&self) -> Option<FiniteModel> {
        self.env.finite_model()
    }
    fn model_state(&self) -> Option<usize> {
        self.env.model_state()
    }
    fn disturbance_space(&self) -> Option<&crate::BoxSpace> {
        self.env.disturbance_space()
    }
    fn set_disturbance(&mut self, d: &[f32]) -> Result<()> {
        self.env.set_disturbance(d)
    }
    fn clone_box(&self) -> Box<dyn DynEnv> {
        Box::new(self.clone())
    }
    fn snapshot(&self) -> Result<Snapshot> {
        crate::to_snapshot(&(
            self.env.snapshot()?,
            self.shield.snapshot()?,
            &self.obs,
            (self.mask, self.pruned),
            &self.rng,
        ))
    }
    fn restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        type Parts = (Snapshot, Snapshot, Vec<f32>, (Option<u64>, bool), crate::EnvRng);
        let (inner, shield, obs, (mask, pruned), rng): Parts = crate::from_snapshot(snapshot)?;
        // Checked before anything is restored, so that a refused snapshot leaves the wrapper as it was.
        if obs.len() != self.obs.len() {
            return Err(EnvError::Snapshot(format!("shield snapshot of {} observation values", obs.len())));
        }
        self.env.restore(&inner)?;
        self.shield.restore(&shield)?;
        (self.obs, self.mask, self.pruned, self.rng) = (obs, mask, pruned, rng);
        Ok(())
    }
}

/// Options of `noop_shield` (none besides the shared ones).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NoOptions {}

fn noop_shield(w: &WrapperConfig, env: Box<dyn DynEnv>) -> Result<Box<dyn DynEnv>> {
    let (common, rest) = split_common(w)?;
    let NoOptions {} = rest.parse()?;
    apply(common, env, Box::new(()))
}

// Helpers the shield kinds share.

/// The discrete action `action` is, or an [`EnvError::InvalidAction`] saying that `kind` judges
/// discrete actions only.
pub fn discrete(action: ActionRef<'_>, kind: &str) -> Result<usize> {
    match action {
        ActionRef::Discrete(a) => Ok(a),
        other => Err(EnvError::InvalidAction(format!("{kind} judges discrete actions, got {other:?}"))),
    }
}

/// The bit set of all of `n ≤ 64` actions (`n > 64` gives all 64 bits).
pub fn all_actions(n: usize) -> u64 {
    if n >= 64 {
        u64::MAX
    } else {
        (1u64 << n) - 1
    }
}

/// The entry of `table` whose name (`name_of`) is `name`, or an [`EnvError::InvalidConfig`] that
/// names the config key `key` and lists the known names.
pub fn lookup<'a, T>(table: &'a [T], name: &str, key: &str, name_of: fn(&T) -> &str) -> Result<&'a T> {
    table.iter().find(|t| name_of(t) == name).ok_or_else(|| {
        let known = table.iter().map(name_of).collect::<Vec<_>>().join(", ");
        EnvError::InvalidConfig(format!("{key}: unknown {key} `{name}`; known: {known}"))
    })
}

/// `env`'s finite model, checked for a model-based shield `kind`: at most 64 actions (allowed sets
/// are bit masks) and a discrete action space of the model's actions. Returns the model and its
/// number of actions.
pub(crate) fn discrete_model(env: &dyn DynEnv, kind: &str) -> Result<(FiniteModel, usize)> {
    let model = env.finite_model().ok_or_else(|| {
        EnvError::InvalidConfig(format!(
            "{kind} needs an environment with a finite model (Env::finite_model; e.g. SlipperyLava-v0, \
             FiniteMdp-v0, BombGrid-v0)"
        ))
    })?;
    let na = model.n_actions;
    if na > 64 {
        return Err(EnvError::InvalidConfig(format!(
            "{kind}: model.n_actions: at most 64 actions (the allowed set is a bit mask), the model has {na}"
        )));
    }
    match env.action_space() {
        Space::Discrete(d) if d.n == na => Ok((model, na)),
        other => Err(EnvError::InvalidConfig(format!(
            "{kind}: model.n_actions: the model has {na} actions, the action space is {other}"
        ))),
    }
}

/// `env`'s current model state, checked to lie in `0..n_states`; an [`EnvError::InvalidState`]
/// naming `kind` otherwise.
pub(crate) fn model_state(env: &dyn DynEnv, n_states: usize, kind: &str) -> Result<usize> {
    match env.model_state() {
        Some(s) if s < n_states => Ok(s),
        Some(s) => {
            Err(EnvError::InvalidState(format!("{kind}: model state {s} outside the model's {n_states} states")))
        }
        None => Err(EnvError::InvalidState(format!("{kind}: the environment reports no model state"))),
    }
}

/// The shield kinds of this crate, for [`crate::Registry::builtin`].
pub(crate) static SHIELD_KINDS: &[WrapperKind] = &[
    WrapperKind {
        name: "noop_shield",
        description: "a shield that allows everything (measures the seam's cost); mode (replace), penalty (0)",
        apply: noop_shield,
        training_only: false,
    },
    WrapperKind {
        name: "game_shield",
        description: "Alshiekh et al.'s safety-game shield from an automaton over the finite model's labels; \
                  spec (a TOML/JSON file) or automaton (inline); mode (replace), penalty (0)",
        apply: game::game_shield,
        training_only: false,
    },
    WrapperKind {
        name: "probabilistic_shield",
        description:
            "Jansen et al.'s probabilistic shield on the finite model: avoid (label, required), lambda or delta \
                  (exactly one), horizon (time limit, else 10), conditional (false), mode (replace), penalty (0)",
        apply: probabilistic::probabilistic_shield,
        training_only: false,
    },
    WrapperKind {
        name: "rule_shield",
        description:
            "a built-in per-environment rule (safe_navigation_walls, slippery_lava_adjacent, cartpole_center); \
                  rule (required), mode (replace), penalty (0)",
        apply: rule::rule_shield,
        training_only: false,
    },
    WrapperKind {
        name: "lookahead_shield",
        description:
            "allow a proposal if a backup controller then keeps a clone free of catastrophes for `horizon` steps, \
                  else execute the backup's action; backup (required: neutral, pointgoal_brake_turn), horizon (20), \
                  mode (replace), penalty (0)",
        apply: lookahead::lookahead_shield,
        training_only: false,
    },
];
