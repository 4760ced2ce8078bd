"""Issue 16, point 6: a trustrl sweep on a local Ray cluster, and a killed sweep resumed.

Usage (a virtual environment with the package and ``pip install "ray[tune]"``), from the repo root:
    python examples/python/ray_sweep.py [--seeds 5] [--num-cpus 2] [--out /tmp/trustrl-ray]

1. ``python -m trustrl.sweep configs/ppo-cartpole.toml --param ppo.learning_rate=3e-4,1e-3``
   over ``--seeds`` seeds, each (variant, seed) a Ray Tune trial with one CPU; prints the wall
   clock and the study table (interquartile means with bootstrap intervals, probabilities of
   improvement).
2. The same command for SAC on Pendulum-v1 (6,000 steps, a checkpoint every 1,000), killed with
   SIGKILL once its first checkpoints exist, then run again: the finished runs are kept and the
   others resume from their checkpoints. Each run's metrics.csv (but its steps_per_s column) and
   exported policy are then compared with the same seed trained without interruption: they must be
   identical.
"""

import argparse
import filecmp
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import trustrl


def sweep_cmd(config, out, seeds, num_cpus, *extra):
    return [sys.executable, "-m", "trustrl.sweep", config, "--out", str(out), "--seeds", str(seeds),
            "--num-cpus", str(num_cpus), *extra]


def without_speed(path):
    """metrics.csv's rows without the wall-clock column (the only one a resume may change)."""
    rows = [line.split(",") for line in path.read_text().splitlines()]
    keep = [i for i, name in enumerate(rows[0]) if name != "steps_per_s"]
    return [[r[i] for i in keep] for r in rows]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--num-cpus", type=int, default=2)
    p.add_argument("--out", default="/tmp/trustrl-ray")
    a = p.parse_args()
    root = pathlib.Path(a.out)
    shutil.rmtree(root, ignore_errors=True)

    out = root / "lr"
    t = time.perf_counter()
    cmd = sweep_cmd("configs/ppo-cartpole.toml", out, a.seeds, a.num_cpus, "--param", "ppo.learning_rate=3e-4,1e-3")
    print("$", " ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    print(f"sweep: {2 * a.seeds} trials in {time.perf_counter() - t:.1f} s on {a.num_cpus} CPUs")
    print((out / "study.md").read_text().split("IQM = ")[1].split("\n\n", 1)[1].split("\n\n")[0])

    out = root / "resume"
    sets = ["--set", "total_timesteps=6000", "--set", "checkpoint_freq=1000"]
    cmd = sweep_cmd("configs/sac-pendulum-fast.toml", out, 2, a.num_cpus, *sets)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    while not any(out.glob("*-s*/checkpoint.safetensors")):
        if proc.poll() is not None:
            sys.exit("the sweep ended before its first checkpoint: make total_timesteps larger")
        time.sleep(0.2)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = {d.name: sum(1 for _ in open(d / "metrics.csv")) - 1 for d in sorted(out.glob("*-s*")) if (d / "metrics.csv").exists()}
    print(f"killed the sweep (SIGKILL) with runs at {partial} metrics rows; running it again")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    same = True
    for seed in range(2):
        ref = root / "uninterrupted" / f"s{seed}"
        trustrl.train("configs/sac-pendulum-fast.toml", seed=seed, out=ref,
                      overrides={"total_timesteps": 6000, "checkpoint_freq": 1000})
        run = out / f"sac-pendulum-fast-s{seed}"
        checks = {
            "metrics.csv (all but steps_per_s)": without_speed(run / "metrics.csv") == without_speed(ref / "metrics.csv"),
            "policy.safetensors": filecmp.cmp(run / "policy.safetensors", ref / "policy.safetensors", shallow=False),
        }
        for what, ok in checks.items():
            same &= ok
            print(f"seed {seed} {what}: {'identical to' if ok else 'DIFFERS from'} the uninterrupted run")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
