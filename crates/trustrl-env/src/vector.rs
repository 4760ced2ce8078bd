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
//! on the number of threads (tested).

use crate::{ActionRef, DynEnv, EnvError, Info, Result, Space};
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
        }
    }
    /// Copies this chunk's outputs into `dst` at copy offset `at`.
    fn copy_into(&self, dst: &mut Out, at: usize, obs_dim: usize) {
        let n = self.rewards.len();
        let (o, od) = (at * obs_dim, n * obs_dim);
        dst.obs[o..o + od].copy_from_slice(&self.obs);
        dst.final_obs[o..o + od].copy_from_slice(&self.final_obs);
        dst.has_final[at..at + n].copy_from_slice(&self.has_final);
        dst.autoreset[at..at + n].copy_from_slice(&self.autoreset);
        dst.rewards[at..at + n].copy_from_slice(&self.rewards);
        dst.costs[at..at + n].copy_from_slice(&self.costs);
        dst.terminated[at..at + n].copy_from_slice(&self.terminated);
        dst.truncated[at..at + n].copy_from_slice(&self.truncated);
        dst.infos[at..at + n].copy_from_slice(&self.infos);
    }
}

#[derive(Debug, Clone, Copy)]
enum Cmd {
    Reset(Option<u64>),
    StepDiscrete,
    StepContinuous,
    StepRandom,
}

/// A contiguous range of copies and the per-copy bookkeeping.
struct Chunk<E> {
    envs: Vec<E>,
    /// Index of the first copy in the whole vector.
    offset: usize,
    needs_reset: Vec<bool>,
}

impl<E: DynEnv> Chunk<E> {
    /// Runs `cmd` on every copy of the chunk, writing into `out` (sized for this chunk).
    fn run(
        &mut self,
        cmd: Cmd,
        disc: &[usize],
        cont: &[f32],
        act_dim: usize,
        mode: Autoreset,
        out: &mut Out,
    ) -> Result<()> {
        let d = if self.envs.is_empty() { 0 } else { out.obs.len() / self.envs.len() };
        for (j, env) in self.envs.iter_mut().enumerate() {
            let idx = self.offset + j;
            let wrap = |e: EnvError| EnvError::InVector { index: idx, error: Box::new(e) };
            let obs = &mut out.obs[j * d..(j + 1) * d];
            out.has_final[j] = false;
            out.autoreset[j] = false;
            let reset_only = match cmd {
                Cmd::Reset(seed) => {
                    out.infos[j] = env.reset_into(seed.map(|s| s.wrapping_add(idx as u64)), obs).map_err(wrap)?;
                    true
                }
                _ if self.needs_reset[j] => {
                    out.infos[j] = env.reset_into(None, obs).map_err(wrap)?;
                    out.autoreset[j] = true;
                    true
                }
                _ => false,
            };
            if reset_only {
                self.needs_reset[j] = false;
                out.rewards[j] = 0.0;
                out.costs[j] = 0.0;
                out.terminated[j] = false;
                out.truncated[j] = false;
                continue;
            }
            let t = match cmd {
                Cmd::StepDiscrete => env.step_into(ActionRef::Discrete(disc[j]), obs),
                Cmd::StepContinuous => env.step_into(ActionRef::Continuous(&cont[j * act_dim..(j + 1) * act_dim]), obs),
                _ => env.step_random_into(obs),
            }
            .map_err(wrap)?;
            out.rewards[j] = t.reward;
            out.costs[j] = t.cost;
            out.terminated[j] = t.terminated;
            out.truncated[j] = t.truncated;
            out.infos[j] = t.info;
            if t.terminated || t.truncated {
                match mode {
                    Autoreset::NextStep => self.needs_reset[j] = true,
                    Autoreset::SameStep => {
                        out.final_obs[j * d..(j + 1) * d].copy_from_slice(obs);
                        out.has_final[j] = true;
                        env.reset_into(None, obs).map_err(wrap)?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// What a worker owns, behind a mutex that only its worker and the vector take, in turn.
struct WorkerState<E> {
    chunk: Chunk<E>,
    out: Out,
    cmd: Cmd,
    disc: Vec<usize>,
    cont: Vec<f32>,
    result: Result<()>,
}

struct Shared<E> {
    state: Mutex<WorkerState<E>>,
    /// Bumped by the vector to issue a command.
    epoch: AtomicU64,
    /// Set by the worker to the epoch it has finished.
    done: AtomicU64,
    sleeping: AtomicBool,
    shutdown: AtomicBool,
}

struct Worker<E> {
    shared: Arc<Shared<E>>,
    handle: Option<JoinHandle<()>>,
}

const SPINS_BEFORE_PARK: u32 = 1 << 14;

fn worker_loop<E: DynEnv>(shared: Arc<Shared<E>>, act_dim: usize, mode: Autoreset) {
    let mut seen = 0u64;
    loop {
        let mut spins = 0u32;
        loop {
            if shared.shutdown.load(Ordering::Acquire) {
                return;
            }
            let e = shared.epoch.load(Ordering::Acquire);
            if e != seen {
                seen = e;
                break;
            }
            spins += 1;
            if spins < SPINS_BEFORE_PARK {
                std::hint::spin_loop();
            } else {
                shared.sleeping.store(true, Ordering::SeqCst);
                if shared.epoch.load(Ordering::SeqCst) == seen && !shared.shutdown.load(Ordering::SeqCst) {
                    std::thread::park_timeout(std::time::Duration::from_millis(50));
                }
                shared.sleeping.store(false, Ordering::SeqCst);
            }
        }
        if let Ok(mut guard) = shared.state.lock() {
            let st = &mut *guard;
            st.result = st.chunk.run(st.cmd, &st.disc, &st.cont, act_dim, mode, &mut st.out);
        }
        shared.done.store(seen, Ordering::Release);
    }
}

/// N copies of an environment stepped as a batch. See the module docs.
pub struct VecEnv<E: DynEnv + 'static = Box<dyn DynEnv>> {
    local: Chunk<E>,
    workers: Vec<Worker<E>>,
    out: Out,
    local_out: Out,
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
    /// Wraps `envs` (all with the same spaces).
    pub fn new(envs: Vec<E>, config: VecConfig) -> Result<Self> {
        let n = envs.len();
        let first =
            envs.first().ok_or_else(|| EnvError::InvalidConfig("a vector env needs at least one copy".into()))?;
        let observation_space = first.observation_space().clone();
        let action_space = first.action_space().clone();
        if let Some(i) =
            envs.iter().position(|e| e.observation_space() != &observation_space || e.action_space() != &action_space)
        {
            return Err(EnvError::InvalidConfig(format!("copy {i} has different spaces from copy 0")));
        }
        if config.threads == 0 {
            return Err(EnvError::InvalidConfig("threads must be at least 1".into()));
        }
        let obs_dim = observation_space.flat_dim();
        let act_dim = action_space.flat_dim();
        let threads = config.threads.min(n);
        // Contiguous chunks, sizes differing by at most one.
        let mut chunks = Vec::with_capacity(threads);
        let mut rest = envs.into_iter();
        let mut offset = 0;
        for t in 0..threads {
            let size = n / threads + usize::from(t < n % threads);
            let envs: Vec<E> = rest.by_ref().take(size).collect();
            chunks.push(Chunk { envs, offset, needs_reset: vec![false; size] });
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
                        out: Out::new(size, obs_dim),
                        cmd: Cmd::StepRandom,
                        disc: vec![0; size],
                        cont: vec![0.0; size * act_dim],
                        result: Ok(()),
                    }),
                    epoch: AtomicU64::new(0),
                    done: AtomicU64::new(0),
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
        let local_out = Out::new(local.envs.len(), obs_dim);
        Ok(VecEnv {
            local,
            workers,
            out: Out::new(n, obs_dim),
            local_out,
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

    /// `n` copies built by `f(i)`.
    pub fn from_fn(n: usize, config: VecConfig, f: impl FnMut(usize) -> Result<E>) -> Result<Self> {
        let envs = (0..n).map(f).collect::<Result<Vec<_>>>()?;
        Self::new(envs, config)
    }

    fn run(&mut self, cmd: Cmd, disc: &[usize], cont: &[f32]) -> Result<()> {
        if !matches!(cmd, Cmd::Reset(_)) && !self.was_reset {
            return Err(EnvError::StepBeforeReset);
        }
        self.epoch += 1;
        for w in &self.workers {
            {
                let mut st = w.shared.state.lock().map_err(|_| poisoned())?;
                let (a, b) = (st.chunk.offset, st.chunk.offset + st.chunk.envs.len());
                st.cmd = cmd;
                match cmd {
                    Cmd::StepDiscrete => st.disc.copy_from_slice(&disc[a..b]),
                    Cmd::StepContinuous => st.cont.copy_from_slice(&cont[a * self.act_dim..b * self.act_dim]),
                    _ => {}
                }
            }
            w.shared.epoch.store(self.epoch, Ordering::SeqCst);
            if w.shared.sleeping.load(Ordering::SeqCst) {
                if let Some(h) = &w.handle {
                    h.thread().unpark();
                }
            }
        }
        let nl = self.local.envs.len();
        let local_result = self.local.run(
            cmd,
            &disc[..disc.len().min(nl)],
            &cont[..cont.len().min(nl * self.act_dim)],
            self.act_dim,
            self.config.autoreset,
            &mut self.local_out,
        );
        self.local_out.copy_into(&mut self.out, 0, self.obs_dim);
        let mut result = local_result;
        for w in &self.workers {
            let mut spins = 0u32;
            while w.shared.done.load(Ordering::Acquire) != self.epoch {
                spins = spins.saturating_add(1);
                if spins < SPINS_BEFORE_PARK {
                    std::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
            let mut st = w.shared.state.lock().map_err(|_| poisoned())?;
            let st = &mut *st;
            st.out.copy_into(&mut self.out, st.chunk.offset, self.obs_dim);
            if result.is_ok() {
                result = std::mem::replace(&mut st.result, Ok(()));
            }
        }
        result
    }

    /// Resets every copy; `Some(s)` seeds copy `i` with `s + i`.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        self.run(Cmd::Reset(seed), &[], &[])?;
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
                self.run(Cmd::StepDiscrete, a, &[])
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
                self.run(Cmd::StepContinuous, &[], a)
            }
            VecActions::Random => self.run(Cmd::StepRandom, &[], &[]),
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
