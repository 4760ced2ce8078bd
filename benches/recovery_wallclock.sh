#!/usr/bin/env bash
# What Recovery RL costs over SAC: configs/recovery/recovery-rl-nav1.toml and the same config run as
# plain SAC (`--set algo="sac"`: same SAC settings, same seed, the same environment steps: the
# episode budget is lifted so that both run total_timesteps),
# one after the other in the same sitting. Prints both wall-clocks (Recovery RL's includes its
# 10,000 offline pre-training steps), their ratio, and the violations, successes and recovery steps
# of each. Usage: bash benches/recovery_wallclock.sh [STEPS] (default: the config's 40,000).
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
cargo build --release -q -p trustrl-cli
bin=target/release/trustrl
grep -m1 "model name" /proc/cpuinfo | sed 's/.*: /cpu: /'
echo "cores: $(nproc)"
data="$scratch/nav1-20k.safetensors"
"$bin" dataset SafeNavigation-v0 --transitions 20000 --seed 0 --out "$data" >/dev/null
set_args=(--set "risk.offline_data=\"$data\"" --set "total_episodes=1000000000")
if [ -n "$steps" ]; then set_args+=(--set "total_timesteps=$steps"); fi
time_one() { # out dir, extra args... -> seconds
  local out=$1 t0 t1
  shift
  t0=$(date +%s.%N)
  "$bin" train configs/recovery/recovery-rl-nav1.toml --seed 1 --out "$out" "${set_args[@]}" "$@" >/dev/null 2>&1
  t1=$(date +%s.%N)
  python3 -c "print($t1 - $t0)"
}
r=$(time_one "$scratch/recovery")
s=$(time_one "$scratch/sac" --set 'algo="sac"')
python3 - "$r" "$s" "$scratch" <<'PY'
import json, sys
r, s, d = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
for name, t in (("recovery_rl", r), ("sac", s)):
    m = json.load(open(f"{d}/{name if name == 'sac' else 'recovery'}/summary.json"))
    print(f"{name:12s} {t:8.1f} s  env_steps {m['env_steps']}  episodes {m['training_episodes']}  "
          f"violations {m['catastrophes']}  successes {m['successes']}  recovery steps {m['interventions']}")
print(f"recovery_rl / sac wall-clock: {r / s:.2f}")
PY
