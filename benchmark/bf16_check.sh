#!/usr/bin/env bash
# Does `--matmul-precision bf16` change what ExPLORe learns? ExPLORe in float32 against ExPLORe with every product of
# its networks rounded as bfloat16 products are (benchmark/bf16_emulated.py, which computes them on any CPU, so the
# check does not depend on the CPU a session gets), 8 seeds each, on pointmaze-medium-v2-2 at the point-maze
# comparison's configuration (benchmark/pointmaze_cpu.sh: width 64, UTD 2, 50k env steps), both eager (`--compile no`,
# which the emulation needs), one run at a time: about 11 h of one core of an AMD EPYC (family 25 model 1): float32
# runs about 35 min, emulated ones about 50 min, as the roundings make a learning step 1.4x as long
# (docs/results/README.md). Re-running resumes.
# Outputs docs/results/bf16_check/ (curves, first-goal table with Welch tests, IQM, probability of improvement).
# A smoke run: STEPS=600 SEEDS=1 DATA_STEPS=20000 MINARI_DATASETS_PATH=/tmp/b/data OUT=/tmp/b/sweep RESULTS=/tmp/b/results
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
DATASET=local/pointmaze/medium-planner-v0  # benchmark/pointmaze_cpu.sh's data
SEEDS=${SEEDS:-1 2 3 4 5 6 7 8}
STEPS=${STEPS:-50000}
DATA_STEPS=${DATA_STEPS:-1000000}  # the size of the dataset, made if missing
OUT=${OUT:-$REPO/runs/bf16_check}
RESULTS=${RESULTS:-$REPO/docs/results/bf16_check}
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  python tools/make_maze_dataset.py --env pointmaze-medium-v2 --num-steps $DATA_STEPS --dataset-id $DATASET
python tools/benchmark.py --out $OUT --workers 1 --tasks pointmaze-medium-v2-2 --seeds $SEEDS \
  --extra="--dataset-id $DATASET --hidden-dim 64 --total-timesteps $STEPS --eval-frequency 2500 --compile no" \
  --methods "ExPLORe=explore_baseline.py --utd-ratio 2" \
  "ExPLORe bf16 emulated=benchmark/bf16_emulated.py explore_baseline.py --utd-ratio 2"
python tools/report.py --sweep ${OUT#$REPO/} --out $RESULTS  # relative: the tables name it
