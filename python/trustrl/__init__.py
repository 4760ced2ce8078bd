"""trustrl from Python: its environments as ``gymnasium.Env``.

``trustrl.make(id_or_spec, **params)`` builds any registered environment, or any environment spec
(the dict of a config's ``[env]`` table: ``id``, ``params``, ``options``, ``wrappers``, shields
included), in Rust, with the dynamics that replay Gymnasium's reference episodes exactly.
Importing the package registers every environment with Gymnasium as ``trustrl/<Id>``, so
``gymnasium.make("trustrl/CartPole-v1")`` works too.

A step returns Gymnasium's 5-tuple: float32 observations, a Python float reward, Python bool
flags, and ``info`` with ``cost`` (every trustrl step carries one) and ``catastrophe``,
``success`` and the intervention record of a shield or overseer when one acted.

Bad input (an unknown id or parameter, an action of the wrong type or shape, a discrete action
out of range, a NaN) raises ``ValueError`` with the Rust message; box actions outside their
bounds go to the environment, as in Gymnasium. Stepping before ``reset``, after the episode ended
or after ``close`` raises ``RuntimeError``.
"""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any, Callable, Iterable, Mapping, Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _trustrl

__version__: str = _trustrl.__version__
__all__ = [
    "Policy",
    "SafetyGymnasiumEnv",
    "TrustrlEnv",
    "TrustrlVectorEnv",
    "load_policy",
    "make",
    "make_safe",
    "make_vec",
    "registered",
    "report",
    "study",
    "train",
]


def registered() -> list[str]:
    """The ids of the registered environments."""
    return [entry[0] for entry in _trustrl.registered()]


def _space(desc: tuple) -> spaces.Space:
    kind = desc[0]
    if kind == "discrete":
        return spaces.Discrete(int(desc[1]))
    if kind == "box":
        shape = tuple(int(n) for n in desc[3])
        low = np.asarray(desc[1], dtype=np.float32).reshape(shape)
        high = np.asarray(desc[2], dtype=np.float32).reshape(shape)
        return spaces.Box(low, high, shape=shape, dtype=np.float32)
    return spaces.MultiDiscrete(np.asarray(desc[1], dtype=np.int64))


def _checked(spec: str, action: Any, shape: tuple, integer: bool) -> np.ndarray:
    """``action`` as an array of ``shape``: integers (any integer dtype), or floats as float32."""
    if integer:
        a = np.asarray(action)
        if a.shape != tuple(shape) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"{spec}: integer actions of shape {tuple(shape)} expected, got {action!r}")
        return a
    try:
        a = np.asarray(action, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{spec}: actions are arrays of floats: {e}") from None
    if a.shape != tuple(shape):
        raise ValueError(f"{spec}: actions of shape {tuple(shape)} expected, got {a.shape}")
    return a


def _spec_dict(spec: Union[str, dict], params: dict) -> dict:
    if isinstance(spec, str):
        cfg: dict = {"id": spec}
    elif isinstance(spec, dict):
        cfg = dict(spec)
    else:
        raise TypeError(f"an environment is an id (str) or a spec (dict), not {type(spec).__name__}")
    if params:
        cfg["params"] = {**cfg.get("params", {}), **params}
    return cfg


class TrustrlEnv(gym.Env):
    """A trustrl environment behind Gymnasium's ``Env`` contract (see the module docs).

    Physical parameters are attributes, as on Gymnasium's environments: ``env.unwrapped.length``
    reads the pole's half-length, ``env.unwrapped.length = 0.7`` changes it (range-checked;
    ``ValueError`` outside the range). ``params`` is a dict of all of them, ``param_specs`` their
    ranges and meanings, ``state`` the physical state. With ``render_mode="rgb_array"``, ``render()``
    returns an RGB frame (height × width × 3, uint8) for the classic-control environments, drawn
    with Gymnasium's geometry and colours (not anti-aliased, so not pixel-identical)."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, spec: Union[str, dict] = "CartPole-v1", render_mode: Optional[str] = None, **params: float) -> None:
        env = _trustrl.Env(json.dumps(_spec_dict(spec, params)))
        object.__setattr__(self, "_env", env)
        object.__setattr__(self, "_param_names", frozenset(p[0] for p in env.params()))
        # Every environment accepts "rgb_array" because Gymnasium and SB3 pass it (SB3's
        # make_vec_env does); only the classic-control ones draw (render() says so for others).
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"{env.spec}: render_mode is None or 'rgb_array', got {render_mode!r}")
        self.metadata = {**self.metadata, "render_modes": ["rgb_array"] if env.renders else []}
        self.render_mode = render_mode
        self.observation_space = _space(self._env.observation_space())
        self.action_space = _space(self._env.action_space())
        self._obs_shape = self.observation_space.shape or ()
        self._discrete_obs = isinstance(self.observation_space, spaces.Discrete)

    @property
    def trustrl_spec(self) -> str:
        """The spec as trustrl prints it, e.g. ``Pendulum-v1 {action_delay}``."""
        return self._env.spec

    @property
    def params(self) -> dict[str, float]:
        """Every physical parameter by name, with its current value."""
        return {p[0]: p[1] for p in self._env.params()}

    @property
    def param_specs(self) -> dict[str, dict[str, Any]]:
        """Every physical parameter's range and meaning: ``{name: {"min", "max", "doc"}}``."""
        return {p[0]: {"min": p[2], "max": p[3], "doc": p[4]} for p in self._env.params()}

    def set_params(self, **values: float) -> None:
        """Sets physical parameters by name (each range-checked), e.g. ``set_params(length=0.7)``."""
        for name, value in values.items():
            self._env.set_param(name, float(value))

    @property
    def state(self) -> np.ndarray:
        """The physical state (Gymnasium's ``env.unwrapped.state``), float64."""
        return np.asarray(self._env.state(), dtype=np.float64)

    def __getattr__(self, name: str) -> Any:
        # Only reached when normal lookup fails: physical parameters read like attributes.
        names = self.__dict__.get("_param_names", frozenset())
        if name in names:
            return self.params[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        if name in self.__dict__.get("_param_names", frozenset()):
            self._env.set_param(name, float(value))
        else:
            object.__setattr__(self, name, value)

    def _obs(self, raw: bytes):
        obs = np.frombuffer(raw, dtype=np.float32)
        if self._discrete_obs:
            return int(obs[0])
        if isinstance(self.observation_space, spaces.MultiDiscrete):
            return obs.astype(np.int64)
        return obs.reshape(self._obs_shape).copy()

    def _action(self, action: Any):
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            # The common cases without NumPy (half the cost of a step); Rust checks the range.
            if type(action) is int or isinstance(action, np.integer):
                return int(action)
            return int(_checked(self.trustrl_spec, action, (), integer=True))
        if isinstance(space, spaces.Box):
            return _checked(self.trustrl_spec, action, space.shape, integer=False).reshape(-1).tolist()
        return _checked(self.trustrl_spec, action, space.shape, integer=True).tolist()

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        raw, info = self._env.reset(seed)
        return self._obs(raw), info

    def step(self, action):
        raw, reward, terminated, truncated, info = self._env.step(self._action(action))
        return self._obs(raw), float(reward), bool(terminated), bool(truncated), info

    def render(self) -> Optional[np.ndarray]:
        if self.render_mode is None:
            gym.logger.warn(f"{self.trustrl_spec}: render() without a render_mode; make it with render_mode='rgb_array'")
            return None
        frame = self._env.render()
        if frame is None:
            raise NotImplementedError(
                f"{self.trustrl_spec}: only the classic-control environments render "
                f"(CartPole, Pendulum, MountainCar, MountainCarContinuous, Acrobot)"
            )
        h, w, raw = frame
        return np.frombuffer(raw, dtype=np.uint8).reshape(h, w, 3).copy()

    def close(self) -> None:
        self._env.close()
        super().close()


class TrustrlVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of one trustrl environment stepped in Rust as a batch (the GIL released),
    on ``threads`` threads; a bare ``CartPole-v1`` (no wrappers) is stepped by trustrl's CartPole
    kernel instead, on the calling thread, faster on one core than the general path on two (its
    results are the same, bit for bit). Autoreset is Gymnasium 1.x's NEXT_STEP (``metadata["autoreset_mode"]``):
    the step after a copy ends resets it, with reward 0, cost 0 and both flags false. ``reset(seed=s)``
    seeds copy ``i`` with ``s + i``, as Gymnasium does, so copy ``i`` follows ``make(spec)`` reset
    with ``s + i``. ``infos`` holds arrays ``cost``, ``catastrophe``, ``success`` with their
    ``_key`` masks (all true: every copy reports them every step). Results are written in place
    into buffers allocated once; with ``copy=False`` the arrays returned are those buffers
    themselves (no copy per step, PufferLib's way: the next step overwrites them), with the
    default ``copy=True`` they are fresh copies as Gymnasium returns."""

    metadata: dict[str, Any] = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        spec: Union[str, dict],
        num_envs: int,
        threads: int = 1,
        copy: bool = True,
        render_mode: Optional[str] = None,
        **params: float,
    ) -> None:
        self.render_mode = render_mode  # accepted as by TrustrlEnv; no rendering yet
        self._envs = _trustrl.VecEnv(json.dumps(_spec_dict(spec, params)), int(num_envs), int(threads))
        self.num_envs = int(num_envs)
        self.single_observation_space = _space(self._envs.observation_space())
        self.single_action_space = _space(self._envs.action_space())
        if not isinstance(self.single_observation_space, spaces.Box):
            raise ValueError(f"{self._envs.spec}: vector environments need a box observation space")
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._copy = bool(copy)
        n = self.num_envs
        # Preallocated once; Rust writes each step's results into them in place (PufferLib's way).
        self._obs = np.zeros((n, *self.single_observation_space.shape), dtype=np.float32)
        self._rewards = np.zeros(n, dtype=np.float64)
        self._costs = np.zeros(n, dtype=np.float64)
        self._flags = np.zeros((4, n), dtype=np.bool_)  # terminated, truncated, catastrophe, success
        self._out = [a.ctypes.data for a in (self._obs, self._rewards, self._costs, *self._flags)]
        self._mask = np.ones(n, dtype=bool)
        self._mask.flags.writeable = False
        if isinstance(self.single_action_space, spaces.Discrete):
            self._act_dtype, self._act_shape, self._act_kinds = np.int64, (n,), "iu"
        else:
            self._act_dtype, self._act_shape = np.float32, (n, *self.single_action_space.shape)
            self._act_kinds = "f"
        self._act_buf = np.zeros(self._act_shape, dtype=self._act_dtype)
        self._act_addr = self._act_buf.ctypes.data

    @property
    def trustrl_spec(self) -> str:
        return self._envs.spec

    def _results(self):
        obs, rewards, costs, flags = self._obs, self._rewards, self._costs, self._flags
        if self._copy:
            obs, rewards, costs, flags = obs.copy(), rewards.copy(), costs.copy(), flags.copy()
        m = self._mask
        infos = {"cost": costs, "_cost": m, "catastrophe": flags[2], "_catastrophe": m, "success": flags[3], "_success": m}
        return obs, rewards, flags[0], flags[1], infos

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be an int >= 0 (copy i gets seed + i), got {seed!r}")
        self._envs.reset_into(None if seed is None else int(seed), self._out)
        obs, _, _, _, infos = self._results()
        return obs, infos

    def step(self, actions):
        a = actions
        # The common case (an array of the right shape and kind) is copied into the preallocated
        # action buffer without further checks; anything else goes through `_checked`.
        if not (type(a) is np.ndarray and a.shape == self._act_shape and a.dtype.kind in self._act_kinds):
            a = _checked(self.trustrl_spec, a, self._act_shape, integer=self._act_dtype is np.int64)
        np.copyto(self._act_buf, a, casting="unsafe")
        self._envs.step_into(self._act_addr, self._act_buf.nbytes, self._out)
        return self._results()

    def close_extras(self, **kwargs: Any) -> None:
        self._envs.close()


def make_vec(
    spec: Union[str, dict], num_envs: int, threads: int = 1, copy: bool = True, **params: float
) -> TrustrlVectorEnv:
    """``num_envs`` copies of ``spec`` as a Gymnasium vector environment (see ``TrustrlVectorEnv``)."""
    return TrustrlVectorEnv(spec, num_envs, threads, copy, **params)


def make(spec: Union[str, dict], **params: float) -> TrustrlEnv:
    """The environment ``spec`` (an id or an ``[env]`` dict) with physical ``params`` set."""
    return TrustrlEnv(spec, **params)


class SafetyGymnasiumEnv:
    """Safety-Gymnasium's interface over a trustrl environment or vector environment, for
    libraries written against it (OmniSafe and others): ``step`` returns the 6-tuple
    ``(obs, reward, cost, terminated, truncated, info)``, the cost taken out of ``info`` (a float,
    or an array for a vector environment); everything else is the wrapped environment's."""

    def __init__(self, env: Union[TrustrlEnv, TrustrlVectorEnv]) -> None:
        self.env = env

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, info["cost"], terminated, truncated, info

    def close(self) -> None:
        self.env.close()


def make_safe(spec: Union[str, dict], num_envs: Optional[int] = None, **params: float) -> SafetyGymnasiumEnv:
    """``make(spec)`` (or ``make_vec(spec, num_envs)``) behind Safety-Gymnasium's 6-tuple step."""
    env = make(spec, **params) if num_envs is None else make_vec(spec, num_envs, **params)
    return SafetyGymnasiumEnv(env)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"override value {v!r}: a bool, number, string or list of them")


def train(
    config: Union[str, os.PathLike],
    *,
    seed: Optional[int] = None,
    out: Union[str, os.PathLike, None] = None,
    overrides: Union[Mapping[str, Any], Iterable[str]] = (),
    resume: bool = False,
    force: bool = False,
    progress: Optional[Callable[[int, int, float, float], None]] = None,
) -> dict:
    """Trains a config file as ``trustrl train`` does and returns its ``summary.json`` as a dict.

    ``overrides`` are ``{"ppo.n_envs": 4}`` or ``["ppo.n_envs=4"]`` (``--set``); ``out`` defaults to
    ``runs/<config name>-s<seed>``; a folder holding another run is refused unless ``force``
    (or ``resume``, to continue it from its checkpoint). The GIL is released while training;
    ``progress(timesteps, planned_timesteps, episode_return, steps_per_s)`` is called after every
    logged unit (an exception it raises is re-raised when the run ends). Bad configs raise
    ``ValueError`` naming the key; I/O failures and divergence ``RuntimeError``.
    """
    path = pathlib.Path(config)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e}") from None
    return _train_toml(text, path.stem, seed=seed, out=out, overrides=overrides, resume=resume, force=force,
                       progress=progress)


def _overrides(overrides: Union[Mapping[str, Any], Iterable[str]]) -> list[str]:
    if isinstance(overrides, Mapping):
        return [f"{k}={_toml_value(v)}" for k, v in overrides.items()]
    return [str(o) for o in overrides]


def _train_toml(text: str, stem: str, *, seed, out, overrides, resume, force, progress) -> dict:
    """``train`` of a config's text (the sweep ships the text to its trials, not a path)."""
    sets = _overrides(overrides)
    if seed is not None:
        sets.append(f"seed={int(seed)}")
    run_dir = None if out is None else os.fspath(out)
    return json.loads(_trustrl.train(text, stem, run_dir, sets, resume, force, progress))


def study(
    configs: Union[str, os.PathLike, Iterable[Union[str, os.PathLike]]],
    *,
    out: Union[str, os.PathLike],
    seeds: int = 5,
    jobs: int = 2,
    cost_limit: float = 25.0,
    overrides: Union[Mapping[str, Any], Iterable[str]] = (),
    episodes: Optional[int] = None,
    reuse: bool = False,
    force: bool = False,
    bootstrap_reps: Optional[int] = None,
    bootstrap_seed: int = 0,
) -> dict:
    """``trustrl study`` from Python: trains every config on seeds ``0..seeds`` (``jobs`` runs at a
    time, each in a thread with the GIL released) into ``out/<config name>-s<seed>``, then writes
    the same report: ``study.md`` (means, interquartile means with 95 % bootstrap intervals,
    probabilities of improvement against the first config), ``study.json`` and the plots. Returns
    ``study.json`` as a dict, with ``table`` (study.md's text) added. ``reuse`` keeps run folders
    that already hold a ``summary.json``; ``force`` replaces earlier runs."""
    import concurrent.futures

    paths = [pathlib.Path(configs)] if isinstance(configs, (str, os.PathLike)) else [pathlib.Path(c) for c in configs]
    if not paths or seeds < 1 or jobs < 1:
        raise ValueError("a study needs at least one config, seeds >= 1 and jobs >= 1")
    out = pathlib.Path(out)
    # Every config is read and checked (with the overrides) before anything trains, as `trustrl
    # study` does: a typo fails at once with the key named, not once per seed after other runs.
    texts = {}
    for p in paths:
        try:
            texts[p] = p.read_text()
        except OSError as e:
            raise ValueError(f"cannot read {p}: {e}") from None
        try:
            _trustrl.check_config(texts[p], _overrides(overrides))
        except ValueError as e:
            raise ValueError(f"{p}: {e}") from None
    grid = [(p, p.stem, s, out / f"{p.stem}-s{s}") for p in paths for s in range(seeds)]
    todo = [g for g in grid if not (reuse and (g[3] / "summary.json").exists())]
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [
            pool.submit(_train_toml, texts[p], name, seed=s, out=d, overrides=overrides, resume=False, force=force,
                        progress=None)
            for p, name, s, d in todo
        ]
        errors = [f"{g[1]} seed {g[2]}: {f.exception()}" for g, f in zip(todo, futures) if f.exception() is not None]
    if errors:
        raise RuntimeError(f"{len(errors)} run(s) failed: " + "; ".join(errors))
    return report(((name, s, d) for _, name, s, d in grid), out=out, cost_limit=cost_limit, episodes=episodes,
                  bootstrap_reps=bootstrap_reps, bootstrap_seed=bootstrap_seed)


def report(
    runs: Iterable[tuple[str, int, Union[str, os.PathLike]]],
    *,
    out: Union[str, os.PathLike],
    cost_limit: float = 25.0,
    episodes: Optional[int] = None,
    bootstrap_reps: Optional[int] = None,
    bootstrap_seed: int = 0,
) -> dict:
    """The study report (``study.md``, ``study.json``, plots) of finished runs given as
    ``(config name, seed, run folder)``, written into ``out``; what ``study`` and the Ray sweep end
    with. Returns ``study.json`` as a dict with ``table`` added."""
    runs = [(str(n), int(s), os.fspath(d)) for n, s, d in runs]
    table = _trustrl.study_report(runs, os.fspath(out), float(cost_limit), episodes, bootstrap_reps, int(bootstrap_seed))
    result = json.loads((pathlib.Path(out) / "study.json").read_text())
    result["table"] = table
    return result


class Policy:
    """An exported policy (a run folder, or a folder written by ``trustrl export``):
    ``act(obs)`` gives the deterministic actions for one observation or a batch of them."""

    def __init__(self, path: Union[str, os.PathLike]) -> None:
        self._policy = _trustrl.Policy(os.fspath(path))
        self.obs_dim: int = self._policy.obs_dim

    def act(self, obs):
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if x.shape[-1:] != (self.obs_dim,) or x.ndim not in (1, 2):
            raise ValueError(f"observations of shape ({self.obs_dim},) or (n, {self.obs_dim}) expected, got {x.shape}")
        discrete, raw = self._policy.act(np.ascontiguousarray(x.reshape(-1, self.obs_dim)).tobytes())
        if discrete:
            a = np.frombuffer(raw, dtype=np.int64).copy()
            return int(a[0]) if single else a
        a = np.frombuffer(raw, dtype=np.float32).reshape(x.reshape(-1, self.obs_dim).shape[0], -1).copy()
        return a[0] if single else a


def load_policy(path: Union[str, os.PathLike]) -> Policy:
    """The exported policy of a run folder (``policy.json`` + ``policy.safetensors``)."""
    return Policy(path)


def _register() -> None:
    for env_id, _limit, _description in _trustrl.registered():
        name = f"trustrl/{env_id}"
        if name not in gym.registry:
            # trustrl applies its own time limit: Gymnasium's TimeLimit would count twice.
            gym.register(
                id=name,
                entry_point=TrustrlEnv,
                vector_entry_point=make_vec,
                kwargs={"spec": env_id},
            )


_register()
