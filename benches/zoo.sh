#!/usr/bin/env bash
# Runs every zoo config in configs/ over several seeds and prints a table: final deterministic
# evaluation (mean over the config's eval episodes), wall-clock and environment steps per second.
#
#   bash benches/zoo.sh                 # all configs, seeds 0..4
#   SEEDS="0 1" bash benches/zoo.sh configs/ppo-cartpole.toml
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-"0 1 2 3 4"}
CONFIGS=("$@")
[ ${#CONFIGS[@]} -gt 0 ] || CONFIGS=(configs/*.toml)
# TRUSTRL=path/to/trustrl runs a given binary (e.g. a copy, while you rebuild).
if [ -z "${TRUSTRL:-}" ]; then
  cargo build --release -q -p trustrl-cli
  TRUSTRL=target/release/trustrl
fi
OUT=${OUT:-$(mktemp -d)}
printf '%-28s %5s %12s %9s %10s\n' config seed eval_return wall_s steps/s
for cfg in "${CONFIGS[@]}"; do
  name=$(basename "$cfg" .toml)
  for s in $SEEDS; do
    "$TRUSTRL" train "$cfg" --seed "$s" --out "$OUT/$name-$s" >/dev/null 2>&1
    python3 - "$OUT/$name-$s/summary.json" "$name" "$s" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
print(f"{sys.argv[2]:<28} {sys.argv[3]:>5} {d['eval_mean_return']:>12.1f} {d['wall_clock_s']:>9.2f} {d['steps_per_s']:>10.0f}")
PY
  done
done
[ -n "${KEEP:-}" ] || rm -rf "$OUT"
