"""The Gymnasium contract of every trustrl environment from Python, seeding, and bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import trustrl

IDS = trustrl.registered()


def test_every_registered_environment_is_there():
    assert {"CartPole-v1", "Pendulum-v1", "SafetyPointGoal1-v0", "CarFollowing-v0"} <= set(IDS)
    assert len(IDS) >= 20


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_passes(env_id):
    env = trustrl.make(env_id)
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_make_and_a_seeded_episode_repeats(env_id):
    def episode(seed):
        env = gym.make(f"trustrl/{env_id}")
        env.action_space.seed(seed)
        obs, info = env.reset(seed=seed)
        trace = [np.asarray(obs, dtype=np.float64).copy()]
        costs = []
        for _ in range(50):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
            assert isinstance(info["cost"], float)
            trace.append(np.asarray(obs, dtype=np.float64).copy())
            costs.append(info["cost"])
            if terminated or truncated:
                break
        env.close()
        return np.concatenate([t.ravel() for t in trace]), costs

    a, b = episode(3), episode(3)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]
    others = [episode(s)[0] for s in range(4, 12)]
    assert any(o.shape != a[0].shape or not np.array_equal(o, a[0]) for o in others), "other seeds, other episodes"


def test_observations_are_float32_and_spaces_match():
    env = trustrl.make("Pendulum-v1")
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (3,)
    assert env.action_space == gym.spaces.Box(-2.0, 2.0, (1,), np.float32)


def test_parameters_and_specs_from_python():
    heavy = trustrl.make("CartPole-v1", masspole=1.0)
    light = trustrl.make("CartPole-v1")
    for env in (heavy, light):
        env.reset(seed=0)
    assert not np.array_equal(heavy.step(1)[0], light.step(1)[0]), "the heavier pole moves otherwise"
    delayed = trustrl.make({"id": "Pendulum-v1", "wrappers": [{"kind": "action_delay", "steps": 2, "augment": True}]})
    assert delayed.observation_space.shape == (5,), "the augmented state carries the 2 actions in flight"
    assert "action_delay" in delayed.trustrl_spec


@pytest.mark.parametrize(
    "make, says",
    [
        (lambda: trustrl.make("NoSuchEnv-v0"), "NoSuchEnv-v0"),
        (lambda: trustrl.make("CartPole-v1", mass_pole=1.0), "mass_pole"),
        (lambda: trustrl.make({"id": "Pendulum-v1", "wrappers": [{"kind": "no_such_wrapper"}]}), "no_such_wrapper"),
    ],
)
def test_bad_specs_raise_value_error_with_the_rust_message(make, says):
    with pytest.raises(ValueError, match=says):
        make()


def test_bad_actions_and_misuse_raise_clear_exceptions():
    cart = trustrl.make("CartPole-v1")
    with pytest.raises(RuntimeError, match="before reset"):
        cart.step(0)
    cart.reset(seed=0)
    for bad in (2, -1, 0.5, [0, 1], "left"):
        with pytest.raises(ValueError):
            cart.step(bad)
    pend = trustrl.make("Pendulum-v1")
    pend.reset(seed=0)
    for bad in ([np.nan], [0.1, 0.2], "x", [[0.1]]):
        with pytest.raises(ValueError):
            pend.step(bad)
    pend.step(np.array([0.5], dtype=np.float32))  # still usable after refused actions
    pend.close()
    with pytest.raises(RuntimeError, match="closed"):
        pend.reset()
    with pytest.raises(RuntimeError, match="closed"):
        pend.step([0.0])


def test_stepping_after_the_end_needs_a_reset():
    env = trustrl.make("CartPole-v1")
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(0)
        done = terminated or truncated
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset()
    env.step(0)


def _flat(obs):
    return [float(x) for x in np.asarray(obs, dtype=np.float64).ravel()]


def test_the_same_seed_gives_the_rust_trajectories():
    """python/tests/data/trajectories.json is checked against the Rust environments by
    crates/trustrl-learn/tests/python_fixture.rs; here the same seeds and actions from Python."""
    import json
    import pathlib

    cases = json.loads((pathlib.Path(__file__).parent / "data" / "trajectories.json").read_text())
    assert len(cases) >= 8
    for case in cases:
        env = trustrl.make(case["spec"])
        obs, _ = env.reset(seed=case["seed"])
        assert _flat(obs) == case["reset_obs"], case["spec"]
        for t, (action, want) in enumerate(zip(case["actions"], case["steps"])):
            obs, reward, terminated, truncated, info = env.step(action)
            got = (_flat(obs), reward, info["cost"], terminated, truncated)
            assert got == (want["obs"], want["reward"], want["cost"], want["terminated"], want["truncated"]), (
                case["spec"],
                t,
            )
        env.close()
