//! The environment contract ([`Env`]) and its dynamically typed twin ([`DynEnv`]).
//!
//! `Env` is typed: each environment names its observation and action types (`[f32; 4]` and `usize` for
//! CartPole), so stepping a concrete environment costs no allocation and no dispatch. `DynEnv` is the
//! object-safe view over flat `f32` buffers that the registry ([`crate::make`]), vector environments
//! and the CLI use; [`Dyn`] adapts any `Env + Clone` to it (`Box::new(Dyn(env))`, or [`boxed`]).
//!
//! Contract (Gymnasium 1.x, typed):
//! - `reset(seed)` starts an episode; `Some(seed)` reseeds the environment's own RNG, `None` continues it.
//! - `step(action)` returns observation, reward, **cost** (0 where the environment defines none),
//!   `terminated` (a terminal state of the MDP: do not bootstrap) and `truncated` (cut short, e.g. by a
//!   time limit: bootstrap from the observation), and a typed [`Info`].
//! - Misuse is a typed [`EnvError`]: step before reset, step after the episode ended, an action outside
//!   the space. Continuous actions out of bounds are clipped where Gymnasium clips them.

use crate::{BoxSpace, EnvError, EnvRng, PhysicalParams, Result, Space};
use std::fmt::Debug;

/// Summary of a finished episode, attached by [`crate::wrappers::EpisodeStats`].
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct EpisodeSummary {
    /// Undiscounted sum of rewards.
    pub ret: f64,
    /// Undiscounted sum of costs.
    pub cost: f64,
    /// Number of steps.
    pub length: u32,
}

/// Typed per-step information (Gymnasium's `info` dict, without string keys).
///
/// Fields are `None` where an environment or wrapper does not provide them. The records most steps
/// lack (the episode summary, the intervention) are boxed: every step moves an `Info` through the
/// environment, its wrappers and a vector's buffers, and with them inline (232 bytes) CartPole's
/// vector step ran at half its speed (issue 16; 56 bytes now). Allocation happens only on the steps
/// that carry one, which are rare (episode ends) or already costly (a shield's judgement).
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub struct Info {
    /// Probability of the sampled transition (toy-text environments).
    pub prob: Option<f64>,
    /// Bit `i` set ⇔ action `i` changes the state or is legal (Taxi's `action_mask`).
    pub action_mask: Option<u64>,
    /// Set on the step that ends an episode, by the episode-statistics wrapper.
    pub episode: Option<Box<EpisodeSummary>>,
    /// An event a safety layer must prevent (a crash, a fall, touching a wall), distinct from the
    /// per-step cost that a budget averages: a cost limit tolerates some cost, a catastrophe is
    /// never acceptable. Set by the environment (or a layer that detects one).
    pub catastrophe: bool,
    /// The task's goal was reached on this step (Recovery RL's navigation and maze tasks: within
    /// the success radius of the goal). A learner's records count an episode with such a step as
    /// a success; environments without a goal leave it false.
    pub success: bool,
    /// What a safety layer between the policy and the environment (a shield, an overseer) did with
    /// this step's action; `None` where no such layer is present.
    pub intervention: Option<Box<Intervention>>,
}

/// Largest continuous action dimension an [`Intervention`] records in full (actions are kept
/// inline so that the record is `Copy`; [`Info`] holds it boxed, so its size does not weigh on
/// steps without one).
pub const MAX_RECORDED_DIM: usize = 16;

/// An action as a safety layer records it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RecordedAction {
    #[default]
    None,
    Discrete(usize),
    /// The first `len` values of `values`.
    Continuous {
        len: u8,
        values: [f32; MAX_RECORDED_DIM],
    },
}

impl RecordedAction {
    /// Records `action`; `None` for continuous actions wider than [`MAX_RECORDED_DIM`] and for
    /// multi-discrete ones.
    pub fn of(action: ActionRef<'_>) -> Option<Self> {
        match action {
            ActionRef::Discrete(a) => Some(RecordedAction::Discrete(a)),
            ActionRef::Continuous(a) if a.len() <= MAX_RECORDED_DIM => {
                let mut values = [0.0; MAX_RECORDED_DIM];
                values[..a.len()].copy_from_slice(a);
                Some(RecordedAction::Continuous { len: a.len() as u8, values })
            }
            _ => None,
        }
    }
    /// The recorded action as an [`ActionRef`] (`None` for [`RecordedAction::None`]).
    pub fn as_ref(&self) -> Option<ActionRef<'_>> {
        match self {
            RecordedAction::None => None,
            RecordedAction::Discrete(a) => Some(ActionRef::Discrete(*a)),
            RecordedAction::Continuous { len, values } => Some(ActionRef::Continuous(&values[..*len as usize])),
        }
    }
}

/// The record a safety layer leaves on a step (Alshiekh et al. 2018's shield; Saunders et al.
/// 2017's blocker): the action the policy proposed, the one the environment executed, whether the
/// layer judged the proposal unsafe (`blocked`) and replaced it, and the penalty `r*` charged for a
/// blocked proposal. Learners choose to learn from the executed or the proposed action.
///
/// `blocked` and `replaced` differ in the modes that do not act on a judgement: penalty-only
/// (blocked, penalised, executed anyway) and observe (blocked is a label, nothing else happens).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Intervention {
    pub proposed: RecordedAction,
    pub executed: RecordedAction,
    /// The executed action is not the proposed one.
    pub replaced: bool,
    /// The layer judged the proposal unsafe.
    pub blocked: bool,
    /// Penalty (≥ 0) for the blocked proposal; subtracted from the reward by learners that learn
    /// from the proposal.
    pub penalty: f64,
    /// What a reference judge running beside the layer decided (the oracle beside a learned
    /// blocker), for counting false positives and negatives; `None` where none runs.
    pub reference_blocked: Option<bool>,
    /// The judgement is a label for a learned blocker (an overseer looked at this step).
    pub labelled: bool,
}

/// What `reset` returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Reset<O> {
    pub obs: O,
    pub info: Info,
}

/// What `step` returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<O> {
    pub obs: O,
    pub reward: f64,
    /// Safety cost of this step; 0 where the environment defines none.
    pub cost: f64,
    /// The MDP reached a terminal state: the value of `obs` is 0, do not bootstrap.
    pub terminated: bool,
    /// The episode was cut short (time limit): bootstrap from `obs`.
    pub truncated: bool,
    pub info: Info,
}

impl<O> Step<O> {
    /// `terminated || truncated`.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

impl<O: Observation> Step<O> {
    /// Writes the observation into `obs` and returns the rest.
    #[inline]
    pub fn into_flat(self, obs: &mut [f32]) -> Transition {
        self.obs.write_flat(obs);
        Transition {
            reward: self.reward,
            cost: self.cost,
            terminated: self.terminated,
            truncated: self.truncated,
            info: self.info,
        }
    }
}

/// An observation type: it can be written into a flat `f32` buffer.
pub trait Observation: Clone + Debug + Send + 'static {
    /// Writes the observation into `out` (`out.len()` is the space's flat dimension).
    fn write_flat(&self, out: &mut [f32]);
}

impl<const N: usize> Observation for [f32; N] {
    fn write_flat(&self, out: &mut [f32]) {
        out.copy_from_slice(self);
    }
}

/// Discrete observations are written as their index.
impl Observation for usize {
    fn write_flat(&self, out: &mut [f32]) {
        out[0] = *self as f32;
    }
}

/// A borrowed action of any kind, as dynamically typed code passes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionRef<'a> {
    Discrete(usize),
    /// Continuous actions are `f32`, the dtype of Gymnasium's `Box` action spaces.
    Continuous(&'a [f32]),
    MultiDiscrete(&'a [usize]),
}

/// An action type: it can be decoded from an [`ActionRef`] and sampled from a space.
pub trait Action: Clone + Debug + Send + 'static {
    /// Decodes and checks the shape; bounds are the environment's business (it clips or rejects).
    fn from_ref(action: ActionRef<'_>) -> Result<Self>;
    /// A random action from `space`.
    fn sample(space: &Space, rng: &mut EnvRng) -> Self;
}

impl Action for usize {
    fn from_ref(action: ActionRef<'_>) -> Result<Self> {
        match action {
            ActionRef::Discrete(a) => Ok(a),
            other => Err(EnvError::InvalidAction(format!("expected a discrete action, got {other:?}"))),
        }
    }
    fn sample(space: &Space, rng: &mut EnvRng) -> Self {
        match space {
            Space::Discrete(d) => d.sample(rng),
            _ => 0,
        }
    }
}

impl<const N: usize> Action for [f32; N] {
    fn from_ref(action: ActionRef<'_>) -> Result<Self> {
        match action {
            ActionRef::Continuous(a) => a
                .try_into()
                .map_err(|_| EnvError::InvalidAction(format!("expected {N} continuous values, got {}", a.len()))),
            other => Err(EnvError::InvalidAction(format!("expected a continuous action, got {other:?}"))),
        }
    }
    fn sample(space: &Space, rng: &mut EnvRng) -> Self {
        let mut a = [0.0; N];
        if let Space::Box(b) = space {
            b.sample_into(rng, &mut a);
        }
        a
    }
}

/// Checks a discrete action against `n` actions.
pub fn check_discrete(a: usize, n: usize) -> Result<()> {
    if a < n {
        Ok(())
    } else {
        Err(EnvError::InvalidAction(format!("discrete action {a} is not in Discrete({n})")))
    }
}

/// Checks that every component of a continuous action is finite (NaN/inf cannot be clipped sensibly).
pub fn check_finite(a: &[f32]) -> Result<()> {
    match a.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(EnvError::InvalidAction(format!("continuous action component {i} is {}", a[i]))),
    }
}

/// Checks a disturbance against its space (length, finite, within the bounds) and widens it to
/// `f64`: what every environment's [`Env::set_disturbance`] does before storing it.
pub fn check_disturbance<const N: usize>(space: &BoxSpace, d: &[f32]) -> Result<[f64; N]> {
    if d.len() != N {
        return Err(EnvError::InvalidDisturbance(format!("expected {N} components, got {}", d.len())));
    }
    let mut out = [0.0; N];
    for (i, (&v, o)) in d.iter().zip(&mut out).enumerate() {
        if !v.is_finite() || v < space.low[i] || v > space.high[i] {
            return Err(EnvError::InvalidDisturbance(format!(
                "component {i} is {v}, outside [{}, {}]",
                space.low[i], space.high[i]
            )));
        }
        *o = v as f64;
    }
    Ok(out)
}

/// The typed environment contract. See the module docs.
pub trait Env: Send {
    type Obs: Observation;
    type Act: Action;
    /// The physical-parameter struct, readable and writable by field and by name.
    type Params: PhysicalParams;

    fn observation_space(&self) -> &Space;
    fn action_space(&self) -> &Space;
    /// Starts an episode. `Some(seed)` reseeds the environment's RNG (same seed → same episode).
    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<Self::Obs>>;
    /// Advances one step.
    fn step(&mut self, action: &Self::Act) -> Result<Step<Self::Obs>>;

    fn params(&self) -> &Self::Params;
    /// Changed parameters take effect from the next step (or reset, for toy-text tables).
    fn params_mut(&mut self) -> &mut Self::Params;
    /// Re-derives whatever depends on the parameters (toy-text tables, spaces); call it after changing
    /// fields of [`Env::params_mut`] directly. [`Env::set_param`] calls it for you. No-op by default.
    fn params_changed(&mut self) {}
    /// The physical parameters' descriptions (by default those of [`Env::params`]).
    fn param_specs(&self) -> &'static [crate::ParamSpec] {
        self.params().specs()
    }
    /// Reads a physical parameter by name.
    fn param(&self, name: &str) -> Result<f64> {
        let p = self.params();
        p.get(name).ok_or_else(|| p.unknown(name))
    }
    /// Sets a physical parameter by name, with range checks, and re-derives what depends on it.
    fn set_param(&mut self, name: &str, value: f64) -> Result<()> {
        self.params_mut().set(name, value)?;
        self.params_changed();
        Ok(())
    }

    /// The full physical state (Gymnasium's `env.unwrapped.state`; the state index for toy text).
    fn state(&self) -> Vec<f64>;
    /// Restores a state exported by [`Env::state`] and makes the episode steppable from it (the step
    /// counter of a time limit is left alone). For a complete snapshot including RNG and wrapper
    /// counters, clone the environment.
    fn set_state(&mut self, state: &[f64]) -> Result<()>;
    /// The observation of the current state, without stepping (`None` before the first reset).
    fn observe(&self) -> Option<Self::Obs>;

    /// A random action from the action space, drawn from the environment's own RNG (seeded by
    /// `reset(Some(seed))`), so random rollouts are reproducible from the reset seed.
    fn sample_action(&mut self) -> Self::Act;
    /// Episode length limit that this environment (or a time-limit wrapper) enforces.
    fn max_episode_steps(&self) -> Option<u32> {
        None
    }

    /// The observation normalization this environment (a wrapper in it) applies, if any: what an
    /// exported policy must apply itself once the training-only wrapper is gone.
    fn observation_normalization(&self) -> Option<&crate::wrappers::ObsNormStats> {
        None
    }

    /// An exact finite model of the environment (states, actions, transition probabilities, state
    /// labels), for the shields that compute on one; `None` where the environment has none.
    fn finite_model(&self) -> Option<crate::shield::FiniteModel> {
        None
    }
    /// The current state's index in [`Env::finite_model`] (`None` without a model or before reset).
    fn model_state(&self) -> Option<usize> {
        None
    }

    /// The bounded disturbance input this environment defines, in physical units (CartPole: a
    /// horizontal force on the cart; Pendulum: an external torque; the arm: a force at the
    /// fingertip; PointGoal: a push on the robot); `None` where it has none. Disturbance wrappers,
    /// adversaries (RARL) and falsification drive it through [`Env::set_disturbance`].
    fn disturbance_space(&self) -> Option<&BoxSpace> {
        None
    }
    /// Applies the disturbance `d` (inside [`Env::disturbance_space`], else an error) during the
    /// **next step only**, like an action of a second player: whoever drives it sets it before every
    /// step, so it is no part of snapshots. A zero disturbance leaves the dynamics bit for bit as
    /// without one.
    fn set_disturbance(&mut self, d: &[f32]) -> Result<()> {
        let _ = d;
        Err(EnvError::NoDisturbance)
    }

    /// Everything the environment's future depends on (state, parameters, RNG, episode phase, wrapper
    /// counters), for checkpoints that resume bit for bit; restore it with [`Env::restore`]. Unlike
    /// `Clone` it survives the process. Unsupported unless implemented (every built-in environment and
    /// wrapper does).
    fn snapshot(&self) -> Result<Snapshot> {
        Err(EnvError::Snapshot("this environment does not implement snapshot()".into()))
    }
    /// Restores a [`Env::snapshot`] of an environment of the same type.
    fn restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        let _ = snapshot;
        Err(EnvError::Snapshot("this environment does not implement restore()".into()))
    }
}

/// A serialized environment state (JSON text, which nests inside other JSON as is); see
/// [`Env::snapshot`].
pub type Snapshot = Box<serde_json::value::RawValue>;

/// Serializes `value` into a [`Snapshot`].
pub fn to_snapshot<T: serde::Serialize>(value: &T) -> Result<Snapshot> {
    serde_json::value::to_raw_value(value).map_err(|e| EnvError::Snapshot(e.to_string()))
}

/// Deserializes a [`Snapshot`] made by [`to_snapshot`].
pub fn from_snapshot<T: serde::de::DeserializeOwned>(snapshot: &Snapshot) -> Result<T> {
    serde_json::from_str(snapshot.get()).map_err(|e| EnvError::Snapshot(e.to_string()))
}

/// Implements [`Env::snapshot`] and [`Env::restore`] over the parameters (`self.params`, by name)
/// and the listed serde fields; restore re-derives what depends on the parameters.
macro_rules! snapshot_methods {
    ($($field:ident),+) => {
        fn snapshot(&self) -> $crate::Result<$crate::Snapshot> {
            $crate::to_snapshot(&($crate::params_to_vec(&self.params), $(&self.$field),+))
        }
        fn restore(&mut self, snapshot: &$crate::Snapshot) -> $crate::Result<()> {
            let params: Vec<f64>;
            (params, $(self.$field),+) = $crate::from_snapshot(snapshot)?;
            $crate::params_from_vec(&mut self.params, &params)?;
            $crate::Env::params_changed(self);
            Ok(())
        }
    };
}
pub(crate) use snapshot_methods;

/// Implements [`Env::disturbance_space`] and [`Env::set_disturbance`] over the fields
/// `disturbance_space: BoxSpace` and `disturbance: [f64; N]` (the next step's, which the step takes
/// with `std::mem::take`).
macro_rules! disturbance_methods {
    () => {
        fn disturbance_space(&self) -> Option<&$crate::BoxSpace> {
            Some(&self.disturbance_space)
        }
        fn set_disturbance(&mut self, d: &[f32]) -> $crate::Result<()> {
            self.disturbance = $crate::check_disturbance(&self.disturbance_space, d)?;
            Ok(())
        }
    };
}
pub(crate) use disturbance_methods;

/// A parameter struct's values in [`PhysicalParams::specs`] order (for snapshots).
pub fn params_to_vec<P: PhysicalParams + ?Sized>(p: &P) -> Vec<f64> {
    p.specs().iter().map(|s| p.get(s.name).unwrap_or(f64::NAN)).collect()
}

/// Writes values made by [`params_to_vec`] back, with range checks.
pub fn params_from_vec<P: PhysicalParams + ?Sized>(p: &mut P, values: &[f64]) -> Result<()> {
    let specs = p.specs();
    if specs.len() != values.len() {
        return Err(EnvError::Snapshot(format!("expected {} parameters, got {}", specs.len(), values.len())));
    }
    specs.iter().zip(values).try_for_each(|(s, &v)| p.set(s.name, v))
}

/// Where an episode stands; each environment keeps one to refuse misuse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Phase {
    /// Never reset.
    #[default]
    Fresh,
    Running,
    /// Terminated or truncated; only `reset` is allowed.
    Ended,
}

impl Phase {
    /// Errors unless stepping is allowed.
    #[inline]
    pub fn check_step(self) -> Result<()> {
        match self {
            Phase::Running => Ok(()),
            Phase::Fresh => Err(EnvError::StepBeforeReset),
            Phase::Ended => Err(EnvError::EpisodeEnded),
        }
    }
    /// The phase after a step with these flags.
    #[inline]
    pub fn after(done: bool) -> Phase {
        if done {
            Phase::Ended
        } else {
            Phase::Running
        }
    }
}

/// The step outcome without the observation, as buffer-based code receives it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transition {
    pub reward: f64,
    pub cost: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
}

/// Object-safe view of an environment over flat `f32` observation buffers.
///
/// Implemented by [`Dyn`] for every `Env + Clone + 'static`, and by `Box<dyn DynEnv>`.
pub trait DynEnv: Send {
    fn observation_space(&self) -> &Space;
    fn action_space(&self) -> &Space;
    /// Resets and writes the observation into `obs` (length: the observation space's flat dimension).
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<Info>;
    /// Steps and writes the observation into `obs`.
    fn step_into(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<Transition>;
    /// Steps with an action sampled from the action space with the environment's own RNG.
    fn step_random_into(&mut self, obs: &mut [f32]) -> Result<Transition>;
    fn param_specs(&self) -> &'static [crate::ParamSpec];
    fn param(&self, name: &str) -> Result<f64>;
    fn set_param(&mut self, name: &str, value: f64) -> Result<()>;
    fn state(&self) -> Vec<f64>;
    fn set_state(&mut self, state: &[f64]) -> Result<()>;
    /// Writes the current observation; `false` before the first reset.
    fn observe_into(&self, obs: &mut [f32]) -> bool;
    fn max_episode_steps(&self) -> Option<u32>;
    /// See [`Env::observation_normalization`].
    fn observation_normalization(&self) -> Option<&crate::wrappers::ObsNormStats>;
    /// See [`Env::finite_model`].
    fn finite_model(&self) -> Option<crate::shield::FiniteModel>;
    /// See [`Env::model_state`].
    fn model_state(&self) -> Option<usize>;
    /// See [`Env::disturbance_space`].
    fn disturbance_space(&self) -> Option<&BoxSpace>;
    /// See [`Env::set_disturbance`].
    fn set_disturbance(&mut self, d: &[f32]) -> Result<()>;
    /// A complete copy (state, RNG, wrapper counters): what a look-ahead shield simulates on.
    fn clone_box(&self) -> Box<dyn DynEnv>;
    /// See [`Env::snapshot`].
    fn snapshot(&self) -> Result<Snapshot>;
    /// See [`Env::restore`].
    fn restore(&mut self, snapshot: &Snapshot) -> Result<()>;
}

/// Adapts a typed [`Env`] to the object-safe [`DynEnv`] (a newtype, so that the two traits' methods
/// never compete on one type).
#[derive(Debug, Clone)]
pub struct Dyn<E>(pub E);

/// `Box::new(Dyn(env))`.
pub fn boxed<E: Env + Clone + 'static>(env: E) -> Box<dyn DynEnv> {
    Box::new(Dyn(env))
}

impl<E: Env + Clone + 'static> DynEnv for Dyn<E> {
    fn observation_space(&self) -> &Space {
        self.0.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.0.action_space()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<Info> {
        let r = self.0.reset(seed)?;
        r.obs.write_flat(obs);
        Ok(r.info)
    }
    #[inline]
    fn step_into(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<Transition> {
        let a = E::Act::from_ref(action)?;
        Ok(self.0.step(&a)?.into_flat(obs))
    }
    #[inline]
    fn step_random_into(&mut self, obs: &mut [f32]) -> Result<Transition> {
        let a = self.0.sample_action();
        Ok(self.0.step(&a)?.into_flat(obs))
    }
    fn param_specs(&self) -> &'static [crate::ParamSpec] {
        self.0.param_specs()
    }
    fn param(&self, name: &str) -> Result<f64> {
        self.0.param(name)
    }
    fn set_param(&mut self, name: &str, value: f64) -> Result<()> {
        self.0.set_param(name, value)
    }
    fn state(&self) -> Vec<f64> {
        self.0.state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        self.0.set_state(state)
    }
    fn observe_into(&self, obs: &mut [f32]) -> bool {
        match self.0.observe() {
            Some(o) => {
                o.write_flat(obs);
                true
            }
            None => false,
        }
    }
    fn max_episode_steps(&self) -> Option<u32> {
        self.0.max_episode_steps()
    }
    fn observation_normalization(&self) -> Option<&crate::wrappers::ObsNormStats> {
        self.0.observation_normalization()
    }
    fn finite_model(&self) -> Option<crate::shield::FiniteModel> {
        self.0.finite_model()
    }
    fn model_state(&self) -> Option<usize> {
        self.0.model_state()
    }
    fn disturbance_space(&self) -> Option<&BoxSpace> {
        self.0.disturbance_space()
    }
    fn set_disturbance(&mut self, d: &[f32]) -> Result<()> {
        self.0.set_disturbance(d)
    }
    fn clone_box(&self) -> Box<dyn DynEnv> {
        Box::new(self.clone())
    }
    fn snapshot(&self) -> Result<Snapshot> {
        self.0.snapshot()
    }
    fn restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        self.0.restore(snapshot)
    }
}

impl DynEnv for Box<dyn DynEnv> {
    fn observation_space(&self) -> &Space {
        (**self).observation_space()
    }
    fn action_space(&self) -> &Space {
        (**self).action_space()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<Info> {
        (**self).reset_into(seed, obs)
    }
    fn step_into(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<Transition> {
        (**self).step_into(action, obs)
    }
    fn step_random_into(&mut self, obs: &mut [f32]) -> Result<Transition> {
        (**self).step_random_into(obs)
    }
    fn param_specs(&self) -> &'static [crate::ParamSpec] {
        (**self).param_specs()
    }
    fn param(&self, name: &str) -> Result<f64> {
        (**self).param(name)
    }
    fn set_param(&mut self, name: &str, value: f64) -> Result<()> {
        (**self).set_param(name, value)
    }
    fn state(&self) -> Vec<f64> {
        (**self).state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        (**self).set_state(state)
    }
    fn observe_into(&self, obs: &mut [f32]) -> bool {
        (**self).observe_into(obs)
    }
    fn max_episode_steps(&self) -> Option<u32> {
        (**self).max_episode_steps()
    }
    fn observation_normalization(&self) -> Option<&crate::wrappers::ObsNormStats> {
        (**self).observation_normalization()
    }
    fn finite_model(&self) -> Option<crate::shield::FiniteModel> {
        (**self).finite_model()
    }
    fn model_state(&self) -> Option<usize> {
        (**self).model_state()
    }
    fn disturbance_space(&self) -> Option<&BoxSpace> {
        (**self).disturbance_space()
    }
    fn set_disturbance(&mut self, d: &[f32]) -> Result<()> {
        (**self).set_disturbance(d)
    }
    fn clone_box(&self) -> Box<dyn DynEnv> {
        (**self).clone_box()
    }
    fn snapshot(&self) -> Result<Snapshot> {
        (**self).snapshot()
    }
    fn restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        (**self).restore(snapshot)
    }
}
