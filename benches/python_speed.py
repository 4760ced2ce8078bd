"""Issue 16, point 7: trustrl's CartPole-v1 from Python against Gymnasium's, both in this sitting.

Usage (in a virtual environment with the package installed by `pip install .` and gymnasium):
    python benches/python_speed.py [--steps 200000] [--vec-steps 2000] [--repeats 5]

Prints steps per second and the ratio for (1) one step per call, trustrl.make against
gymnasium.make(...).unwrapped (no checker wrappers on either side), and (2) the vector
environments at 64 and 512 copies: trustrl.make_vec against Gymnasium's NumPy-vectorized
CartPoleVectorEnv (gymnasium.make_vec(..., vectorization_mode="vector_entry_point")), every copy
pushed right each step (autoresets included), trustrl with copy=True (fresh arrays, as Gymnasium
returns) and copy=False (its preallocated buffers). Targets: >= 2x and >= 5x. Both sides are
vectorized CartPoles: Gymnasium's NumPy CartPoleVectorEnv, and trustrl's CartPoleVec kernel, which
make_vec uses for a bare CartPole-v1 (bit for bit the general vector's results). Where EnvPool is
installed (pip install envpool), it is measured beside trustrl at both sizes too.
"""

import argparse
import os
import platform
import statistics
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


def vector(env, n, steps, dtype=np.int64):
    env.reset()  # EnvPool's reset takes no seed; the speed does not depend on it
    a = np.ones(n, dtype=dtype)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    return n * steps / (time.perf_counter() - t)


def row(label, gym_side, trustrl_side, repeats):
    """Both sides measured alternately `repeats` times (this machine's speed drifts within a
    sitting); prints the medians and the median of the per-repeat ratios."""
    gs, ts = [], []
    for _ in range(repeats):
        gs.append(gym_side())
        ts.append(trustrl_side())
    ratios = [t / g for g, t in zip(gs, ts)]
    other = "envpool" if "EnvPool" in label else "gymnasium"
    print(
        f"{label}: {other} {statistics.median(gs):,.0f} steps/s, trustrl {statistics.median(ts):,.0f} steps/s, "
        f"ratio {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max {max(ratios):.2f}, {repeats} repeats)"
    )


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--vec-steps", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
    print(f"cpu: {cpu}; python {platform.python_version()}; gymnasium {gym.__version__}; trustrl {trustrl.__version__}")
    genv, tenv = gym.make("CartPole-v1").unwrapped, trustrl.make("CartPole-v1")
    row("one step per call", lambda: single(genv, a.steps), lambda: single(tenv, a.steps), a.repeats)
    try:
        import envpool
    except ImportError:
        envpool = None
        print("envpool: not installed (pip install envpool), its rows are left out")
    for n in (64, 512):
        gv = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
        for copy in (True, False):
            tv = trustrl.make_vec("CartPole-v1", n, copy=copy)
            row(f"vector, {n} copies, copy={copy}", lambda: vector(gv, n, a.vec_steps), lambda: vector(tv, n, a.vec_steps), a.repeats)
        if envpool is not None:
            # EnvPool's synchronous mode (batch = all copies) on every core; its arrays are fresh.
            ev = envpool.make("CartPole-v1", env_type="gymnasium", num_envs=n, batch_size=n, num_threads=os.cpu_count(), seed=0)
            tv = trustrl.make_vec("CartPole-v1", n, copy=True)
            row(f"  EnvPool {envpool.__version__} ({os.cpu_count()} threads) against trustrl copy=True, {n} copies",
                lambda: vector(ev, n, a.vec_steps, np.int32), lambda: vector(tv, n, a.vec_steps), a.repeats)


if __name__ == "__main__":
    main()
