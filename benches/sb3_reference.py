"""Re-measures Stable-Baselines3's wall-clock on this machine with the rl-zoo hyperparameters
(../shared/reference/sb3-zoo-hyperparameters.md), one torch thread (or `--threads N`), for comparison with trustrl.

    python3 -m venv .venv-sb3 && .venv-sb3/bin/pip install stable-baselines3==2.9.2 gymnasium==1.4.0
    .venv-sb3/bin/python benches/sb3_reference.py ppo-cartpole dqn-cartpole sac-pendulum --seeds 0

`benches/vs_sb3.py` runs these and trustrl side by side and prints the ratios.

Prints one line per run: wall-clock of `learn` (the training loop only) and the deterministic
evaluation mean over 10 episodes.
"""
import argparse
import time

import gymnasium as gym
import torch
from stable_baselines3 import DQN, PPO, SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy


def lin(v):
    return lambda progress_remaining: progress_remaining * v


RUNS = {
    "ppo-cartpole": lambda seed: (
        PPO("MlpPolicy", make_vec_env("CartPole-v1", n_envs=8, seed=seed), n_steps=32, batch_size=256,
            gae_lambda=0.8, gamma=0.98, n_epochs=20, ent_coef=0.0, learning_rate=lin(1e-3),
            clip_range=lin(0.2), seed=seed, device="cpu"),
        100_000,
    ),
    "dqn-cartpole": lambda seed: (
        DQN("MlpPolicy", "CartPole-v1", learning_rate=2.3e-3, batch_size=64, buffer_size=100_000,
            learning_starts=1000, gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
            exploration_fraction=0.16, exploration_final_eps=0.04, policy_kwargs=dict(net_arch=[256, 256]),
            seed=seed, device="cpu"),
        50_000,
    ),
    # sac.yml: Pendulum-v1 20k steps, learning_rate 1e-3, SB3's defaults else (256x256, batch 256,
    # buffer 1M, learning_starts 100, tau 0.005, gamma 0.99, automatic entropy).
    "sac-pendulum": lambda seed: (
        SAC("MlpPolicy", "Pendulum-v1", learning_rate=1e-3, seed=seed, device="cpu"),
        20_000,
    ),
}

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", choices=sorted(RUNS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    for name in a.runs:
        for seed in a.seeds:
            model, steps = RUNS[name](seed)
            t0 = time.perf_counter()
            model.learn(total_timesteps=steps)
            wall = time.perf_counter() - t0
            env = gym.make(model.env.envs[0].spec.id)
            mean, std = evaluate_policy(model, env, n_eval_episodes=10, deterministic=True)
            print(f"sb3 {name} seed {seed} threads {a.threads}: learn {wall:.1f} s, eval {mean:.1f} +- {std:.1f}",
                  flush=True)
