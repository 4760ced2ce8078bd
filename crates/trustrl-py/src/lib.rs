//! `trustrl._trustrl`: the extension module under the Python package `trustrl` (see
//! `python/trustrl/__init__.py`, which wraps it as `gymnasium.Env`).
//!
//! Principal type: [`PyEnv`] (`_trustrl.Env`), one environment built from a spec (the JSON of a
//! config's `[env]` table, or a bare id) by the same registry `trustrl train` uses, so wrappers,
//! shields and overseers work from Python as in a run. Observations come back as `float32` bytes
//! (the Python side views them as a NumPy array without a copy per element); actions go in as a
//! Python int (discrete), a sequence of floats (box) or of ints (multi-discrete), checked here
//! against the action space. Every error is a Python exception carrying the Rust message:
//! `ValueError` for bad input (unknown id, parameter, bad action), `RuntimeError` for misuse
//! (stepping before `reset`, after the episode ended or after `close`).

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::sync::{Arc, Mutex};
use trustrl_env::classic::{CartPoleParams, CartPoleVec};
use trustrl_env::vector::{VecActions, VecConfig, VecEnv};
use trustrl_env::{ActionRef, DynEnv, EnvConfig, EnvMaker, Info, PhysicalParams, Space};
use trustrl_learn::policy::{BatchActions, BatchScratch, Policy};
use trustrl_learn::LearnError;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The checked maker of `spec_json` (a config's `[env]` table as JSON, or a bare id), through the
/// registry `trustrl train` uses.
fn maker_of(spec_json: &str) -> PyResult<EnvMaker> {
    let config: EnvConfig = serde_json::from_str(spec_json).map_err(|e| value_error(format!("env spec: {e}")))?;
    EnvMaker::new(config, Arc::new(trustrl_learn::registry())).map_err(value_error)
}

/// One environment; `_trustrl.Env(spec_json)`.
#[pyclass(name = "Env", module = "trustrl._trustrl")]
struct PyEnv {
    /// `None` once closed. The mutex only makes the class `Sync`, as PyO3 requires: PyO3's borrow
    /// checking already gives `&mut self` methods exclusive access, so it is never contended.
    env: Option<Mutex<Box<dyn DynEnv>>>,
    obs: Vec<f32>,
    /// Whether `step` may be called: after `reset`, until the episode ends.
    running: bool,
    kind: ActionKind,
    continuous: Vec<f32>,
    discrete: Vec<usize>,
    spec: String,
    /// The registered id under the wrappers (what [`trustrl_env::render::classic`] draws).
    id: String,
    max_episode_steps: Option<u32>,
}

/// `(name, value, min, max, doc)` of one physical parameter.
type ParamRow = (String, f64, f64, f64, String);

/// How `step` reads a Python action: the action space's kind, fixed at construction.
#[derive(Debug, Clone, Copy)]
enum ActionKind {
    Discrete,
    Box,
    MultiDiscrete,
}

/// The environment unless closed. A panic inside a step poisons the lock; the environment's
/// state is then unknown, so it is refused too.
fn live<'a, T>(env: &'a mut Option<Mutex<T>>, spec: &str) -> PyResult<&'a mut T> {
    let env = env.as_mut().ok_or_else(|| PyRuntimeError::new_err(format!("{spec}: the environment is closed")))?;
    env.get_mut().map_err(|_| PyRuntimeError::new_err(format!("{spec}: the environment failed earlier")))
}

impl PyEnv {
    fn env(&mut self) -> PyResult<&mut Box<dyn DynEnv>> {
        live(&mut self.env, &self.spec)
    }
}

/// `("discrete", n)`, `("box", low, high, shape)` or `("multi_discrete", nvec)`.
fn describe(py: Python<'_>, space: &Space) -> PyResult<PyObject> {
    Ok(match space {
        Space::Discrete(d) => ("discrete", d.n).into_pyobject(py)?.into_any().unbind(),
        Space::Box(b) => ("box", b.low.clone(), b.high.clone(), b.shape.clone()).into_pyobject(py)?.into_any().unbind(),
        Space::MultiDiscrete(m) => ("multi_discrete", m.nvec.clone()).into_pyobject(py)?.into_any().unbind(),
    })
}

/// The typed step records as a dict: `cost`, `catastrophe`, `success`, the intervention (if a
/// layer acted) and the finished episode's summary (where a wrapper records one).
fn info_dict<'py>(py: Python<'py>, cost: f64, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("cost", cost)?;
    d.set_item("catastrophe", info.catastrophe)?;
    d.set_item("success", info.success)?;
    if let Some(i) = &info.intervention {
        d.set_item("intervention", true)?;
        d.set_item("intervention_replaced", i.replaced)?;
        d.set_item("intervention_blocked", i.blocked)?;
        d.set_item("intervention_penalty", i.penalty)?;
    }
    if let Some(e) = &info.episode {
        let ep = PyDict::new(py);
        ep.set_item("r", e.ret)?;
        ep.set_item("c", e.cost)?;
        ep.set_item("l", e.length)?;
        d.set_item("episode", ep)?;
    }
    Ok(d)
}

#[pymethods]
impl PyEnv {
    /// Builds the environment of `spec_json`: a JSON string or object as a config's `[env]`.
    #[new]
    fn new(spec_json: &str) -> PyResult<Self> {
        let maker = maker_of(spec_json)?;
        let (spec, id) = (maker.config().to_string(), maker.config().id.clone());
        let env = maker.make().map_err(value_error)?;
        let obs = vec![0.0; env.observation_space().flat_dim()];
        let kind = match env.action_space() {
            Space::Discrete(_) => ActionKind::Discrete,
            Space::Box(_) => ActionKind::Box,
            Space::MultiDiscrete(_) => ActionKind::MultiDiscrete,
        };
        Ok(PyEnv {
            obs,
            kind,
            running: false,
            continuous: Vec::new(),
            discrete: Vec::new(),
            spec,
            id,
            max_episode_steps: maker.max_episode_steps(),
            env: Some(Mutex::new(env)),
        })
    }

    /// The spec as `trustrl` prints it, e.g. `CartPole-v1` or `Pendulum-v1 {action_delay}`.
    #[getter]
    fn spec(&self) -> String {
        self.spec.clone()
    }

    /// The time limit the environment applies itself (`None`: none).
    #[getter]
    fn max_episode_steps(&self) -> Option<u32> {
        self.max_episode_steps
    }

    fn observation_space(&mut self, py: Python<'_>) -> PyResult<PyObject> {
        describe(py, self.env()?.observation_space())
    }

    fn action_space(&mut self, py: Python<'_>) -> PyResult<PyObject> {
        describe(py, self.env()?.action_space())
    }

    /// `(obs_bytes, info)`; `seed=None` continues the environment's own random stream.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyDict>)> {
        let mut obs = std::mem::take(&mut self.obs);
        let info = self.env()?.reset_into(seed, &mut obs).map_err(value_error);
        self.obs = obs;
        let info = info?;
        self.running = true;
        Ok((PyBytes::new(py, bytemuck_f32(&self.obs)), info_dict(py, 0.0, &info)?))
    }

    /// `(obs_bytes, reward, terminated, truncated, info)` with `info["cost"]`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyBytes>, f64, bool, bool, Bound<'py, PyDict>)> {
        self.env()?;
        if !self.running {
            return Err(PyRuntimeError::new_err(format!(
                "{}: step() before reset(), or after the episode ended (call reset())",
                self.spec
            )));
        }
        let spec = &self.spec;
        let action = match self.kind {
            ActionKind::Discrete => {
                let a: i64 =
                    action.extract().map_err(|_| value_error(format!("{spec}: a discrete action is an int")))?;
                ActionRef::Discrete(
                    usize::try_from(a).map_err(|_| value_error(format!("{spec}: action {a} is negative")))?,
                )
            }
            ActionKind::Box => {
                self.continuous = action
                    .extract::<Vec<f32>>()
                    .map_err(|_| value_error(format!("{spec}: a box action is a sequence of floats")))?;
                ActionRef::Continuous(&self.continuous)
            }
            ActionKind::MultiDiscrete => {
                self.discrete = action
                    .extract::<Vec<usize>>()
                    .map_err(|_| value_error(format!("{spec}: a multi-discrete action is a sequence of ints ≥ 0")))?;
                ActionRef::MultiDiscrete(&self.discrete)
            }
        };
        let t = live(&mut self.env, spec)?.step_into(action, &mut self.obs).map_err(value_error);
        let t = t?;
        if t.terminated || t.truncated {
            self.running = false;
        }
        Ok((
            PyBytes::new(py, bytemuck_f32(&self.obs)),
            t.reward,
            t.terminated,
            t.truncated,
            info_dict(py, t.cost, &t.info)?,
        ))
    }

    /// The physical parameters: `(name, value, min, max, doc)` each.
    fn params(&mut self) -> PyResult<Vec<ParamRow>> {
        let env = self.env()?;
        env.param_specs()
            .iter()
            .map(|p| Ok((p.name.to_string(), env.param(p.name).map_err(value_error)?, p.min, p.max, p.doc.to_string())))
            .collect()
    }

    /// Sets a physical parameter (range-checked; `ValueError` names the range or the known names).
    fn set_param(&mut self, name: &str, value: f64) -> PyResult<()> {
        let spec = self.spec.clone();
        self.env()?.set_param(name, value).map_err(|e| value_error(format!("{spec}: {e}")))
    }

    /// The full physical state (Gymnasium's `env.unwrapped.state`).
    fn state(&mut self) -> PyResult<Vec<f64>> {
        Ok(self.env()?.state())
    }

    /// `(height, width, rgb_bytes)` of the current state, for the classic-control environments
    /// (see `trustrl_env::render`); `None` for the others.
    fn render<'py>(&mut self, py: Python<'py>) -> PyResult<Option<(usize, usize, Bound<'py, PyBytes>)>> {
        let id = self.id.clone();
        let env = self.env()?;
        let frame = trustrl_env::render::classic(&id, &env.state(), |name| env.param(name).ok());
        Ok(frame.map(|f| (f.height, f.width, PyBytes::new(py, &f.rgb))))
    }

    /// Whether [`PyEnv::render`] draws this environment.
    #[getter]
    fn renders(&self) -> bool {
        trustrl_env::render::CLASSIC.contains(&self.id.as_str())
    }

    /// Frees the environment; any later call raises `RuntimeError`.
    fn close(&mut self) {
        self.env = None;
        self.running = false;
    }
}

/// `num_envs` copies of one spec stepped as a batch (`_trustrl.VecEnv(spec_json, num_envs,
/// threads)`), with Gymnasium 1.x's NEXT_STEP autoreset (see `trustrl_env::vector`). `reset_into`
/// and `step_into` write the results into the Python wrapper's NumPy buffers ([`write_out`]); the
/// GIL is released while the copies reset or step.
#[pyclass(name = "VecEnv", module = "trustrl._trustrl")]
struct PyVecEnv {
    /// `None` once closed; the mutex only makes the class `Sync` (see [`PyEnv::env`]).
    envs: Option<Mutex<Backend>>,
    spec: String,
    observation_space: Space,
    action_space: Space,
    discrete: Vec<usize>,
    continuous: Vec<f32>,
}

/// What steps the copies: the general vector, or for a bare `CartPole-v1` (no wrappers) the
/// CartPole kernel, which gives the same results bit for bit (tested in trustrl-env) in a loop
/// without the general path's per-copy overhead, as Gymnasium's `CartPoleVectorEnv` does.
enum Backend {
    General(Box<VecEnv>),
    CartPole(Box<CartPoleVec>),
}

impl Backend {
    fn num_envs(&self) -> usize {
        match self {
            Backend::General(v) => v.num_envs(),
            Backend::CartPole(v) => v.num_envs(),
        }
    }
    fn reset(&mut self, seed: Option<u64>) -> trustrl_env::Result<()> {
        match self {
            Backend::General(v) => v.reset(seed),
            Backend::CartPole(v) => v.reset(seed),
        }
    }
    fn step(&mut self, actions: VecActions<'_>) -> trustrl_env::Result<()> {
        match (self, actions) {
            (Backend::General(v), a) => v.step(a),
            (Backend::CartPole(v), VecActions::Discrete(a)) => v.step(a),
            (Backend::CartPole(_), _) => {
                Err(trustrl_env::EnvError::InvalidAction("CartPole takes discrete actions".into()))
            }
        }
    }
}

impl PyVecEnv {
    fn envs(&mut self) -> PyResult<&mut Backend> {
        live(&mut self.envs, &self.spec)
    }

    /// Checks the bytes of one batch of actions against the action space and steps every copy
    /// (GIL released); the results stay in the vector environment's buffers.
    fn step_only(&mut self, py: Python<'_>, actions: &[u8]) -> PyResult<()> {
        let (mut discrete, mut continuous) = (std::mem::take(&mut self.discrete), std::mem::take(&mut self.continuous));
        let spec = self.spec.clone();
        let space = self.action_space.clone();
        let envs = self.envs()?;
        let n = envs.num_envs();
        let result = match &space {
            Space::Discrete(_) => {
                if actions.len() != 8 * n {
                    Err(value_error(format!("{spec}: {n} int64 actions are {} bytes, got {}", 8 * n, actions.len())))
                } else {
                    discrete.clear();
                    let mut bad = None;
                    for c in actions.chunks_exact(8) {
                        let a = i64::from_ne_bytes(c.try_into().unwrap_or_default());
                        match usize::try_from(a) {
                            Ok(a) => discrete.push(a),
                            Err(_) => bad = Some(a),
                        }
                    }
                    match bad {
                        Some(a) => Err(value_error(format!("{spec}: action {a} is negative"))),
                        None => py.allow_threads(|| envs.step(VecActions::Discrete(&discrete))).map_err(value_error),
                    }
                }
            }
            space => {
                let want = 4 * n * space.flat_dim();
                if actions.len() != want {
                    Err(value_error(format!(
                        "{spec}: {n} × {} float32 actions are {want} bytes, got {}",
                        space.flat_dim(),
                        actions.len()
                    )))
                } else {
                    continuous.clear();
                    continuous
                        .extend(actions.chunks_exact(4).map(|c| f32::from_ne_bytes(c.try_into().unwrap_or_default())));
                    py.allow_threads(|| envs.step(VecActions::Continuous(&continuous))).map_err(value_error)
                }
            }
        };
        (self.discrete, self.continuous) = (discrete, continuous);
        result
    }
}

/// Copies the vector environment's buffers to the caller's arrays at the addresses in `out`:
/// observations (float32), rewards and costs (float64), then terminated, truncated, catastrophe
/// and success (one byte each per copy).
///
/// # Safety
/// Every address is a live, writable, aligned, C-contiguous array of exactly that size for the
/// whole call (`trustrl.TrustrlVectorEnv` owns them; the method taking them is private).
unsafe fn write_out(envs: &Backend, out: &[usize; 7]) {
    let n = envs.num_envs();
    let bytes = |p: usize| std::slice::from_raw_parts_mut(p as *mut u8, n);
    let (term, trunc, cat, succ) = (bytes(out[3]), bytes(out[4]), bytes(out[5]), bytes(out[6]));
    let (obs, rewards, terminated, truncated) = match envs {
        Backend::General(v) => (v.obs(), v.rewards(), v.terminated(), v.truncated()),
        Backend::CartPole(v) => (v.obs(), v.rewards(), v.terminated(), v.truncated()),
    };
    std::ptr::copy_nonoverlapping(obs.as_ptr(), out[0] as *mut f32, obs.len());
    std::ptr::copy_nonoverlapping(rewards.as_ptr(), out[1] as *mut f64, n);
    // A bool is one byte, 0 or 1: NumPy's bool_ layout.
    std::ptr::copy_nonoverlapping(terminated.as_ptr().cast::<u8>(), term.as_mut_ptr(), n);
    std::ptr::copy_nonoverlapping(truncated.as_ptr().cast::<u8>(), trunc.as_mut_ptr(), n);
    match envs {
        Backend::General(v) => {
            std::ptr::copy_nonoverlapping(v.costs().as_ptr(), out[2] as *mut f64, n);
            for (i, info) in v.infos().iter().enumerate() {
                cat[i] = info.catastrophe as u8;
                succ[i] = info.success as u8;
            }
        }
        Backend::CartPole(_) => {
            std::ptr::write_bytes(out[2] as *mut f64, 0, n);
            cat.fill(0);
            succ.fill(0);
        }
    }
}

#[pymethods]
impl PyVecEnv {
    #[new]
    #[pyo3(signature = (spec_json, num_envs, threads=1))]
    fn new(spec_json: &str, num_envs: usize, threads: usize) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(value_error("num_envs must be at least 1"));
        }
        if threads == 0 {
            return Err(value_error("threads must be at least 1"));
        }
        let maker = maker_of(spec_json)?;
        let spec = maker.config().to_string();
        if matches!(maker.action_space(), Space::MultiDiscrete(_)) {
            return Err(value_error(format!("{spec}: vector environments take discrete or box actions")));
        }
        let c = maker.config();
        let envs = if c.id == "CartPole-v1" && c.wrappers.is_empty() && c.options.is_empty() {
            let mut params = CartPoleParams::default();
            for (name, &value) in &c.params {
                params.set(name, value).map_err(value_error)?;
            }
            let limit = maker.max_episode_steps().unwrap_or(500);
            Backend::CartPole(Box::new(CartPoleVec::new(num_envs, params, limit).map_err(value_error)?))
        } else {
            Backend::General(Box::new(
                maker.make_vec(num_envs, VecConfig { threads, ..VecConfig::default() }).map_err(value_error)?,
            ))
        };
        Ok(PyVecEnv {
            envs: Some(Mutex::new(envs)),
            spec,
            observation_space: maker.observation_space().clone(),
            action_space: maker.action_space().clone(),
            discrete: Vec::new(),
            continuous: Vec::new(),
        })
    }

    #[getter]
    fn spec(&self) -> String {
        self.spec.clone()
    }

    fn observation_space(&mut self, py: Python<'_>) -> PyResult<PyObject> {
        self.envs()?;
        describe(py, &self.observation_space)
    }

    fn action_space(&mut self, py: Python<'_>) -> PyResult<PyObject> {
        self.envs()?;
        describe(py, &self.action_space)
    }

    /// Resets every copy (copy `i` seeded `seed + i`) and writes the buffers to `out` (see
    /// [`write_out`] for the layout and the caller's contract), the GIL released while resetting.
    fn reset_into(&mut self, py: Python<'_>, seed: Option<u64>, out: [usize; 7]) -> PyResult<()> {
        let envs = self.envs()?;
        py.allow_threads(|| envs.reset(seed)).map_err(value_error)?;
        // SAFETY: the caller's contract of `write_out`.
        unsafe { write_out(envs, &out) };
        Ok(())
    }

    /// One step from the `act_len` bytes at address `act` (an int64 per copy, or float32 rows,
    /// copy-major), checked against the action space, the GIL released while the copies step;
    /// then the buffers to `out` as [`write_out`]. Contract: `act` addresses `act_len` readable
    /// bytes, and `write_out`'s.
    fn step_into(&mut self, py: Python<'_>, act: usize, act_len: usize, out: [usize; 7]) -> PyResult<()> {
        // SAFETY: the caller's contract above.
        let actions = unsafe { std::slice::from_raw_parts(act as *const u8, act_len) };
        self.step_only(py, actions)?;
        // SAFETY: the caller's contract of `write_out`.
        unsafe { write_out(self.envs()?, &out) };
        Ok(())
    }

    fn close(&mut self) {
        self.envs = None;
    }
}

/// An exported policy (`_trustrl.Policy(run_dir)`: a run folder or a `trustrl export` folder):
/// deterministic actions for batches of observations in one forward pass.
#[pyclass(name = "Policy", module = "trustrl._trustrl")]
struct PyPolicy {
    /// The mutex only makes the class `Sync` (see [`PyEnv::env`]).
    policy: Mutex<(Policy, BatchScratch)>,
    obs_dim: usize,
    path: String,
}

#[pymethods]
impl PyPolicy {
    #[new]
    fn new(run_dir: std::path::PathBuf) -> PyResult<Self> {
        let (_, policy) = trustrl_learn::export::load_policy(&run_dir).map_err(value_error)?;
        let obs_dim = policy.net.input_dim();
        let scratch = policy.batch_scratch(1);
        Ok(PyPolicy { policy: Mutex::new((policy, scratch)), obs_dim, path: run_dir.display().to_string() })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Actions for the float32 bytes of `rows × obs_dim` observations: `(True, int64 bytes)` for
    /// discrete actions, `(False, float32 bytes of rows × act_dim)` for continuous ones.
    fn act<'py>(&mut self, py: Python<'py>, obs: &[u8]) -> PyResult<(bool, Bound<'py, PyBytes>)> {
        let path = &self.path;
        if !obs.len().is_multiple_of(4 * self.obs_dim) {
            return Err(value_error(format!("{path}: observations are rows of {} float32 values", self.obs_dim)));
        }
        let x: Vec<f32> = obs.chunks_exact(4).map(|c| f32::from_ne_bytes(c.try_into().unwrap_or_default())).collect();
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(value_error(format!("{path}: observation value {i} is {}, not a finite number", x[i])));
        }
        let rows = x.len() / self.obs_dim;
        let (policy, scratch) =
            self.policy.get_mut().map_err(|_| PyRuntimeError::new_err(format!("{path}: the policy failed earlier")))?;
        if scratch.capacity() < rows {
            *scratch = policy.batch_scratch(rows);
        }
        Ok(match policy.act_batch(scratch, &x, &[]).map_err(value_error)? {
            BatchActions::Discrete(a) => {
                (true, PyBytes::new(py, &a.iter().flat_map(|&i| (i as i64).to_ne_bytes()).collect::<Vec<u8>>()))
            }
            BatchActions::Continuous(a) => (false, PyBytes::new(py, bytemuck_f32(a))),
        })
    }
}

/// Trains the config `config_toml` (the text of the config file named `stem`) with `overrides`
/// (`key=value`, as `trustrl train --set`) into the run folder `out` (default
/// `runs/<stem>-s<seed>`, as `trustrl train`), with the GIL released; `progress`, if given, is
/// called with `(timesteps, planned_timesteps, episode_return, steps_per_s)` after every logged
/// unit. Returns summary.json's text.
#[pyfunction]
#[pyo3(signature = (config_toml, stem, out, overrides, resume=false, force=false, progress=None))]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    config_toml: &str,
    stem: &str,
    out: Option<std::path::PathBuf>,
    overrides: Vec<String>,
    resume: bool,
    force: bool,
    progress: Option<PyObject>,
) -> PyResult<String> {
    let cfg = trustrl_learn::config::TrainConfig::from_toml(config_toml, &overrides).map_err(value_error)?;
    let out = out.unwrap_or_else(|| std::path::PathBuf::from(format!("runs/{stem}-s{}", cfg.seed)));
    let opts = trustrl_learn::runner::RunOptions { resume, force, ..Default::default() };
    let mut callback_error: Option<PyErr> = None;
    let outcome = py.allow_threads(|| {
        trustrl_learn::runner::run(&cfg, &out, &opts, |p| {
            if let (Some(f), None) = (&progress, &callback_error) {
                Python::with_gil(|py| {
                    if let Err(e) = f.call1(py, (p.timesteps, p.planned_timesteps, p.episode_return, p.steps_per_s)) {
                        callback_error = Some(e);
                    }
                });
            }
        })
    });
    if let Some(e) = callback_error {
        return Err(e);
    }
    match outcome {
        Ok(trustrl_learn::runner::Outcome::Finished(summary)) => serde_json::to_string(&summary).map_err(value_error),
        Ok(trustrl_learn::runner::Outcome::Stopped { timesteps }) => {
            Err(PyRuntimeError::new_err(format!("{}: stopped at {timesteps} steps", out.display())))
        }
        Err(e @ (LearnError::Io(_) | LearnError::Diverged { .. })) => Err(PyRuntimeError::new_err(e.to_string())),
        Err(e) => Err(value_error(e)),
    }
}

/// Parses `config_toml` with `overrides` (`key=value`) as `trustrl train` would, without training;
/// `ValueError` names the bad key.
#[pyfunction]
fn check_config(config_toml: &str, overrides: Vec<String>) -> PyResult<()> {
    trustrl_learn::config::TrainConfig::from_toml(config_toml, &overrides).map(|_| ()).map_err(value_error)
}

/// Writes the study report of finished runs `(config name, seed, run folder)` into `out`, as
/// `trustrl study` does after training (`trustrl_report::write_study`: study.md, study.json, the
/// plots); returns study.md's text. `bootstrap_reps=None` takes the CLI's default.
#[pyfunction]
#[pyo3(signature = (runs, out, cost_limit=25.0, episodes=None, bootstrap_reps=None, bootstrap_seed=0))]
fn study_report(
    py: Python<'_>,
    runs: Vec<(String, u64, std::path::PathBuf)>,
    out: std::path::PathBuf,
    cost_limit: f64,
    episodes: Option<usize>,
    bootstrap_reps: Option<usize>,
    bootstrap_seed: u64,
) -> PyResult<String> {
    if runs.is_empty() {
        return Err(value_error("a study needs at least one run"));
    }
    if episodes == Some(0) {
        return Err(value_error("episodes must be at least 1"));
    }
    let reps = bootstrap_reps.unwrap_or(trustrl_learn::stats::DEFAULT_REPS);
    let bootstrap =
        trustrl_learn::stats::Bootstrap::new(reps, 0.95).map_err(|e| value_error(format!("bootstrap_reps: {e}")))?;
    let runs: Vec<trustrl_report::StudyRun> =
        runs.into_iter().map(|(name, seed, dir)| trustrl_report::StudyRun { name, seed, dir }).collect();
    py.allow_threads(|| {
        let results = trustrl_report::analyze_runs(&runs, cost_limit, episodes)?;
        let dirs: Vec<_> = runs.iter().map(|r| r.dir.clone()).collect();
        trustrl_report::write_study(&results, &dirs, &out, cost_limit, episodes, &bootstrap, bootstrap_seed)
    })
    .map(|r| r.table)
    .map_err(|e| match e {
        trustrl_report::ReportError::Input(_) | trustrl_report::ReportError::Learn(LearnError::Config(_)) => {
            value_error(e)
        }
        other => PyRuntimeError::new_err(other.to_string()),
    })
}

/// The bytes of `v` in native order (NumPy's `frombuffer(..., float32)` reads them back).
fn bytemuck_f32(v: &[f32]) -> &[u8] {
    // SAFETY: f32 has no padding and any byte pattern is a valid u8; the length is 4·len.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
}

/// The registered environment ids with their time limits and one-line descriptions.
#[pyfunction]
fn registered() -> Vec<(String, Option<u32>, String)> {
    trustrl_learn::registry()
        .envs()
        .iter()
        .map(|s| (s.id.to_string(), s.max_episode_steps, s.description.to_string()))
        .collect()
}

#[pymodule]
fn _trustrl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnv>()?;
    m.add_class::<PyVecEnv>()?;
    m.add_class::<PyPolicy>()?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(registered, m)?)?;
    m.add_function(wrap_pyfunction!(study_report, m)?)?;
    m.add_function(wrap_pyfunction!(check_config, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
