#!/usr/bin/env bash
# Train the Gold Miner experts (MAPPO, GOLDMINER_EXPERT preset, 2 seeds vmapped, best seed
# kept) on one GPU, each within a wall-clock training budget (seconds, default 480), then
# record 100 demonstrations per task. Writes experiments/experts/<task>/,
# experiments/results/experts/<task>.{json,png} and experiments/data/<task>.h5.
# TASKS overrides the task list; running it again resumes each run towards its planned
# total_timesteps (and re-records the demonstrations). A run directory trained with other
# settings (e.g. the CPU goldminer_easy expert: 1 seed, 256 envs) does not resume: move it
# away first.
set -euo pipefail
budget=${1:-480}
tasks=${TASKS:-"goldminer/easy goldminer/medium goldminer/hard"}
for task in $tasks; do
  name=${task/\//_}
  python -m mafis_jax.cli expert --task "$task" --num-seeds 2 --max-seconds "$budget" \
    --run-dir "experiments/experts/$name" --results-dir experiments/results/experts || { echo "FAILED: $task"; continue; }
  python -m mafis_jax.cli collect --expert "experiments/experts/$name" --episodes 100 \
    --out "experiments/data/$name.h5" --seed 0 --overwrite || echo "FAILED collect: $task"
done
