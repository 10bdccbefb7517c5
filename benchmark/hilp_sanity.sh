#!/usr/bin/env bash
# Do the HILP baselines learn? pointmaze-umaze-v2 with the 200k-step unlabeled planner dataset of explore_sanity.sh,
# 3 seeds: HILP pretrained once per seed (5k steps, small networks), then "HILP w/ Offline Data" and
# "Online w/ HILP Skills" on the same skills. Outputs docs/benchmarks/hilp_sanity.{png,csv,md}.
set -euo pipefail
cd "$(dirname "$0")/.."
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
DATASET=local/pointmaze/umaze-planner-v0
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  python tools/make_maze_dataset.py --env pointmaze-umaze-v2 --num-steps 200000 --dataset-id $DATASET
# the small configuration: HILP width 128 and batch 256 (paper: 512, 1024), 64-wide online networks,
# 1 update call of UTD 4 per high-level step (paper: 256, 4 x UTD 20)
SKILLS="--offline-steps 5000 --hilp-hidden-dim 128 --hilp-batch-size 256"
CONFIG="--env pointmaze-umaze-v2 --dataset-id $DATASET --hidden-dim 64 --utd-ratio 4 --updates-per-step 1
        --hilp-hidden-dim 128 --total-timesteps 30000 --eval-frequency 2500"
for seed in 1 2 3; do  # pretraining only (--total-timesteps 0), two seeds at a time
  python hilp_offline.py --env pointmaze-umaze-v2 --dataset-id $DATASET $SKILLS --total-timesteps 0 --seed $seed \
    --exp-name hilp_sanity_skills > runs/hilp_sanity_skills_$seed.log 2>&1 &
  if [ $seed = 2 ]; then wait; fi
done
wait
for seed in 1 2 3; do
  skills=$(ls -d runs/pointmaze-umaze-v2__hilp_sanity_skills__${seed}__*/skills.pt | tail -n 1)
  python hilp_offline.py $CONFIG --seed $seed --skill-checkpoint $skills --exp-name hilp_offline_sanity \
    > runs/hilp_offline_sanity_$seed.log 2>&1 &
  python hilp_offline.py $CONFIG --seed $seed --skill-checkpoint $skills --offline-ratio 0 --no-rnd-offline \
    --exp-name hilp_online_sanity > runs/hilp_online_sanity_$seed.log 2>&1 &
  wait
done
python tools/plot_runs.py --groups "HILP w/ Offline Data=runs/pointmaze-umaze-v2__hilp_offline_sanity__*" \
  "Online w/ HILP Skills=runs/pointmaze-umaze-v2__hilp_online_sanity__*" \
  --out docs/benchmarks/hilp_sanity --title "pointmaze-umaze-v2: HILP baselines (3 seeds)"
