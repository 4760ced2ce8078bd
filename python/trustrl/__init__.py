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
__all__ = ["Policy", "TrustrlEnv", "TrustrlVectorEnv", "load_policy", "make", "make_vec", "registered", "train"]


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
    """A trustrl environment behind Gymnasium's ``Env`` contract (see the module docs)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, spec: Union[str, dict] = "CartPole-v1", render_mode: Optional[str] = None, **params: float) -> None:
        # Accepted because Gymnasium and SB3 pass it (SB3's make_vec_env asks for "rgb_array");
        # rendering itself is not implemented yet, and render() says so.
        self.render_mode = render_mode
        self._env = _trustrl.Env(json.dumps(_spec_dict(spec, params)))
        self.observation_space = _space(self._env.observation_space())
        self.action_space = _space(self._env.action_space())
        self._obs_shape = self.observation_space.shape or ()
        self._discrete_obs = isinstance(self.observation_space, spaces.Discrete)

    @property
    def trustrl_spec(self) -> str:
        """The spec as trustrl prints it, e.g. ``Pendulum-v1 {action_delay}``."""
        return self._env.spec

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

    def render(self):
        raise NotImplementedError(f"{self.trustrl_spec}: trustrl does not render yet (issue 16)")

    def close(self) -> None:
        self._env.close()
        super().close()


class TrustrlVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of one trustrl environment stepped in Rust as a batch (the GIL released),
    on ``threads`` threads. Autoreset is Gymnasium 1.x's NEXT_STEP (``metadata["autoreset_mode"]``):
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
            self._act_dtype, self._act_shape = np.int64, (n,)
        else:
            self._act_dtype, self._act_shape = np.float32, (n, *self.single_action_space.shape)

    @property
    def trustrl_spec(self) -> str:
        return self._envs.spec

    def _results(self):
        c = np.copy if self._copy else (lambda a: a)
        term, trunc, catastrophe, success = self._flags
        infos = {
            "cost": c(self._costs),
            "_cost": self._mask,
            "catastrophe": c(catastrophe),
            "_catastrophe": self._mask,
            "success": c(success),
            "_success": self._mask,
        }
        return c(self._obs), c(self._rewards), c(term), c(trunc), infos

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be an int >= 0 (copy i gets seed + i), got {seed!r}")
        self._envs.reset_into(None if seed is None else int(seed), self._out)
        obs, _, _, _, infos = self._results()
        return obs, infos

    def step(self, actions):
        discrete = isinstance(self.single_action_space, spaces.Discrete)
        a = _checked(self.trustrl_spec, actions, self._act_shape, integer=discrete)
        a = np.ascontiguousarray(a, dtype=self._act_dtype)
        self._envs.step_into(a.ctypes.data, a.nbytes, self._out)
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
    if isinstance(overrides, Mapping):
        sets = [f"{k}={_toml_value(v)}" for k, v in overrides.items()]
    else:
        sets = [str(o) for o in overrides]
    if seed is not None:
        sets.append(f"seed={int(seed)}")
    run_dir = None if out is None else os.fspath(out)
    summary = _trustrl.train(text, path.stem, run_dir, sets, resume, force, progress)
    return json.loads(summary)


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


def _vector_entry_point(
    spec: Union[str, dict], num_envs: int = 1, threads: int = 1, copy: bool = True, **params: float
):
    return TrustrlVectorEnv(spec, num_envs, threads, copy, **params)


def _register() -> None:
    for env_id, _limit, _description in _trustrl.registered():
        name = f"trustrl/{env_id}"
        if name not in gym.registry:
            # trustrl applies its own time limit: Gymnasium's TimeLimit would count twice.
            gym.register(
                id=name,
                entry_point=TrustrlEnv,
                vector_entry_point=_vector_entry_point,
                kwargs={"spec": env_id},
            )


_register()
