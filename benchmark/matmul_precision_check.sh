#!/usr/bin/env bash
# Does `--matmul-precision bf16` (bfloat16 products, float32 sums) change what ExPLORe learns? Three seeds of ExPLORe
# with it on pointmaze-medium-v2 at the point-maze comparison's configuration (width 64, UTD 2), 30k env steps, next to
# the same configuration's true-float32 runs in docs/results/pointmaze_cpu_medium (the first 30k steps of their 50k).
# Re-running resumes. Outputs docs/results/matmul_precision_check/ (the report of the bfloat16 runs).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$REPO/runs/datasets}
export OMP_NUM_THREADS=1
DATASET=local/pointmaze/medium-planner-v0
OUT=${OUT:-$REPO/runs/matmul_precision_check}
STEPS=${STEPS:-30000}
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  python tools/make_maze_dataset.py --env pointmaze-medium-v2 --num-steps 1000000 --dataset-id $DATASET
python tools/benchmark.py --out $OUT --workers 2 --tasks pointmaze-medium-v2 --seeds 1 2 3 \
  --extra="--dataset-id $DATASET --hidden-dim 64 --total-timesteps $STEPS --eval-frequency 2500" --methods \
  "ExPLORe bf16=explore_baseline.py --utd-ratio 2 --matmul-precision bf16"
python tools/report.py --sweep $OUT --out ${RESULTS:-docs/results/matmul_precision_check}
