#!/usr/bin/env bash
# The README's main job (PPO on CartPole-v1, configs/ppo-cartpole.toml) before and after a change,
# in the same sitting: builds BASE_REV (default: origin's main or HEAD~1) in a scratch worktree,
# then runs the two binaries alternately RUNS times and prints the median wall-clock of each and the
# ratio. Usage: bash benches/main_job.sh [BASE_REV] [RUNS]
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:-HEAD~1}
runs=${2:-5}
scratch=$(mktemp -d)
trap 'git worktree remove --force "$scratch/base" >/dev/null 2>&1 || true; rm -rf "$scratch"' EXIT
git worktree add --detach "$scratch/base" "$base" >/dev/null
echo "building $base and the working tree (release)..." >&2
(cd "$scratch/base" && cargo build --release -q -p trustrl-cli)
cargo build --release -q -p trustrl-cli
before="$scratch/base/target/release/trustrl"
after="target/release/trustrl"
grep -m1 "model name" /proc/cpuinfo | sed 's/.*: /cpu: /'
time_one() { # binary, out dir -> seconds
  local t0 t1
  t0=$(date +%s.%N)
  "$1" train configs/ppo-cartpole.toml --out "$2" >/dev/null 2>&1
  t1=$(date +%s.%N)
  python3 -c "print($t1 - $t0)"
}
b=(); a=()
for i in $(seq "$runs"); do
  b+=("$(time_one "$before" "$scratch/b$i")")
  a+=("$(time_one "$after" "$scratch/a$i")")
done
python3 - "${b[*]}" "${a[*]}" "$base" <<'PY'
import statistics, sys
b = [float(x) for x in sys.argv[1].split()]
a = [float(x) for x in sys.argv[2].split()]
mb, ma = statistics.median(b), statistics.median(a)
print(f"before ({sys.argv[3]}): median {mb:.3f} s  {' '.join(f'{x:.3f}' for x in b)}")
print(f"after  (working tree): median {ma:.3f} s  {' '.join(f'{x:.3f}' for x in a)}")
print(f"after / before: {ma / mb:.3f}")
PY
