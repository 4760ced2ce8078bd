"""Training and exported policies from Python: trustrl.train and trustrl.load_policy."""

import pathlib

import numpy as np
import pytest

import trustrl

CONFIGS = pathlib.Path(__file__).resolve().parents[2] / "configs"


def test_train_ppo_cartpole_to_500_and_act_with_its_policy(tmp_path):
    rows = []
    summary = trustrl.train(CONFIGS / "ppo-cartpole.toml", seed=0, out=tmp_path / "run", progress=lambda *a: rows.append(a))
    assert summary["algo"] == "ppo" and summary["env_steps"] >= 100_000
    assert summary["eval_mean_return"] >= 475.0, summary
    assert rows and rows[-1][0] >= 100_000 and rows[-1][1] == summary["env_steps"]
    policy = trustrl.load_policy(tmp_path / "run")
    env = trustrl.make("CartPole-v1")
    obs, _ = env.reset(seed=123)
    total, done = 0.0, False
    while not done:
        action = policy.act(obs)
        assert isinstance(action, int)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, done = total + reward, terminated or truncated
    assert total >= 475.0
    batch = policy.act(np.zeros((5, 4), dtype=np.float32))
    assert batch.shape == (5,) and batch.dtype == np.int64


def test_a_continuous_policy_gives_float32_actions(tmp_path):
    trustrl.train(CONFIGS / "sac-pendulum-fast.toml", out=tmp_path / "sac", overrides={"total_timesteps": 300, "sac.learning_starts": 100})
    policy = trustrl.load_policy(tmp_path / "sac")
    a = policy.act(np.zeros((4, 3)))
    assert a.shape == (4, 1) and a.dtype == np.float32 and np.all(np.abs(a) <= 2.0)
    assert policy.act(np.zeros(3)).shape == (1,)


def test_same_seed_same_run(tmp_path):
    kw = dict(seed=3, overrides=["total_timesteps=2048"])
    a = trustrl.train(CONFIGS / "ppo-cartpole.toml", out=tmp_path / "a", **kw)
    b = trustrl.train(CONFIGS / "ppo-cartpole.toml", out=tmp_path / "b", **kw)
    assert a["eval_mean_return"] == b["eval_mean_return"]
    assert (tmp_path / "a" / "policy.safetensors").read_bytes() == (tmp_path / "b" / "policy.safetensors").read_bytes()


def test_bad_training_input_raises_clear_errors(tmp_path):
    cfg = CONFIGS / "ppo-cartpole.toml"
    with pytest.raises(ValueError, match="no_such_key"):
        trustrl.train(cfg, out=tmp_path / "x", overrides={"ppo.no_such_key": 1})
    with pytest.raises(ValueError, match="cannot read"):
        trustrl.train(tmp_path / "missing.toml", out=tmp_path / "y")
    trustrl.train(cfg, out=tmp_path / "z", overrides={"total_timesteps": 1024})
    with pytest.raises(ValueError, match="resume|force"):
        trustrl.train(cfg, out=tmp_path / "z", overrides={"total_timesteps": 1024})
    with pytest.raises(ValueError):
        trustrl.load_policy(tmp_path / "nothing-here")
    policy = trustrl.load_policy(tmp_path / "z")
    for bad in (np.zeros(3), np.zeros((2, 5)), np.array([np.nan, 0, 0, 0])):
        with pytest.raises(ValueError):
            policy.act(bad)


def test_the_default_run_folder_is_the_clis(tmp_path, monkeypatch):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text((CONFIGS / "ppo-cartpole.toml").read_text() + "\n")
    monkeypatch.chdir(tmp_path)
    trustrl.train(cfg, seed=5, overrides={"total_timesteps": 1024})
    assert (tmp_path / "runs" / "tiny-s5" / "summary.json").exists()
    with pytest.raises(ValueError, match="config"):
        bad = tmp_path / "bad.toml"
        bad.write_text("algo = [\n")
        trustrl.train(bad)
