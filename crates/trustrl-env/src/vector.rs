//! Vector environments: N copies stepped as a batch into contiguous buffers (Gymnasium's
//! `vector.VectorEnv`), optionally on worker threads.
//!
//! **Autoreset rule** ([`Autoreset`]), explicit as in Gymnasium 1.x:
//! - [`Autoreset::NextStep`] (default, Gymnasium 1.x): the step on which copy `i` ends returns its true
//!   final observation in `obs()`; on the *next* call to `step` copy `i` is reset instead of stepped
//!   (its action is ignored), returning the reset observation with reward 0, cost 0 and both flags
//!   false, and `autoreset()[i]` is true so learners can drop that pseudo-transition.
//! - [`Autoreset::SameStep`]: copy `i` is reset within the step on which it ends; `obs()` holds the
//!   reset observation and [`VecEnv::final_obs`] the final one (bootstrap from it on truncation).
//!
//! Seeds: `reset(Some(s))` seeds copy `i` with `s + i`, as Gymnasium does.
//!
//! **Threads**: with `threads > 1` the copies are split into contiguous chunks; the calling thread
//! steps the first chunk and persistent workers the others. Workers spin briefly for the next command
//! and then park. Each copy is stepped by exactly one thread in a fixed order, so results do not depend
//! on the number of threads (tested). Each thread writes its copies' results straight into the
//! vector's buffers (disjoint rows), so nothing is gathered after a step.
//!
//! Two ways to drive it: [`VecEnv::step`] takes one batch of actions per call (the caller evaluates
//! the policy, e.g. batched on a network); [`VecEnv::rollout`] collects a whole segment with a
//! [`VecPolicy`] evaluated on the stepping threads. A thread hand-off costs a few hundred nanoseconds
//! here, more than stepping a few CartPoles, so for cheap environments only `rollout` gains from
//! threads; `step` gains when each copy's step is expensive.

use crate::{ActionRef, DynEnv, EnvError, EnvRng, EpisodeSummary, Info, Result, Space};
use rand::SeedableRng;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// When a finished copy is reset. See the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Autoreset {
    #[default]
    NextStep,
    SameStep,
}

/// Options of a [`VecEnv`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VecConfig {
    /// Default [`Autoreset::NextStep`].
    pub autoreset: Autoreset,
    /// Threads stepping the copies (the calling thread included), default 1; capped at the number of copies.
    pub threads: usize,
}

impl Default for VecConfig {
    fn default() -> Self {
        VecConfig { autoreset: Autoreset::NextStep, threads: 1 }
    }
}

/// A batch of actions, one per copy.
#[derive(Debug, Clone, Copy)]
pub enum VecActions<'a> {
    /// One index per copy.
    Discrete(&'a [usize]),
    /// `n × act_dim` values, copy-major.
    Continuous(&'a [f32]),
    /// Each copy samples from its action space with its own RNG.
    Random,
}

/// Per-copy output buffers of one chunk.
#[derive(Debug, Clone, Default)]
struct Out {
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    has_final: Vec<bool>,
    autoreset: Vec<bool>,
    rewards: Vec<f64>,
    costs: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    infos: Vec<Info>,
    /// The action mask of each copy's current observation (from its reset after an autoreset).
    obs_masks: Vec<Option<u64>>,
}

impl Out {
    fn new(n: usize, obs_dim: usize) -> Self {
        Out {
            obs: vec![0.0; n * obs_dim],
            final_obs: vec![0.0; n * obs_dim],
            has_final: vec![false; n],
            autoreset: vec![false; n],
            rewards: vec![0.0; n],
            costs: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            infos: vec![Info::default(); n],
            obs_masks: vec![None; n],
        }
    }
    /// Raw pointers to every buffer, from which each stepping thread takes the view of its rows.
    fn raw(&mut self, obs_dim: usize) -> RawOut {
        RawOut {
            obs: self.obs.as_mut_ptr(),
            final_obs: self.final_obs.as_mut_ptr(),
            has_final: self.has_final.as_mut_ptr(),
            autoreset: self.autoreset.as_mut_ptr(),
            rewards: self.rewards.as_mut_ptr(),
            costs: self.costs.as_mut_ptr(),
            terminated: self.terminated.as_mut_ptr(),
            truncated: self.truncated.as_mut_ptr(),
            infos: self.infos.as_mut_ptr(),
            obs_masks: self.obs_masks.as_mut_ptr(),
            obs_dim,
        }
    }
}

/// One chunk's rows of the vector's [`Out`]: each thread writes its copies' results in place, so
/// nothing is gathered after a step (the copies' `Info`s are large; copying them cost more than
/// stepping CartPole).
struct OutView<'a> {
    obs: &'a mut [f32],
    final_obs: &'a mut [f32],
    has_final: &'a mut [bool],
    autoreset: &'a mut [bool],
    rewards: &'a mut [f64],
    costs: &'a mut [f64],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
    infos: &'a mut [Info],
    obs_masks: &'a mut [Option<u64>],
}

/// The buffers of the vector's [`Out`] as raw pointers, handed to the stepping threads for one call.
#[derive(Clone, Copy)]
struct RawOut {
    obs: *mut f32,
    final_obs: *mut f32,
    has_final: *mut bool,
    autoreset: *mut bool,
    rewards: *mut f64,
    costs: *mut f64,
    terminated: *mut bool,
    truncated: *mut bool,
    infos: *mut Info,
    obs_masks: *mut Option<u64>,
    obs_dim: usize,
}

// SAFETY: a `RawOut` is only dereferenced through `RawOut::view` on disjoint row ranges, while
// `VecEnv::run` keeps the `Out` alive, unmoved and untouched until every thread is done (`WaitGuard`).
unsafe impl Send for RawOut {}

impl RawOut {
    /// Rows `at..at + n`.
    ///
    /// # Safety
    /// The rows are within the `Out` this was taken from, no other live view overlaps them, and the
    /// `Out` outlives `'a` without being moved or accessed otherwise.
    unsafe fn view<'a>(&self, at: usize, n: usize) -> OutView<'a> {
        use std::slice::from_raw_parts_mut as rows;
        let d = self.obs_dim;
        OutView {
            obs: rows(self.obs.add(at * d), n * d),
            final_obs: rows(self.final_obs.add(at * d), n * d),
            has_final: rows(self.has_final.add(at), n),
            autoreset: rows(self.autoreset.add(at), n),
            rewards: rows(self.rewards.add(at), n),
            costs: rows(self.costs.add(at), n),
            terminated: rows(self.terminated.add(at), n),
            truncated: rows(self.truncated.add(at), n),
            infos: rows(self.infos.add(at), n),
            obs_masks: rows(self.obs_masks.add(at), n),
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Cmd {
    Reset(Option<u64>),
    StepDiscrete,
    StepContinuous,
    StepRandom,
    Rollout,
}

/// What one copy does on one step.
#[derive(Clone, Copy)]
enum Act<'a> {
    Reset(Option<u64>),
    Do(ActionRef<'a>),
    Random,
}

/// A policy evaluated where the copies are stepped (on the worker threads), so that a whole rollout
/// segment needs one synchronisation instead of one per step. See [`VecEnv::rollout`].
pub trait VecPolicy: Sync {
    /// Writes the action of copy `index` for observation `obs` into `action`; `rng` is that copy's
    /// own policy RNG (seeded by [`VecEnv::reset`]), for stochastic policies.
    fn act(&self, index: usize, obs: &[f32], rng: &mut EnvRng, action: ActionOut<'_>);
}

/// Where a [`VecPolicy`] writes its action.
pub enum ActionOut<'a> {
    Discrete(&'a mut usize),
    Continuous(&'a mut [f32]),
}

/// Samples uniformly from an action space with each copy's policy RNG.
#[derive(Debug, Clone)]
pub struct RandomPolicy(pub Space);

impl VecPolicy for RandomPolicy {
    fn act(&self, _: usize, _: &[f32], rng: &mut EnvRng, action: ActionOut<'_>) {
        match (&self.0, action) {
            (Space::Discrete(d), ActionOut::Discrete(a)) => *a = d.sample(rng),
            (Space::Box(b), ActionOut::Continuous(a)) => b.sample_into(rng, a),
            _ => {}
        }
    }
}

/// Any `Fn(index, obs, rng, action) + Sync` closure is a policy.
impl<F: Fn(usize, &[f32], &mut EnvRng, ActionOut<'_>) + Sync> VecPolicy for F {
    fn act(&self, index: usize, obs: &[f32], rng: &mut EnvRng, action: ActionOut<'_>) {
        self(index, obs, rng, action)
    }
}

/// A rollout segment, **env-major**: entry `(i, t)` (copy `i`, step `t`) is at `i * steps + t`, so each
/// copy's trajectory is contiguous (what GAE walks backwards) and each stepping thread writes one
/// contiguous block of its own, directly, with no copy and no shared cache lines.
///
/// `obs[(i, t)]` is the observation copy `i`'s action `t` was chosen from; `rewards`, `costs`,
/// `terminated`, `truncated` are what that step returned. Under [`Autoreset::NextStep`] the entries
/// with `autoreset[(i, t)]` are resets, not transitions (their action was not used): skip them. After
/// the rollout, [`VecEnv::obs`] holds the observations to bootstrap from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rollout {
    pub steps: usize,
    pub num_envs: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub obs: Vec<f32>,
    /// Filled for a discrete action space.
    pub discrete_actions: Vec<usize>,
    /// Filled for a continuous action space, `act_dim` values per entry.
    pub continuous_actions: Vec<f32>,
    pub rewards: Vec<f64>,
    pub costs: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub autoreset: Vec<bool>,
    /// Episodes finished in this segment (where an [`crate::wrappers::EpisodeStats`] wrapper reports
    /// them), as `(entry index, summary)`, in entry order. Per-step infos are left out to keep
    /// segments compact.
    pub episodes: Vec<(usize, EpisodeSummary)>,
    /// Under [`Autoreset::SameStep`]: final observations of the entries that ended an episode, as
    /// `(entry index, observation)`, in entry order.
    pub final_obs: Vec<(usize, Vec<f32>)>,
}

impl Rollout {
    /// Index of entry `(i, t)`.
    #[inline]
    pub fn index(&self, i: usize, t: usize) -> usize {
        i * self.steps + t
    }

    fn resize(&mut self, steps: usize, n: usize, obs_dim: usize, act_dim: usize, discrete: bool) {
        let m = steps * n;
        self.steps = steps;
        self.num_envs = n;
        self.obs_dim = obs_dim;
        self.act_dim = act_dim;
        self.obs.resize(m * obs_dim, 0.0);
        self.discrete_actions.resize(if discrete { m } else { 0 }, 0);
        self.continuous_actions.resize(if discrete { 0 } else { m * act_dim }, 0.0);
        self.rewards.resize(m, 0.0);
        self.costs.resize(m, 0.0);
        self.terminated.resize(m, false);
        self.truncated.resize(m, false);
        self.autoreset.resize(m, false);
        self.episodes.clear();
        self.final_obs.clear();
    }

    /// Raw pointers to the buffers, for the stepping threads; see [`RawRollout::block`].
    fn raw(&mut self) -> RawRollout {
        RawRollout {
            steps: self.steps,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            obs: self.obs.as_mut_ptr(),
            discrete: (!self.discrete_actions.is_empty()).then_some(self.discrete_actions.as_mut_ptr()),
            continuous: self.continuous_actions.as_mut_ptr(),
            rewards: self.rewards.as_mut_ptr(),
            costs: self.costs.as_mut_ptr(),
            terminated: self.terminated.as_mut_ptr(),
            truncated: self.truncated.as_mut_ptr(),
            autoreset: self.autoreset.as_mut_ptr(),
        }
    }
}

/// A chunk's part of a [`Rollout`]: copies `at..at + c`, all steps.
struct Block<'a> {
    steps: usize,
    obs: &'a mut [f32],
    discrete: Option<&'a mut [usize]>,
    continuous: &'a mut [f32],
    rewards: &'a mut [f64],
    costs: &'a mut [f64],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
    autoreset: &'a mut [bool],
}

/// The buffers of a resized [`Rollout`] as raw pointers, so that each stepping thread can write its
/// own disjoint block.
#[derive(Clone, Copy)]
struct RawRollout {
    steps: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: *mut f32,
    discrete: Option<*mut usize>,
    continuous: *mut f32,
    rewards: *mut f64,
    costs: *mut f64,
    terminated: *mut bool,
    truncated: *mut bool,
    autoreset: *mut bool,
}

// SAFETY: a `RawRollout` is only dereferenced through `block`, whose callers keep blocks disjoint and
// the buffers alive and unmoved until every thread is done (`VecEnv::rollout` waits via `WaitGuard`).
unsafe impl Send for RawRollout {}

impl RawRollout {
    /// The block of copies `at..at + c`.
    ///
    /// # Safety
    /// The rollout must be resized for at least `at + c` copies and outlive the block, and no other
    /// live block or reference may overlap it.
    unsafe fn block<'a>(&self, at: usize, c: usize) -> Block<'a> {
        let (t, d, a) = (self.steps, self.obs_dim, self.act_dim);
        let (e0, m) = (at * t, c * t);
        unsafe {
            Block {
                steps: t,
                obs: std::slice::from_raw_parts_mut(self.obs.add(e0 * d), m * d),
                discrete: self.discrete.map(|p| std::slice::from_raw_parts_mut(p.add(e0), m)),
                continuous: if self.discrete.is_some() {
                    &mut []
                } else {
                    std::slice::from_raw_parts_mut(self.continuous.add(e0 * a), m * a)
                },
                rewards: std::slice::from_raw_parts_mut(self.rewards.add(e0), m),
                costs: std::slice::from_raw_parts_mut(self.costs.add(e0), m),
                terminated: std::slice::from_raw_parts_mut(self.terminated.add(e0), m),
                truncated: std::slice::from_raw_parts_mut(self.truncated.add(e0), m),
                autoreset: std::slice::from_raw_parts_mut(self.autoreset.add(e0), m),
            }
        }
    }
}

/// What a chunk found while rolling out that is not per-entry: `(copy within chunk, t, …)`.
#[derive(Debug, Default)]
struct Extras {
    episodes: Vec<(usize, usize, EpisodeSummary)>,
    final_obs: Vec<(usize, usize, Vec<f32>)>,
}

/// A contiguous range of copies and the per-copy bookkeeping.
#[repr(align(128))]
struct Chunk<E> {
    envs: Vec<E>,
    /// Index of the first copy in the whole vector.
    offset: usize,
    needs_reset: Vec<bool>,
    obs_dim: usize,
    /// Per-copy RNGs of [`VecPolicy`]s.
    policy_rngs: Vec<EnvRng>,
}

/// Seed of a copy's policy RNG, from the copy's environment seed: a stream apart from the env's own.
fn policy_seed(env_seed: u64) -> u64 {
    env_seed ^ 0x9E37_79B9_7F4A_7C15
}

impl<E: DynEnv> Chunk<E> {
    /// Resets or steps copy `j`, writing its outputs into row `j` of `out`.
    #[inline]
    fn step_one(&mut self, j: usize, act: Act<'_>, mode: Autoreset, out: &mut OutView<'_>) -> Result<()> {
        let d = self.obs_dim;
        let idx = self.offset + j;
        let wrap = |e: EnvError| EnvError::InVector { index: idx, error: Box::new(e) };
        let env = &mut self.envs[j];
        let obs = &mut out.obs[j * d..(j + 1) * d];
        out.has_final[j] = false;
        out.autoreset[j] = false;
        let reset = match act {
            Act::Reset(seed) => {
                let seed = seed.map(|s| s.wrapping_add(idx as u64));
                if let Some(s) = seed {
                    self.policy_rngs[j] = EnvRng::seed_from_u64(policy_seed(s));
                }
                out.infos[j] = env.reset_into(seed, obs).map_err(wrap)?;
                out.obs_masks[j] = out.infos[j].action_mask;
                true
            }
            _ if self.needs_reset[j] => {
                out.infos[j] = env.reset_into(None, obs).map_err(wrap)?;
                out.obs_masks[j] = out.infos[j].action_mask;
                out.autoreset[j] = true;
                true
            }
            _ => false,
        };
        if reset {
            self.needs_reset[j] = false;
            out.rewards[j] = 0.0;
            out.costs[j] = 0.0;
            out.terminated[j] = false;
            out.truncated[j] = false;
            return Ok(());
        }
        let t = match act {
            Act::Do(a) => env.step_into(a, obs),
            _ => env.step_random_into(obs),
        }
        .map_err(wrap)?;
        out.rewards[j] = t.reward;
        out.costs[j] = t.cost;
        out.terminated[j] = t.terminated;
        out.truncated[j] = t.truncated;
        out.obs_masks[j] = t.info.action_mask;
        out.infos[j] = t.info;
        if t.terminated || t.truncated {
            match mode {
                Autoreset::NextStep => self.needs_reset[j] = true,
                Autoreset::SameStep => {
                    out.final_obs[j * d..(j + 1) * d].copy_from_slice(obs);
                    out.has_final[j] = true;
                    out.obs_masks[j] = env.reset_into(None, obs).map_err(wrap)?.action_mask;
                }
            }
        }
        Ok(())
    }

    /// Runs `cmd` on every copy of the chunk, writing into `out` (sized for this chunk).
    fn run(
        &mut self,
        cmd: Cmd,
        disc: &[usize],
        cont: &[f32],
        act_dim: usize,
        mode: Autoreset,
        out: &mut OutView<'_>,
    ) -> Result<()> {
        for j in 0..self.envs.len() {
            let act = match cmd {
                Cmd::Reset(seed) => Act::Reset(seed),
                Cmd::StepDiscrete => Act::Do(ActionRef::Discrete(disc[j])),
                Cmd::StepContinuous => Act::Do(ActionRef::Continuous(&cont[j * act_dim..(j + 1) * act_dim])),
                // (`Rollout` is dispatched to `Chunk::rollout` and never reaches here.)
                Cmd::StepRandom | Cmd::Rollout => Act::Random,
            };
            self.step_one(j, act, mode, out)?;
        }
        Ok(())
    }

    /// Collects `b.steps` steps of every copy of the chunk with `policy`, into the chunk's block `b`.
    fn rollout(
        &mut self,
        policy: &dyn VecPolicy,
        mode: Autoreset,
        out: &mut OutView<'_>,
        mut b: Block<'_>,
        x: &mut Extras,
    ) -> Result<()> {
        // The same rules as `step_one`, written straight into the block: this loop is the hot path.
        // Each step writes its observation directly into the next entry (the last into `out.obs`),
        // so no observation is copied.
        let (d, steps) = (self.obs_dim, b.steps);
        let a = if steps == 0 || self.envs.is_empty() { 0 } else { b.continuous.len() / (steps * self.envs.len()) };
        x.episodes.clear();
        x.final_obs.clear();
        if steps == 0 {
            return Ok(());
        }
        for j in 0..self.envs.len() {
            let idx = self.offset + j;
            let wrap = |e: EnvError| EnvError::InVector { index: idx, error: Box::new(e) };
            let env = &mut self.envs[j];
            let rng = &mut self.policy_rngs[j];
            let base = j * steps;
            b.obs[base * d..(base + 1) * d].copy_from_slice(&out.obs[j * d..(j + 1) * d]);
            for t in 0..steps {
                let k = base + t;
                let (head, tail) = b.obs.split_at_mut((k + 1) * d);
                let obs = &head[k * d..];
                let next = if t + 1 < steps { &mut tail[..d] } else { &mut out.obs[j * d..(j + 1) * d] };
                if self.needs_reset[j] {
                    env.reset_into(None, next).map_err(wrap)?;
                    self.needs_reset[j] = false;
                    b.rewards[k] = 0.0;
                    b.costs[k] = 0.0;
                    b.terminated[k] = false;
                    b.truncated[k] = false;
                    b.autoreset[k] = true;
                    continue;
                }
                let tr = match &mut b.discrete {
                    Some(disc) => {
                        policy.act(idx, obs, rng, ActionOut::Discrete(&mut disc[k]));
                        env.step_into(ActionRef::Discrete(disc[k]), next)
                    }
                    None => {
                        let act = &mut b.continuous[k * a..(k + 1) * a];
                        policy.act(idx, obs, rng, ActionOut::Continuous(act));
                        env.step_into(ActionRef::Continuous(act), next)
                    }
                }
                .map_err(wrap)?;
                b.rewards[k] = tr.reward;
                b.costs[k] = tr.cost;
                b.terminated[k] = tr.terminated;
                b.truncated[k] = tr.truncated;
                b.autoreset[k] = false;
                if let Some(e) = tr.info.episode {
                    x.episodes.push((j, t, *e));
                }
                if tr.terminated || tr.truncated {
                    match mode {
                        Autoreset::NextStep => self.needs_reset[j] = true,
                        Autoreset::SameStep => {
                            x.final_obs.push((j, t, next.to_vec()));
                            env.reset_into(None, next).map_err(wrap)?;
                        }
                    }
                }
            }
            // Mirror the last step into the per-step buffers, so `rewards()` etc. describe it.
            let last = base + steps - 1;
            out.rewards[j] = b.rewards[last];
            out.costs[j] = b.costs[last];
            out.terminated[j] = b.terminated[last];
            out.truncated[j] = b.truncated[last];
            out.autoreset[j] = b.autoreset[last];
            out.has_final[j] = false;
            out.infos[j] = Info::default();
            out.obs_masks[j] = None;
        }
        Ok(())
    }
}

/// A policy reference with its lifetime erased, handed to workers for the duration of one
/// [`VecEnv::rollout`] call.
struct PolicyPtr(*const (dyn VecPolicy + 'static));
// SAFETY: the pointee is `Sync`; `rollout` does not return (or unwind) before every worker has
// finished with the pointer (see `WaitGuard`).
unsafe impl Send for PolicyPtr {}

/// Keeps a value on cache lines of its own.
#[repr(align(128))]
struct Padded<T>(T);

/// What a worker owns, behind a mutex that only its worker and the vector take, in turn.
struct WorkerState<E> {
    chunk: Chunk<E>,
    /// The vector's output buffers, for the current command (this worker writes its rows).
    out: Option<RawOut>,
    cmd: Cmd,
    disc: Vec<usize>,
    cont: Vec<f32>,
    /// Where `Cmd::Rollout` writes (this worker's block of the caller's rollout) and what else it found.
    raw: Option<RawRollout>,
    extras: Extras,
    policy: Option<PolicyPtr>,
    result: Result<()>,
}

#[repr(align(128))]
struct Shared<E> {
    state: Mutex<WorkerState<E>>,
    /// Bumped by the vector to issue a command.
    epoch: Padded<AtomicU64>,
    /// Set by the worker to the epoch it has finished; on a line of its own, since the vector spins
    /// on it while the worker works.
    done: Padded<AtomicU64>,
    sleeping: AtomicBool,
    shutdown: AtomicBool,
}

struct Worker<E> {
    shared: Arc<Shared<E>>,
    handle: Option<JoinHandle<()>>,
}

const SPINS_BEFORE_PARK: u32 = 1 << 14;

fn worker_loop<E: DynEnv>(shared: Arc<Shared<E>>, act_dim: usize, mode: Autoreset) {
    // Re-allocate the per-copy buffers from this thread, so that they share no cache line with
    // another thread's (written every step, false sharing would cost more than the work).
    if let Ok(mut st) = shared.state.lock() {
        let st = &mut *st;
        st.chunk.needs_reset = st.chunk.needs_reset.clone();
        st.chunk.policy_rngs = st.chunk.policy_rngs.clone();
        st.disc = st.disc.clone();
        st.cont = st.cont.clone();
    }
    let mut seen = 0u64;
    loop {
        let mut spins = 0u32;
        loop {
            if shared.shutdown.load(Ordering::Acquire) {
                return;
            }
            let e = shared.epoch.0.load(Ordering::Acquire);
            if e != seen {
                seen = e;
                break;
            }
            spins += 1;
            if spins < SPINS_BEFORE_PARK {
                std::hint::spin_loop();
            } else {
                shared.sleeping.store(true, Ordering::SeqCst);
                if shared.epoch.0.load(Ordering::SeqCst) == seen && !shared.shutdown.load(Ordering::SeqCst) {
                    std::thread::park_timeout(std::time::Duration::from_millis(50));
                }
                shared.sleeping.store(false, Ordering::SeqCst);
            }
        }
        if let Ok(mut guard) = shared.state.lock() {
            let st = &mut *guard;
            // A panic (e.g. in a user's policy) must not leave the vector waiting forever.
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let Some(raw_out) = st.out else {
                    return Err(EnvError::InvalidConfig("a command without output buffers".into()));
                };
                // SAFETY: this worker's rows are disjoint from every other thread's, and the vector
                // waits for us before touching its buffers again (see `RawOut`).
                let mut out = unsafe { raw_out.view(st.chunk.offset, st.chunk.envs.len()) };
                match st.cmd {
                    Cmd::Rollout => match (&st.policy, st.raw) {
                        (Some(p), Some(raw)) => {
                            // SAFETY: as for `out`, for this worker's block of the rollout (`RawRollout`).
                            let block = unsafe { raw.block(st.chunk.offset, st.chunk.envs.len()) };
                            // SAFETY: see `PolicyPtr`.
                            st.chunk.rollout(unsafe { &*p.0 }, mode, &mut out, block, &mut st.extras)
                        }
                        _ => Err(EnvError::InvalidConfig("rollout without a policy or buffer".into())),
                    },
                    cmd => st.chunk.run(cmd, &st.disc, &st.cont, act_dim, mode, &mut out),
                }
            }));
            st.policy = None;
            st.raw = None;
            st.out = None;
            st.result = r.unwrap_or_else(|_| Err(EnvError::InvalidConfig("a vector env worker panicked".into())));
        }
        shared.done.0.store(seen, Ordering::Release);
    }
}

/// Waits, also while unwinding, until every worker has finished `epoch`.
struct WaitGuard<'a, E> {
    workers: &'a [Worker<E>],
    epoch: u64,
}

impl<E> WaitGuard<'_, E> {
    fn wait(&self) {
        for w in self.workers {
            let mut spins = 0u32;
            while w.shared.done.0.load(Ordering::Acquire) != self.epoch {
                spins = spins.saturating_add(1);
                if spins < SPINS_BEFORE_PARK {
                    std::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
        }
    }
}

impl<E> Drop for WaitGuard<'_, E> {
    fn drop(&mut self) {
        self.wait();
    }
}

/// N copies of an environment stepped as a batch. See the module docs.
pub struct VecEnv<E: DynEnv + 'static = Box<dyn DynEnv>> {
    local: Chunk<E>,
    workers: Vec<Worker<E>>,
    /// Every copy's results of the last call, written in place by the thread that stepped it.
    out: Out,
    local_extras: Extras,
    n: usize,
    obs_dim: usize,
    act_dim: usize,
    observation_space: Space,
    action_space: Space,
    config: VecConfig,
    epoch: u64,
    was_reset: bool,
}

impl<E: DynEnv + 'static> VecEnv<E> {
    /// Wraps `envs` (all with the same spaces). Prefer [`VecEnv::from_fn`], which builds each worker's
    /// copies on a thread of their own so that no two threads' copies share cache lines.
    pub fn new(envs: Vec<E>, config: VecConfig) -> Result<Self> {
        let ranges = chunk_ranges(envs.len(), config.threads)?;
        let mut rest = envs.into_iter();
        let groups = ranges.iter().map(|r| rest.by_ref().take(r.len()).collect()).collect();
        Self::from_groups(groups, config)
    }

    /// `n` copies built by `f(i)`; the copies a worker thread will step are built on a thread apart.
    pub fn from_fn(n: usize, config: VecConfig, f: impl Fn(usize) -> Result<E> + Sync) -> Result<Self> {
        let ranges = chunk_ranges(n, config.threads)?;
        let build = |r: &std::ops::Range<usize>| r.clone().map(&f).collect::<Result<Vec<E>>>();
        let groups = std::thread::scope(|s| {
            let handles: Vec<_> = ranges[1..].iter().map(|r| s.spawn(|| build(r))).collect();
            let mut groups = vec![build(&ranges[0])];
            groups.extend(handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(poisoned()))));
            groups.into_iter().collect::<Result<Vec<_>>>()
        })?;
        Self::from_groups(groups, config)
    }

    /// Builds from one group of copies per thread (the first group is stepped by the caller).
    fn from_groups(groups: Vec<Vec<E>>, config: VecConfig) -> Result<Self> {
        let n: usize = groups.iter().map(Vec::len).sum();
        let first =
            groups[0].first().ok_or_else(|| EnvError::InvalidConfig("a vector env needs at least one copy".into()))?;
        let observation_space = first.observation_space().clone();
        let action_space = first.action_space().clone();
        if let Some(i) = groups
            .iter()
            .flatten()
            .position(|e| e.observation_space() != &observation_space || e.action_space() != &action_space)
        {
            return Err(EnvError::InvalidConfig(format!("copy {i} has different spaces from copy 0")));
        }
        let obs_dim = observation_space.flat_dim();
        let act_dim = action_space.flat_dim();
        let threads = groups.len();
        let mut chunks = Vec::with_capacity(threads);
        let mut offset = 0;
        for envs in groups {
            let size = envs.len();
            chunks.push(Chunk {
                envs,
                offset,
                needs_reset: vec![false; size],
                obs_dim,
                policy_rngs: vec![EnvRng::seed_from_u64(0); size],
            });
            offset += size;
        }
        let local = chunks.remove(0);
        let workers = chunks
            .into_iter()
            .map(|chunk| {
                let size = chunk.envs.len();
                let shared = Arc::new(Shared {
                    state: Mutex::new(WorkerState {
                        chunk,
                        out: None,
                        cmd: Cmd::StepRandom,
                        disc: vec![0; size],
                        cont: vec![0.0; size * act_dim],
                        raw: None,
                        extras: Extras::default(),
                        policy: None,
                        result: Ok(()),
                    }),
                    epoch: Padded(AtomicU64::new(0)),
                    done: Padded(AtomicU64::new(0)),
                    sleeping: AtomicBool::new(false),
                    shutdown: AtomicBool::new(false),
                });
                let s = Arc::clone(&shared);
                let mode = config.autoreset;
                let handle = std::thread::Builder::new()
                    .name("trustrl-vecenv".into())
                    .spawn(move || worker_loop(s, act_dim, mode))
                    .map_err(|e| EnvError::InvalidConfig(format!("cannot spawn a worker thread: {e}")))?;
                Ok(Worker { shared, handle: Some(handle) })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(VecEnv {
            local,
            workers,
            out: Out::new(n, obs_dim),
            local_extras: Extras::default(),
            n,
            obs_dim,
            act_dim,
            observation_space,
            action_space,
            config: VecConfig { threads, ..config },
            epoch: 0,
            was_reset: false,
        })
    }

    /// Issues `cmd` to the workers, runs the local chunk, waits and gathers. `Cmd::Rollout` comes with
    /// a policy and the (resized) rollout to write into.
    fn run(
        &mut self,
        cmd: Cmd,
        disc: &[usize],
        cont: &[f32],
        roll: Option<(&dyn VecPolicy, &mut Rollout)>,
    ) -> Result<()> {
        if !matches!(cmd, Cmd::Reset(_)) && !self.was_reset {
            return Err(EnvError::StepBeforeReset);
        }
        let (policy, raw) = match roll {
            Some((p, r)) => (Some(p), Some(r.raw())),
            None => (None, None),
        };
        self.epoch += 1;
        let raw_out = self.out.raw(self.obs_dim);
        for w in &self.workers {
            {
                let mut st = w.shared.state.lock().map_err(|_| poisoned())?;
                let st = &mut *st;
                let (a, b) = (st.chunk.offset, st.chunk.offset + st.chunk.envs.len());
                st.cmd = cmd;
                st.out = Some(raw_out);
                match cmd {
                    Cmd::StepDiscrete => st.disc.copy_from_slice(&disc[a..b]),
                    Cmd::StepContinuous => st.cont.copy_from_slice(&cont[a * self.act_dim..b * self.act_dim]),
                    Cmd::Rollout => {
                        st.raw = raw;
                        // SAFETY: the lifetime is erased only for this call; `WaitGuard` below keeps
                        // this function from returning or unwinding before the worker is done with it.
                        st.policy = policy.map(|p| {
                            PolicyPtr(unsafe {
                                std::mem::transmute::<*const (dyn VecPolicy + '_), *const (dyn VecPolicy + 'static)>(p)
                            })
                        });
                    }
                    _ => {}
                }
            }
            w.shared.epoch.0.store(self.epoch, Ordering::SeqCst);
            if w.shared.sleeping.load(Ordering::SeqCst) {
                if let Some(h) = &w.handle {
                    h.thread().unpark();
                }
            }
        }
        let guard = WaitGuard { workers: &self.workers, epoch: self.epoch };
        let nl = self.local.envs.len();
        let mode = self.config.autoreset;
        // SAFETY: the local rows (copies 0..nl) are disjoint from the workers' rows, and `self.out`
        // is not touched otherwise before `guard` has waited for every worker.
        let mut local_out = unsafe { raw_out.view(0, nl) };
        let mut result = match (policy, raw) {
            (Some(p), Some(raw)) => {
                // SAFETY: the local block (copies 0..nl) is disjoint from the workers' blocks.
                let block = unsafe { raw.block(0, nl) };
                self.local.rollout(p, mode, &mut local_out, block, &mut self.local_extras)
            }
            _ => self.local.run(
                cmd,
                &disc[..disc.len().min(nl)],
                &cont[..cont.len().min(nl * self.act_dim)],
                self.act_dim,
                mode,
                &mut local_out,
            ),
        };
        guard.wait();
        drop(guard);
        for w in &self.workers {
            let mut st = w.shared.state.lock().map_err(|_| poisoned())?;
            let st = &mut *st;
            if result.is_ok() {
                result = std::mem::replace(&mut st.result, Ok(()));
            }
        }
        result
    }

    /// Collects a rollout segment of `steps` steps per copy with `policy`, evaluated on the threads
    /// that step the copies: one synchronisation per segment instead of one per step, which is what
    /// makes worker threads pay for cheap environments. Each thread writes its copies' entries into
    /// `out` directly. Autoreset applies as in [`VecEnv::step`].
    pub fn rollout(&mut self, steps: usize, policy: &dyn VecPolicy, out: &mut Rollout) -> Result<()> {
        let discrete = self.action_space.as_discrete().is_some();
        out.resize(steps, self.n, self.obs_dim, self.act_dim, discrete);
        self.run(Cmd::Rollout, &[], &[], Some((policy, out)))?;
        let mut gather = |offset: usize, x: &Extras| {
            out.episodes.extend(x.episodes.iter().map(|(j, t, e)| ((offset + j) * steps + t, *e)));
            out.final_obs.extend(x.final_obs.iter().map(|(j, t, o)| ((offset + j) * steps + t, o.clone())));
        };
        gather(0, &self.local_extras);
        for w in &self.workers {
            let st = w.shared.state.lock().map_err(|_| poisoned())?;
            gather(st.chunk.offset, &st.extras);
        }
        Ok(())
    }

    /// Resets every copy; `Some(s)` seeds copy `i` with `s + i`.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        self.run(Cmd::Reset(seed), &[], &[], None)?;
        self.was_reset = true;
        Ok(())
    }

    /// Steps every copy (or resets it, under [`Autoreset::NextStep`], if it ended on the previous step).
    pub fn step(&mut self, actions: VecActions<'_>) -> Result<()> {
        match actions {
            VecActions::Discrete(a) => {
                if self.action_space.as_discrete().is_none() || a.len() != self.n {
                    return Err(EnvError::InvalidAction(format!(
                        "expected {} discrete actions for {}, got {}",
                        self.n,
                        self.action_space,
                        a.len()
                    )));
                }
                self.run(Cmd::StepDiscrete, a, &[], None)
            }
            VecActions::Continuous(a) => {
                if self.action_space.as_box().is_none() || a.len() != self.n * self.act_dim {
                    return Err(EnvError::InvalidAction(format!(
                        "expected {} × {} continuous values for {}, got {}",
                        self.n,
                        self.act_dim,
                        self.action_space,
                        a.len()
                    )));
                }
                self.run(Cmd::StepContinuous, &[], a, None)
            }
            VecActions::Random => self.run(Cmd::StepRandom, &[], &[], None),
        }
    }

    /// Number of copies.
    pub fn num_envs(&self) -> usize {
        self.n
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Threads actually used (the calling thread included).
    pub fn threads(&self) -> usize {
        self.config.threads
    }
    pub fn config(&self) -> VecConfig {
        self.config
    }
    /// The single copy's observation space.
    pub fn observation_space(&self) -> &Space {
        &self.observation_space
    }
    /// The single copy's action space.
    pub fn action_space(&self) -> &Space {
        &self.action_space
    }
    /// Observations, `n × obs_dim`, copy-major.
    pub fn obs(&self) -> &[f32] {
        &self.out.obs
    }
    pub fn rewards(&self) -> &[f64] {
        &self.out.rewards
    }
    pub fn costs(&self) -> &[f64] {
        &self.out.costs
    }
    pub fn terminated(&self) -> &[bool] {
        &self.out.terminated
    }
    pub fn truncated(&self) -> &[bool] {
        &self.out.truncated
    }
    pub fn infos(&self) -> &[Info] {
        &self.out.infos
    }
    /// The action mask (bit `a` set: action `a` allowed) of each copy's current observation, where
    /// its environment gives one: after a same-step autoreset, the new episode's (which `infos()`,
    /// describing the step, does not hold). Not tracked by [`VecEnv::rollout`].
    pub fn obs_masks(&self) -> &[Option<u64>] {
        &self.out.obs_masks
    }
    /// Under [`Autoreset::NextStep`]: which copies were reset (not stepped) by the last call.
    pub fn autoreset(&self) -> &[bool] {
        &self.out.autoreset
    }
    /// Under [`Autoreset::SameStep`]: the final observation of copy `i` if its episode ended on the last
    /// step (under `NextStep` the final observation is simply `obs()`).
    pub fn final_obs(&self, i: usize) -> Option<&[f32]> {
        self.out
            .has_final
            .get(i)
            .copied()
            .unwrap_or(false)
            .then(|| &self.out.final_obs[i * self.obs_dim..(i + 1) * self.obs_dim])
    }

    /// Everything the vector's future depends on: every copy's [`DynEnv::snapshot`], pending
    /// autoresets, the policy RNGs and the current observations (what the last step reported is not
    /// kept). For checkpoints; [`VecEnv::restore`] puts it back.
    pub fn snapshot(&self) -> Result<VecSnapshot> {
        let mut s = VecSnapshot {
            envs: Vec::with_capacity(self.n),
            needs_reset: Vec::with_capacity(self.n),
            policy_rngs: Vec::with_capacity(self.n),
            obs: self.out.obs.clone(),
            was_reset: self.was_reset,
            obs_masks: self.out.obs_masks.clone(),
        };
        let mut add = |c: &Chunk<E>| -> Result<()> {
            for e in &c.envs {
                s.envs.push(e.snapshot()?);
            }
            s.needs_reset.extend_from_slice(&c.needs_reset);
            s.policy_rngs.extend_from_slice(&c.policy_rngs);
            Ok(())
        };
        add(&self.local)?;
        for w in &self.workers {
            add(&w.shared.state.lock().map_err(|_| poisoned())?.chunk)?;
        }
        Ok(s)
    }

    /// Restores a [`VecEnv::snapshot`] of a vector of the same environments and size (any number of
    /// threads).
    pub fn restore(&mut self, s: &VecSnapshot) -> Result<()> {
        let d = self.obs_dim;
        if s.envs.len() != self.n || s.needs_reset.len() != self.n || s.policy_rngs.len() != self.n {
            return Err(EnvError::Snapshot(format!("snapshot of {} copies, vector has {}", s.envs.len(), self.n)));
        }
        if s.obs.len() != self.n * d {
            return Err(EnvError::Snapshot(format!(
                "snapshot has {} observation values, expected {}",
                s.obs.len(),
                self.n * d
            )));
        }
        let load = |c: &mut Chunk<E>| -> Result<()> {
            let r = c.offset..c.offset + c.envs.len();
            for (i, (e, snap)) in c.envs.iter_mut().zip(&s.envs[r.clone()]).enumerate() {
                e.restore(snap).map_err(|e| EnvError::InVector { index: r.start + i, error: Box::new(e) })?;
            }
            c.needs_reset.copy_from_slice(&s.needs_reset[r.clone()]);
            c.policy_rngs.clone_from_slice(&s.policy_rngs[r.clone()]);
            Ok(())
        };
        load(&mut self.local)?;
        for w in &self.workers {
            let mut st = w.shared.state.lock().map_err(|_| poisoned())?;
            load(&mut st.chunk)?;
        }
        self.out.obs.copy_from_slice(&s.obs);
        match s.obs_masks.len() == self.n {
            true => self.out.obs_masks.copy_from_slice(&s.obs_masks),
            false => self.out.obs_masks.fill(None),
        }
        self.was_reset = s.was_reset;
        Ok(())
    }

    /// Runs `f` on copy `i` (to read or change its parameters, export its state, …).
    pub fn with_env_mut<R>(&mut self, i: usize, f: impl FnOnce(&mut E) -> R) -> Result<R> {
        if i >= self.n {
            return Err(EnvError::InvalidConfig(format!("copy {i} out of range 0..{}", self.n)));
        }
        if i < self.local.envs.len() {
            return Ok(f(&mut self.local.envs[i]));
        }
        for w in &self.workers {
            let mut st = w.shared.state.lock().map_err(|_| poisoned())?;
            let off = st.chunk.offset;
            if i >= off && i < off + st.chunk.envs.len() {
                return Ok(f(&mut st.chunk.envs[i - off]));
            }
        }
        Err(EnvError::InvalidConfig(format!("copy {i} not found")))
    }
}

/// A [`VecEnv`]'s state for checkpoints; see [`VecEnv::snapshot`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct VecSnapshot {
    pub envs: Vec<crate::Snapshot>,
    pub needs_reset: Vec<bool>,
    pub policy_rngs: Vec<EnvRng>,
    pub obs: Vec<f32>,
    pub was_reset: bool,
    /// See [`VecEnv::obs_masks`] (empty in snapshots that predate it: no masks).
    #[serde(default)]
    pub obs_masks: Vec<Option<u64>>,
}

/// Contiguous ranges of copies, one per thread, sizes differing by at most one.
fn chunk_ranges(n: usize, threads: usize) -> Result<Vec<std::ops::Range<usize>>> {
    if n == 0 {
        return Err(EnvError::InvalidConfig("a vector env needs at least one copy".into()));
    }
    if threads == 0 {
        return Err(EnvError::InvalidConfig("threads must be at least 1".into()));
    }
    let threads = threads.min(n);
    let mut start = 0;
    Ok((0..threads)
        .map(|t| {
            let size = n / threads + usize::from(t < n % threads);
            start += size;
            start - size..start
        })
        .collect())
}

fn poisoned() -> EnvError {
    EnvError::InvalidConfig("a vector env worker panicked".into())
}

impl<E: DynEnv + 'static> Drop for VecEnv<E> {
    fn drop(&mut self) {
        for w in &mut self.workers {
            w.shared.shutdown.store(true, Ordering::SeqCst);
            if let Some(h) = w.handle.take() {
                h.thread().unpark();
                let _ = h.join();
            }
        }
    }
}

impl VecEnv<Box<dyn DynEnv>> {
    /// `n` copies of a registered environment.
    pub fn make(id: &str, n: usize, config: VecConfig) -> Result<Self> {
        Self::from_fn(n, config, |_| crate::make(id))
    }
}
