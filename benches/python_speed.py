"""Issue 16, point 7: trustrl's CartPole-v1 from Python against Gymnasium's, both in this sitting.

Usage (in a virtual environment with the package installed by `pip install .` and gymnasium):
    python benches/python_speed.py [--steps 200000] [--vec-steps 2000]

Prints steps per second and the ratio for (1) one step per call, trustrl.make against
gymnasium.make(...).unwrapped (no checker wrappers on either side), and (2) the vector
environments at 64 and 512 copies: trustrl.make_vec against Gymnasium's NumPy-vectorized
CartPoleVectorEnv (gymnasium.make_vec(..., vectorization_mode="vector_entry_point")), every copy
pushed right each step (autoresets included), trustrl with copy=True (fresh arrays, as Gymnasium
returns) and copy=False (its preallocated buffers), on 1 and 2 threads. Targets: >= 2x and >= 5x.
"""

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

import trustrl


def single(env, steps):
    env.reset(seed=0)
    t = time.perf_counter()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(i & 1)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t)


def vector(env, n, steps):
    env.reset(seed=0)
    a = np.ones(n, dtype=np.int64)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    return n * steps / (time.perf_counter() - t)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--vec-steps", type=int, default=2000)
    a = p.parse_args()
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
    print(f"cpu: {cpu}; python {platform.python_version()}; gymnasium {gym.__version__}; trustrl {trustrl.__version__}")
    g, t = single(gym.make("CartPole-v1").unwrapped, a.steps), single(trustrl.make("CartPole-v1"), a.steps)
    print(f"one step per call: gymnasium {g:,.0f} steps/s, trustrl {t:,.0f} steps/s, ratio {t / g:.2f}")
    for n in (64, 512):
        gv = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
        g = vector(gv, n, a.vec_steps)
        for threads in (1, 2):
            for copy in (True, False):
                t = vector(trustrl.make_vec("CartPole-v1", n, threads=threads, copy=copy), n, a.vec_steps)
                print(
                    f"vector, {n} copies: gymnasium {g:,.0f} steps/s, trustrl (threads={threads}, copy={copy}) "
                    f"{t:,.0f} steps/s, ratio {t / g:.2f}"
                )


if __name__ == "__main__":
    main()
