#!/usr/bin/env bash
# Issue 15's adversary experiment: RARL (configs/robust/rarl-pendulum.toml, an adversary torque of
# at most 0.6 N·m) against plain PPO for the same 400k steps (configs/robust/ppo-pendulum-long.toml)
# on Pendulum-v1 over SEEDS seeds, then `trustrl stress` of all the exported policies over a mass
# sweep (m × 0.5 … 2.5) and over disturbance-strength sweeps (random pushes of 0 … 1 × 2 N·m,
# 50 episodes per cell) with pushes held 1 (white noise), 10 and 50 steps, and
# benches/rarl_summary.py: per sweep the IQM of every run's worst cell, normalized as
# (R − R_random) / (R_nominal − R_random) (R_random −1229.2, printed by the delay_table example;
# R_nominal PPO's nominal IQM), and RARL / PPO with a bootstrap interval.
# Usage: SEEDS=10 JOBS=2 OUT=runs/rarl-pendulum bash benches/rarl_pendulum.sh
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${SEEDS:-10}
jobs=${JOBS:-2}
out=${OUT:-runs/rarl-pendulum}
cargo build --release -q -p trustrl-cli
bin=target/release/trustrl
grep -m1 "model name" /proc/cpuinfo | sed 's/.*: /cpu: /'
"$bin" study configs/robust/rarl-pendulum.toml configs/robust/ppo-pendulum-long.toml --seeds "$seeds" --jobs "$jobs" \
  --out "$out/study" --reuse
runs=("$out"/study/*-s[0-9]*)
"$bin" stress "${runs[@]}" --axis m=0.5:2.5:9 --episodes 50 --out "$out/stress-mass" --force
for d in 1 10 50; do
  "$bin" stress "${runs[@]}" --axis disturbance=0:1:6 --disturbance-duration "$d" --episodes 50 \
    --out "$out/stress-push$d" --force
done
python3 benches/rarl_summary.py -1229.2 rarl-pendulum ppo-pendulum-long \
  "$out/stress-mass/stress.json" "$out"/stress-push{1,10,50}/stress.json
