"""trustrl environments in Stable-Baselines3 (issue 16, point 5): SB3's own environment checker on
every registered trustrl environment, then SB3's PPO with the rl-zoo CartPole-v1 hyperparameters
trained on `gymnasium.make("trustrl/CartPole-v1")` and evaluated over 20 episodes.

Needs the package (`pip install .`) and stable-baselines3 in the same environment:
    python examples/python/sb3_interop.py [--steps 100000] [--seed 0]
"""

import argparse
import time
import warnings

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import trustrl


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    failed = []
    for env_id in trustrl.registered():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                check_env(trustrl.make(env_id), warn=False)
        except Exception as e:  # report every environment, then fail
            failed.append(f"{env_id}: {type(e).__name__}: {e}")
    print(f"SB3 check_env: {len(trustrl.registered()) - len(failed)} of {len(trustrl.registered())} environments pass")
    for f in failed:
        print("  FAILED", f)
    # rl-baselines3-zoo ppo.yml, CartPole-v1.
    env = make_vec_env("trustrl/CartPole-v1", n_envs=8, seed=a.seed)
    model = PPO(
        "MlpPolicy", env, n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20,
        ent_coef=0.0, learning_rate=lambda f: 1e-3 * f, clip_range=lambda f: 0.2 * f, seed=a.seed, verbose=0,
    )
    t = time.perf_counter()
    model.learn(total_timesteps=a.steps)
    wall = time.perf_counter() - t
    mean, std = evaluate_policy(model, gym.make("trustrl/CartPole-v1"), n_eval_episodes=20, deterministic=True)
    print(f"SB3 PPO on trustrl/CartPole-v1: {a.steps} steps in {wall:.1f} s, eval return {mean:.1f} ± {std:.1f} (20 episodes)")
    if failed or mean < 475:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
