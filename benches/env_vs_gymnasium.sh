#!/usr/bin/env bash
# Environment stepping speed: trustrl against Gymnasium 1.4.0, same machine, same sitting.
#
#   bash benches/env_vs_gymnasium.sh            # CartPole-v1 and Pendulum-v1
#   ENVS="Acrobot-v1" bash benches/env_vs_gymnasium.sh
#
# Gymnasium is measured as its users step it: one env, `action_space.sample()` each step, reset when
# an episode ends. trustrl is measured with `trustrl bench env` (random actions from each env's own
# seeded RNG, autoreset included): one env, and a vector of 8 copies on 2 threads. Medians of 3.
# Python + Gymnasium are installed into .venv-bench/ if missing; the product never needs them.
set -euo pipefail
cd "$(dirname "$0")/.."
ENVS=${ENVS:-"CartPole-v1 Pendulum-v1"}
PY_STEPS=${PY_STEPS:-100000}

if python3 -c 'import gymnasium, sys; sys.exit(gymnasium.__version__ != "1.4.0")' 2>/dev/null; then
  PY=python3
else
  [ -x .venv-bench/bin/python ] || python3 -m venv .venv-bench
  .venv-bench/bin/pip install -q "gymnasium==1.4.0"
  PY=.venv-bench/bin/python
fi
cargo build --release -q -p trustrl-cli
BIN=target/release/trustrl

printf '%-26s %14s %14s %9s %16s %9s\n' env "gymnasium/s" "trustrl/s" ratio "trustrl 8x2/s" ratio
for id in $ENVS; do
  gym=$($PY - "$id" "$PY_STEPS" <<'PY'
import sys, time, gymnasium as gym
env_id, n = sys.argv[1], int(sys.argv[2])
env = gym.make(env_id)
env.reset(seed=0)
env.action_space.seed(0)
rates = []
for _ in range(3):
    t0 = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    rates.append(n / (time.perf_counter() - t0))
print(sorted(rates)[1])  # median of 3
PY
)
  # Median of 3 runs each.
  median() { for _ in 1 2 3; do $BIN bench env "$id" "$@" --json; done | $PY -c 'import json,sys; r=sorted(json.loads(l)["steps_per_s"] for l in sys.stdin); print(r[1])'; }
  one=$(median)
  vec=$(median --envs 8 --threads 2)
  $PY -c "
g, o, v = $gym, $one, $vec
print(f'{\"$id\":<26} {g:14,.0f} {o:14,.0f} {o/g:8.0f}x {v:16,.0f} {v/g:8.0f}x')"
done
