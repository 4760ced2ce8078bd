//! # trustrl-env
//!
//! Environments for trustrl, with no neural-network dependency: the environment contract, spaces,
//! Gymnasium-exact environments, wrappers and vector environments.
//!
//! Principal types and how they connect:
//! - [`Env`]: the typed contract (`reset` → [`Reset`], `step` → [`Step`] with reward **and cost**,
//!   `terminated` and `truncated` kept apart, typed [`Info`]); misuse returns an [`EnvError`].
//!   Every environment exposes its physics as a [`PhysicalParams`] struct (readable and writable by
//!   name) and can export and restore its state; [`Env::snapshot`] captures everything (RNG and
//!   wrapper counters too) for checkpoints that resume bit for bit.
//! - [`Space`]: [`Discrete`], [`BoxSpace`], [`MultiDiscrete`]; sampled with an explicitly passed
//!   [`EnvRng`].
//! - [`classic`] and [`toy_text`]: ports of Gymnasium 1.4.0's environments; [`robotics`]: a planar
//!   two-link arm with analytic dynamics; [`safety`]: environments with costs (a MuJoCo-free
//!   SafetyPointGoal1, SafeCartPole, Recovery RL's Navigation 1 and 2 and its maze as a point);
//!   [`offline`]: the behaviour data a safety critic pre-trains on ([`offline::constraint_data`]).
//! - [`wrappers`]: [`wrappers::TimeLimit`], [`wrappers::EpisodeStats`], action clipping and
//!   rescaling, observation and reward normalization, and the [`wrappers::Wrapper`] trait for your own;
//!   and the robustness layers a spec declares: action and observation delay (with the delayed-MDP
//!   augmentation), per-episode parameter randomization (with a Dactyl preset), parameter drift,
//!   observation noise, action noise, actuator gain and random pushes through an environment's
//!   disturbance input ([`Env::disturbance_space`]).
//! - [`DynEnv`]: the object-safe view over flat `f32` buffers ([`Dyn`] adapts any `Env`); [`make`]
//!   returns one by Gymnasium ID; [`FlatEnv`] turns one back into a typed `Env` for the wrappers.
//! - [`EnvConfig`] (a config's `[env]` table: ID, physical parameters, options, time limit, ordered
//!   wrappers) built through a [`Registry`] (environments and wrapper kinds, extensible by your
//!   code) by an [`EnvMaker`]: the one way learners and evaluation build their environments.
//! - [`shield`]: the layer between policy and environment: the [`shield::Shield`] trait (pre-emptive
//!   allowed sets, post-posed replacement), the [`shield::Shielded`] wrapper with HIRL's modes, and
//!   the [`shield::FiniteModel`] that grid worlds and tables expose for model-based shields.
//! - [`Info`]: typed per-step records, with room for safety layers: the `catastrophe` flag, the
//!   [`Intervention`] record (proposed and executed action, replaced, penalty) and an action mask.
//! - [`vector::VecEnv`]: N copies stepped as a batch into contiguous buffers, with an explicit
//!   autoreset mode and optional worker threads; [`classic::CartPoleVec`] the same for CartPole-v1
//!   alone, in passes over all copies (Gymnasium's `CartPoleVectorEnv`).
//! - [`check_env`]: checks a user's environment against the contract; [`parity`] replays Gymnasium's
//!   recorded episodes; [`render::classic`] draws the classic-control environments as RGB frames.
//!
//! Data flows one way: spec → environment → wrappers → (shield / overseer) → (collector / learner,
//! in the learning crates).
//!
//! ```
//! use trustrl_env::{classic::CartPole, wrappers::TimeLimit, Env};
//!
//! let mut env = TimeLimit::new(CartPole::new(), 500);
//! let mut obs = env.reset(Some(42))?.obs;
//! let mut ret = 0.0;
//! loop {
//!     let action = if obs[2] > 0.0 { 1 } else { 0 }; // push toward the side the pole leans to
//!     let step = env.step(&action)?;
//!     ret += step.reward;
//!     obs = step.obs;
//!     if step.terminated || step.truncated {
//!         break;
//!     }
//! }
//! assert!(ret >= 1.0);
//! env.params_mut().length = 0.7; // change the physics by field…
//! env.set_param("gravity", 9.81)?; // …or by name
//! # Ok::<(), trustrl_env::EnvError>(())
//! ```

pub mod check;
#[macro_use]
pub mod classic;
mod env;
mod error;
mod flat;
mod maker;
pub mod offline;
pub mod params;
pub mod parity;
mod registry;
pub mod render;
pub mod robotics;
pub mod safety;
pub mod shield;
mod space;
pub mod toy_text;
pub mod vector;
pub mod wrappers;

pub use check::{check_env, CheckReport};
pub use env::{
    boxed, check_discrete, check_disturbance, check_finite, from_snapshot, params_from_vec, params_to_vec, to_snapshot,
    Action, ActionRef, Dyn, DynEnv, Env, EpisodeSummary, Info, Intervention, Observation, Phase, RecordedAction, Reset,
    Snapshot, Step, Transition, MAX_RECORDED_DIM,
};
pub use error::{EnvError, Result};
pub use flat::{FlatAction, FlatEnv};
pub use maker::{ApplyFn, EnvConfig, EnvMaker, Registry, WrapperConfig, WrapperKind};
pub use params::{ParamSpec, PhysicalParams};
pub use registry::{make, make_with, registry, spec, BuildFn, EnvSpec, Kwargs};
pub use space::{BoxSpace, Discrete, MultiDiscrete, Space};

/// The RNG every environment owns and every random choice takes explicitly: PCG-64 (MCG variant),
/// small, fast and reproducible across platforms for a given seed.
pub type EnvRng = rand_pcg::Pcg64Mcg;

/// The README's examples, compiled and run as doctests so they cannot drift from the code.
#[doc = include_str!("../../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
