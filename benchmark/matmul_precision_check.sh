#!/usr/bin/env bash
# Do the fast paths change what ExPLORe learns? ExPLORe as run by default (compiled: --compile auto compiles runs of
# 10k+ update calls; float32 on CPU), with `--matmul-precision bf16` (bfloat16 products, float32 sums) and eager
# (`--compile no`), 3 seeds each, on pointmaze-medium-v2 at the point-maze comparison's configuration (width 64,
# UTD 2), 30k env steps, two runs at a time (about 1 h 15 min here).
# Re-running resumes. Outputs docs/results/matmul_precision_check/ (curves, first-goal table, IQM).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
DATASET=local/pointmaze/medium-planner-v0
OUT=${OUT:-$REPO/runs/matmul_precision_check}
STEPS=${STEPS:-30000}
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  python tools/make_maze_dataset.py --env pointmaze-medium-v2 --num-steps 1000000 --dataset-id $DATASET
python tools/benchmark.py --out $OUT --workers 2 --tasks pointmaze-medium-v2 --seeds 1 2 3 \
  --extra="--dataset-id $DATASET --hidden-dim 64 --total-timesteps $STEPS --eval-frequency 2500" --methods \
  "ExPLORe bf16=explore_baseline.py --utd-ratio 2 --matmul-precision bf16" \
  "ExPLORe=explore_baseline.py --utd-ratio 2" \
  "ExPLORe eager=explore_baseline.py --utd-ratio 2 --compile no"
python tools/report.py --sweep ${OUT#$REPO/} --out ${RESULTS:-docs/results/matmul_precision_check}  # relative: the tables name it
