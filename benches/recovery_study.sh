#!/usr/bin/env bash
# Issue 14's experiment: Recovery RL against its baselines (SAC, RP = SAC with a cost penalty,
# LR = SAC-Lagrangian on Q_risk, RCPO, SQRL) on Navigation 1, Navigation 2 and the point maze, the
# configs of configs/recovery/ (Recovery RL's values; 400 / 400 / 500 training episodes).
# Makes the three offline constraint datasets once (data/<env>-offline.safetensors, kept between
# runs; an existing one is not rebuilt), then one `trustrl study` per environment with Recovery RL
# first (the config the successes-per-violation table compares against each other one), into
# $OUT/<env>: study.md (the tables), study.json, study.png, catastrophes.png, ratio.png.
# Usage: SEEDS=10 JOBS=2 OUT=runs/recovery-study ENVS="nav1 nav2 maze" bash benches/recovery_study.sh [study options...]
# e.g. `--reuse` to keep the finished runs of an interrupted study, `--episodes 300` to count
# only the first 300 episodes (the paper's navigation plots). NICE (default 10) is the study's
# niceness: 19 lets foreground work take the cores (results do not depend on it).
# The grid is 180 runs, more CPU-hours than one sitting here: with ARCHIVE=benches/results/recovery-study
# the runs kept there (benches/study_archive.sh) are unpacked into $OUT first and reused, and the
# finished ones are packed back after each environment (run `bash benches/study_archive.sh pack
# $OUT/<env> $ARCHIVE/<env>` by hand to keep those of an interrupted study).
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${SEEDS:-10}
jobs=${JOBS:-2}
out=${OUT:-runs/recovery-study}
envs=${ENVS:-nav1 nav2 maze}
cargo build --release -q -p trustrl-cli
bin=target/release/trustrl
grep -m1 "model name" /proc/cpuinfo | sed 's/.*: /cpu: /'
declare -A env_id=([nav1]=SafeNavigation-v0 [nav2]=SafeNavigation2-v0 [maze]=SafePointMaze-v0)
mkdir -p data
for e in $envs; do
  id=${env_id[$e]:?unknown environment $e (nav1, nav2 or maze)}
  data=data/$e-offline.safetensors
  if [[ -e $data ]]; then
    echo "$data exists: kept"
  else
    "$bin" dataset "$id" --transitions 20000 --seed 0 --out "$data"
  fi
done
for e in $envs; do
  configs=()
  for m in recovery-rl sac sac-penalty sac-lag rcpo sqrl; do
    configs+=("configs/recovery/$m-$e.toml")
  done
  echo "== $e: ${configs[*]}"
  start=$(date +%s)
  reuse=()
  if [[ -n ${ARCHIVE:-} ]]; then
    mkdir -p "$out/$e"
    [[ -d $ARCHIVE/$e ]] && bash benches/study_archive.sh unpack "$ARCHIVE/$e" "$out/$e"
    reuse=(--reuse)
  fi
  status=0
  nice -n "${NICE:-10}" "$bin" study "${configs[@]}" --seeds "$seeds" --jobs "$jobs" --out "$out/$e" "${reuse[@]}" "$@" || status=$?
  [[ -n ${ARCHIVE:-} ]] && bash benches/study_archive.sh pack "$out/$e" "$ARCHIVE/$e"
  echo "== $e: $(($(date +%s) - start)) s"
  [[ $status == 0 ]] || exit "$status"
done
