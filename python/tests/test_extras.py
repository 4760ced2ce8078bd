"""Physical parameters, rendering, the Safety-Gymnasium adapter, studies and sweep grids."""

import pathlib

import gymnasium as gym
import numpy as np
import pytest

import trustrl
from trustrl.sweep import variants

CONFIGS = pathlib.Path(__file__).resolve().parents[2] / "configs"


def test_physical_parameters_are_attributes_that_change_the_dynamics():
    env = gym.make("trustrl/CartPole-v1").unwrapped
    assert env.length == 0.5 and env.params["gravity"] == 9.8
    assert env.param_specs["length"]["min"] > 0.0 and "pole" in env.param_specs["length"]["doc"]

    def first_step(e):
        e.reset(seed=5)
        return e.step(1)[0]

    before = first_step(env)
    env.length = 1.5
    assert env.length == 1.5
    assert not np.array_equal(first_step(env), before), "a longer pole moves differently"
    ref = trustrl.make("CartPole-v1", length=1.5)
    assert np.array_equal(first_step(ref), first_step(env)), "the same as making it with length=1.5"
    with pytest.raises(ValueError, match="length"):
        env.length = -1.0
    with pytest.raises(ValueError, match="known"):
        env.set_params(no_such_param=1.0)
    with pytest.raises(AttributeError):
        env.no_such_attribute
    assert env.state.shape == (4,) and env.state.dtype == np.float64


def test_classic_environments_render_rgb_frames_and_others_say_they_do_not():
    env = trustrl.make("CartPole-v1")
    env.render_mode = "rgb_array"
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    for a in (1, 1, 1, 0, 1, 1):
        env.step(a)
    assert not np.array_equal(env.render(), frame), "the frame follows the state"
    made = gym.make("trustrl/Pendulum-v1", render_mode="rgb_array")
    made.reset(seed=0)
    assert made.render().shape == (500, 500, 3)
    assert made.unwrapped.metadata["render_modes"] == ["rgb_array"]
    taxi = trustrl.make("Taxi-v4", render_mode="rgb_array")
    assert taxi.metadata["render_modes"] == []
    taxi.reset(seed=0)
    with pytest.raises(NotImplementedError, match="classic"):
        taxi.render()
    with pytest.raises(ValueError, match="render_mode"):
        trustrl.make("CartPole-v1", render_mode="human")


def test_the_safety_gymnasium_adapter_returns_six_tuples():
    env = trustrl.make_safe("WaterTank-v0")
    env.reset(seed=0)
    costs = []
    for _ in range(200):
        obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(cost, float) and cost == info["cost"] and isinstance(reward, float)
        costs.append(cost)
        if terminated or truncated:
            env.reset()
    assert max(costs) > 0.0, "random valve settings overflow or empty the tank"
    venv = trustrl.make_safe("CartPole-v1", num_envs=3)
    venv.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = venv.step(np.ones(3, dtype=np.int64))
    assert obs.shape == (3, 4) and cost.shape == (3,) and reward.shape == (3,)


def test_a_study_from_python_writes_the_cli_report(tmp_path):
    result = trustrl.study(
        [CONFIGS / "ppo-cartpole.toml"], out=tmp_path, seeds=2, overrides={"total_timesteps": 5000}, bootstrap_reps=200
    )
    assert {"runs", "statistics", "table"} <= result.keys()
    assert [r["seed"] for r in result["runs"]] == [0, 1]
    for f in ("study.md", "study.json", "study.png"):
        assert (tmp_path / f).stat().st_size > 100, f
    assert "IQM" in result["table"]
    # Reused runs are not trained again; a folder without a run is a clear error.
    again = trustrl.study([CONFIGS / "ppo-cartpole.toml"], out=tmp_path, seeds=2, reuse=True, bootstrap_reps=200)
    assert again["runs"] == result["runs"]
    with pytest.raises((ValueError, RuntimeError), match="nothing"):
        trustrl.report([("x", 0, tmp_path / "nothing")], out=tmp_path / "r")


def test_sweep_grids_name_each_variant_by_its_values():
    assert variants("ppo", {}) == [("ppo", {})]
    grid = variants("ppo", {"ppo.learning_rate": [3e-4, 1e-3], "ppo.n_envs": [4]})
    assert grid == [
        ("ppo[ppo.learning_rate=0.0003,ppo.n_envs=4]", {"ppo.learning_rate": 3e-4, "ppo.n_envs": 4}),
        ("ppo[ppo.learning_rate=0.001,ppo.n_envs=4]", {"ppo.learning_rate": 1e-3, "ppo.n_envs": 4}),
    ]
    with pytest.raises(ValueError, match="no values"):
        variants("ppo", {"ppo.n_envs": []})


def test_bad_study_report_and_sweep_arguments_are_clear_errors(tmp_path, capsys):
    from trustrl.sweep import main

    with pytest.raises(ValueError, match="seeds"):
        trustrl.study([CONFIGS / "ppo-cartpole.toml"], out=tmp_path, seeds=0)
    with pytest.raises(ValueError, match="cannot read"):
        trustrl.study([tmp_path / "missing.toml"], out=tmp_path)
    with pytest.raises(ValueError, match="unknown field `n_envz`"):
        trustrl.study([CONFIGS / "ppo-cartpole.toml"], out=tmp_path / "typo", overrides={"ppo.n_envz": 4})
    assert not (tmp_path / "typo").exists(), "nothing trained"
    with pytest.raises(ValueError, match="at least one run"):
        trustrl.report([], out=tmp_path)
    with pytest.raises(ValueError, match="bootstrap_reps"):
        trustrl.report([("x", 0, tmp_path)], out=tmp_path, bootstrap_reps=0)
    with pytest.raises(ValueError, match="episodes"):
        trustrl.report([("x", 0, tmp_path)], out=tmp_path, episodes=0)
    # The sweep's command line refuses malformed --param / --set before starting Ray.
    for argv in (["--param", "ppo.learning_rate"], ["--set", "=1"], ["--param", "env=a/b"], ["--param", "ppo.n_envz=1,2"]):
        assert main([str(CONFIGS / "ppo-cartpole.toml"), "--out", str(tmp_path / "sw"), *argv]) == 2, argv
        assert "error:" in capsys.readouterr().err
    assert not (tmp_path / "sw").exists()
