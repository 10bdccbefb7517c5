#!/usr/bin/env bash
# Does ExPLORe learn? pointmaze-umaze-v2, 200k unlabeled planner transitions (rewards unused: `min` relabelling),
# a small configuration, 3 seeds, with the Online baseline (no offline data) beside it.
# Outputs docs/benchmarks/explore_sanity.{png,csv,md}. About 45 min on 2 cores (two 1-thread runs at a time).
set -euo pipefail
cd "$(dirname "$0")/.."
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
DATASET=local/pointmaze/umaze-planner-v0
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  python tools/make_maze_dataset.py --env pointmaze-umaze-v2 --num-steps 200000 --dataset-id $DATASET
# the small configuration: 64-wide networks, UTD 4 (paper: 256 and 20); everything else is the paper's
CONFIG="--env pointmaze-umaze-v2 --dataset-id $DATASET --hidden-dim 64 --utd-ratio 4 --total-timesteps 30000 --eval-frequency 2500"
for seed in 1 2 3; do
  python explore_baseline.py $CONFIG --seed $seed --exp-name explore_sanity > runs/explore_sanity_$seed.log 2>&1 &
  python explore_baseline.py $CONFIG --seed $seed --exp-name online_sanity --offline-ratio 0 --no-rnd-offline \
    > runs/online_sanity_$seed.log 2>&1 &
  wait
done
python tools/plot_runs.py --groups "ExPLORe=runs/pointmaze-umaze-v2__explore_sanity__*" "Online=runs/pointmaze-umaze-v2__online_sanity__*" \
  --out docs/benchmarks/explore_sanity --title "pointmaze-umaze-v2: ExPLORe vs Online (3 seeds)"
