#!/usr/bin/env bash
# Whether a change keeps every shipped config's results bit for bit: trains each config for a short
# budget (a whole number of PPO rollouts, ~12k steps) with the binary built from BASE_REV and with
# the working tree's, same seed, and compares metrics.csv (every column both have, but the
# wall-clock rate), evaluations.csv and the exported policy bytes.
# Usage: bash benches/same_results.sh [BASE_REV] [CONFIG...]   (default: HEAD~1, every config)
# BASE_BIN=path/to/trustrl uses that binary as the base instead of building BASE_REV.
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:-HEAD~1}
shift || true
configs=("$@")
[ ${#configs[@]} -eq 0 ] && configs=(configs/*.toml)
scratch=$(mktemp -d)
trap 'git worktree remove --force "$scratch/src" >/dev/null 2>&1 || true; rm -rf "$scratch"' EXIT
if [ -z "${BASE_BIN:-}" ]; then
  git worktree add --detach "$scratch/src" "$base" >/dev/null
  (cd "$scratch/src" && cargo build --release -q -p trustrl-cli)
fi
cargo build --release -q -p trustrl-cli
for c in "${configs[@]}"; do
  n=$(basename "$c" .toml)
  steps=$(python3 - "$c" <<'PY'
import sys, tomllib
c = tomllib.load(open(sys.argv[1], 'rb'))
algo = c['algo']
if algo in ('ppo', 'ppo_lag', 'ppo_pid_lag', 'rcpo', 'a2c'):
    sec = c.get('a2c' if algo == 'a2c' else 'ppo', {})
    m = sec.get('n_envs', 1) * sec.get('n_steps', 5 if algo == 'a2c' else 2048)
    print(m * max(1, -(-12000 // m)))
else:
    print(12000)
PY
)
  for side in base new; do
    bin=target/release/trustrl
    [ $side = base ] && bin="${BASE_BIN:-$scratch/src/target/release/trustrl}"
    "$bin" train "$c" --out "$scratch/out/$side/$n" --set total_timesteps="$steps" --set eval_freq=4000 \
      --set checkpoint_freq=0 >/dev/null 2>&1
  done
done
python3 - "$scratch/out" <<'PY'
import csv, os, sys
root = sys.argv[1]
differing = 0
for name in sorted(os.listdir(f"{root}/base")):
    a, b = f"{root}/base/{name}", f"{root}/new/{name}"
    ra, rb = list(csv.DictReader(open(f"{a}/metrics.csv"))), list(csv.DictReader(open(f"{b}/metrics.csv")))
    cols = [k for k in ra[0] if k in rb[0] and k != "steps_per_s"]
    diff = [k for k in cols if [r[k] for r in ra] != [r[k] for r in rb]]
    same_evals = open(f"{a}/evaluations.csv").read() == open(f"{b}/evaluations.csv").read()
    pol = lambda d: open(f"{d}/policy.safetensors", "rb").read() if os.path.exists(f"{d}/policy.safetensors") else b""
    ok = not diff and same_evals and pol(a) == pol(b)
    differing += not ok
    print(f"{name:28s} {len(ra):6d} rows, {len(cols):2d} shared columns: {'identical' if ok else 'DIFFERENT ' + str(diff)}")
print(f"{differing} of {len(os.listdir(f'{root}/base'))} configs differ")
PY
