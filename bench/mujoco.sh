#!/usr/bin/env bash
# BENCHMARKS.md's MuJoCo table: TD3 and the TD3 paper's "our DDPG" (`--preset fujimoto`, with
# and without `--algo td3`) on HalfCheetah-v5, Hopper-v5 and Walker2d-v5, seeds 0-2, with the
# paper's random start steps (10k on HalfCheetah, 1k on the others). Two runs at a time, one
# thread each, seed 0 of every row first. A finished run is skipped and an interrupted one
# resumes from its checkpoint, so the script can be stopped and started again at will.
# Then it prints each task's `trainer compare` and draws its curves.
#
# Not run by CI (18 runs of about 20 minutes each at 300k steps on this machine's 2 cores).
# Usage, after the README's Gymnasium setup line:  bench/mujoco.sh [STEPS]  (default 300000)
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-300000}
out=runs/mujoco
trainer=target/gym/release/trainer
PYO3_PYTHON=$PWD/.venv/bin/python cargo build --release -q -p trainer --features gym --target-dir target/gym
mkdir -p "$out"

jobs=()
for seed in 0 1 2; do
  for task in HalfCheetah-v5 Hopper-v5 Walker2d-v5; do
    for algo in td3 ddpg; do
      jobs+=("$task $algo $seed")
    done
  done
done

run_one() {
  local task=$1 algo=$2 seed=$3 starts=1000
  local dir=$out/$task-$algo-$seed
  [ "$task" = HalfCheetah-v5 ] && starts=10000
  if [ -f "$dir/summary.json" ]; then return; fi
  if [ -f "$dir/checkpoint.bin" ]; then
    "$trainer" train --resume "$dir" --threads 1 --quiet
  else
    "$trainer" train --env "gym:$task" --preset fujimoto --algo "$algo" --steps "$steps" \
      --learning-starts "$starts" --seed "$seed" --threads 1 --quiet --out "$dir"
  fi
}
export -f run_one
export out steps trainer
printf '%s\n' "${jobs[@]}" | xargs -P 2 -L 1 bash -c 'run_one $0 $1 $2'

for task in HalfCheetah-v5 Hopper-v5 Walker2d-v5; do
  "$trainer" compare "$out/$task"-td3-* "$out/$task"-ddpg-* --plot "$out/$task.png"
done
