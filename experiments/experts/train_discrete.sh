#!/usr/bin/env bash
# Train discrete experts (MAPPO with each task's preset: GOLDMINER_EXPERT, SMACV2_EXPERT) and
# record 100 demonstrations per task, each within a wall-clock training budget (seconds,
# default 480). Writes experiments/experts/<task>/, experiments/results/experts/<task>.{json,png}
# and experiments/data/<task>.h5.
#
#   TASKS="goldminer/easy goldminer/medium goldminer/hard" bash experiments/experts/train_discrete.sh 420
#   TASKS=smacv2/terran_5_vs_5 NUM_SEEDS=1 bash experiments/experts/train_discrete.sh 2700   # 2 CPU cores
#
# NUM_SEEDS (default 2) seeds are trained in one vmapped program and the best on evaluation
# is kept. Running it again resumes each run towards its planned total_timesteps (and
# re-records the demonstrations). A run directory trained with other settings (another
# NUM_SEEDS or --num-envs) does not resume: move it away first.
set -euo pipefail
budget=${1:-480}
tasks=${TASKS:?set TASKS, e.g. TASKS="goldminer/easy smacv2/terran_5_vs_5"}
for task in $tasks; do
  name=${task/\//_}
  python -m mafis_jax.cli expert --task "$task" --num-seeds "${NUM_SEEDS:-2}" --max-seconds "$budget" \
    --run-dir "experiments/experts/$name" --results-dir experiments/results/experts || { echo "FAILED: $task"; continue; }
  python -m mafis_jax.cli collect --expert "experiments/experts/$name" --episodes 100 \
    --out "experiments/data/$name.h5" --seed 0 --overwrite || echo "FAILED collect: $task"
done
