#!/usr/bin/env bash
# Issue 15's CarFollowing experiment: SAC-Lag delay-aware (configs/robust/carfollowing-aware.toml,
# the commands in flight observed) against delay-blind (carfollowing-blind.toml, nothing else
# changed) at the default 0.4 s brake delay, SEEDS seeds each, then every exported policy over
# 1000 deterministic episodes (the car_following_eval example: collisions, mean cost, return).
# Usage: SEEDS=10 JOBS=2 OUT=runs/car-following bash benches/car_following.sh [study options]
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${SEEDS:-10}
jobs=${JOBS:-2}
out=${OUT:-runs/car-following}
cargo build --release -q -p trustrl-cli
cargo build --release -q -p trustrl-learn --example car_following_eval
grep -m1 "model name" /proc/cpuinfo | sed 's/.*: /cpu: /'
target/release/trustrl study configs/robust/carfollowing-aware.toml configs/robust/carfollowing-blind.toml \
  --seeds "$seeds" --jobs "$jobs" --cost-limit 2 --out "$out" "$@"
for run in "$out"/carfollowing-*-s[0-9]*; do
  echo "== $(basename "$run")"
  target/release/examples/car_following_eval "$run" 1000 | grep -E "collisions|cost:|return:"
done
