"""Stable-Baselines3 and trustrl side by side: PPO CartPole-v1 (100k), DQN CartPole-v1 (50k) and SAC
Pendulum-v1 (20k), rl-zoo hyperparameters on both sides (configs/*.toml, benches/sb3_reference.py),
on this machine, in one sitting, and the ratio to SB3's faster torch thread setting.

    .venv-sb3/bin/python benches/vs_sb3.py [ppo-cartpole dqn-cartpole sac-pendulum] [--repeats N]

Each repeat runs SB3 on 1 torch thread, SB3 on 2, then trustrl (the release binary, built first), so
that a slow phase of a shared machine hits both sides. SB3's time is `learn()` alone (its zoo
EvalCallback is off); trustrl's is the whole `trustrl train` wall-clock up to the final evaluation
(`train_wall_clock_s`), which includes its periodic evaluations (DQN and SAC every 5k steps) and
writing the run folder. Medians over the repeats (trustrl runs `--trustrl-repeats` times per repeat); the ratio is SB3's
faster median over trustrl's.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)


def sb3_seconds(name, seed, threads):
    """Runs one SB3 `learn` in a fresh process (torch's thread pool is fixed per process)."""
    code = (
        "import sys, time, torch; sys.path.insert(0, %r); import sb3_reference as r; "
        "torch.set_num_threads(%d); m, n = r.RUNS[%r](%d); t = time.perf_counter(); "
        "m.learn(total_timesteps=n); print(time.perf_counter() - t)" % (HERE, threads, name, seed)
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def trustrl_seconds(binary, name, seed):
    with tempfile.TemporaryDirectory() as d:
        run = os.path.join(d, "run")
        subprocess.run([binary, "train", os.path.join(ROOT, "configs", name + ".toml"), "--seed", str(seed),
                        "--out", run], check=True, capture_output=True)
        s = json.load(open(os.path.join(run, "summary.json")))
        return s["train_wall_clock_s"], s["eval_mean_return"]


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="*", default=["ppo-cartpole", "dqn-cartpole", "sac-pendulum"])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--trustrl-repeats", type=int, default=3, help="trustrl runs per repeat (they are short)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trustrl", default=os.path.join(ROOT, "target", "release", "trustrl"))
    a = ap.parse_args()
    if a.trustrl == os.path.join(ROOT, "target", "release", "trustrl"):
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "trustrl-cli"], cwd=ROOT, check=True)
    rows = []
    for name in a.runs:
        times = {"sb3 1 thread": [], "sb3 2 threads": [], "trustrl": []}
        for _ in range(a.repeats):
            times["sb3 1 thread"].append(sb3_seconds(name, a.seed, 1))
            times["sb3 2 threads"].append(sb3_seconds(name, a.seed, 2))
            for _ in range(a.trustrl_repeats):
                t, ret = trustrl_seconds(a.trustrl, name, a.seed)
                times["trustrl"].append(t)
            print(f"{name}: sb3 1t {times['sb3 1 thread'][-1]:.2f} s, 2t {times['sb3 2 threads'][-1]:.2f} s, "
                  f"trustrl {t:.2f} s (eval {ret:.1f})", flush=True)
        med = {k: statistics.median(v) for k, v in times.items()}
        best = min(med["sb3 1 thread"], med["sb3 2 threads"])
        rows.append((name, med, best / med["trustrl"]))
    print(f"\n{'run':<14} {'sb3 1 thread':>13} {'sb3 2 threads':>14} {'trustrl':>9} {'ratio':>7}")
    for name, med, ratio in rows:
        print(f"{name:<14} {med['sb3 1 thread']:>11.2f} s {med['sb3 2 threads']:>12.2f} s "
              f"{med['trustrl']:>7.2f} s {ratio:>6.1f}x")
    print(f"(SB3: median of {a.repeats}, trustrl: of {a.repeats * a.trustrl_repeats}; ratio = SB3's faster setting / trustrl; {time.strftime('%Y-%m-%d %H:%M')})")
