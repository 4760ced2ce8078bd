"""Issue 16, point 5: RLlib's PPO (new API stack) trains on a trustrl vector environment.

Usage (a virtual environment with the package, torch and ``pip install "ray[rllib]"``):
    python examples/python/rllib_ppo.py [--target 450] [--max-seconds 600]

The environment is registered with ``ray.tune.registry.register_env``; its creator returns
``trustrl.make_vec("CartPole-v1", num_envs)`` when RLlib asks for a vector (the EnvRunner's
``gym_env_vectorize_mode="vector_entry_point"``: the copies are stepped in Rust, with Gymnasium's
NEXT_STEP autoreset, which RLlib's SingleAgentEnvRunner follows), and ``trustrl.make`` otherwise.
Hyperparameters are RLlib's tuned CartPole example (``tuned_examples/ppo/cartpole_ppo.py``).
Trains until the mean episode return of the EnvRunner reaches ``--target``.
"""

import argparse
import time

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.tune.registry import register_env

import trustrl


def creator(ctx):
    n = ctx.get("num_envs")
    return trustrl.make_vec("CartPole-v1", n) if n else trustrl.make("CartPole-v1")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--target", type=float, default=450.0)
    p.add_argument("--max-seconds", type=float, default=600.0)
    a = p.parse_args()
    register_env("trustrl-cartpole", creator)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    config = (
        PPOConfig()
        .environment("trustrl-cartpole")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=8, gym_env_vectorize_mode="vector_entry_point")
        .training(lr=0.0003, num_epochs=6, vf_loss_coeff=0.01)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[32], fcnet_activation="linear", vf_share_layers=True))
        .debugging(seed=0)
    )
    algo = config.build_algo()
    env = algo.env_runner.env.unwrapped
    print(f"EnvRunner env: {type(env).__module__}.{type(env).__name__} with {env.num_envs} copies")
    t0, ret, it = time.perf_counter(), float("nan"), 0
    while time.perf_counter() - t0 < a.max_seconds:
        r = algo.train()
        it += 1
        ret = r["env_runners"].get("episode_return_mean", float("nan"))
        steps = r["env_runners"].get("num_env_steps_sampled_lifetime", 0)
        print(f"iter {it}: {steps} env steps, episode_return_mean {ret:.1f}, {time.perf_counter() - t0:.0f} s", flush=True)
        if ret >= a.target:
            break
    algo.stop()
    ray.shutdown()
    ok = ret >= a.target
    print(f"{'reached' if ok else 'did NOT reach'} {a.target} in {time.perf_counter() - t0:.0f} s ({it} iterations)")
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()
