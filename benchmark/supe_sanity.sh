#!/usr/bin/env bash
# Does SUPE learn? pointmaze-umaze-v2 with the 200k-step unlabeled planner dataset of explore_sanity.sh, 3 seeds:
# skills pretrained once per seed (5k VAE steps), then supe.py and online_traj_skill.py on the same skills.
# Outputs docs/benchmarks/supe_sanity.{png,csv,md}. About 25 min on 2 cores (two 1-thread runs at a time).
set -euo pipefail
cd "$(dirname "$0")/.."
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
DATASET=local/pointmaze/umaze-planner-v0
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  python tools/make_maze_dataset.py --env pointmaze-umaze-v2 --num-steps 200000 --dataset-id $DATASET
# the small configuration: 64-wide networks, 1 update call of UTD 4 per high-level step (paper: 256, 4 x UTD 20)
SKILLS="--offline-steps 5000 --vae-hidden-dim 64"
CONFIG="--env pointmaze-umaze-v2 --dataset-id $DATASET --hidden-dim 64 --utd-ratio 4 --updates-per-step 1 --vae-hidden-dim 64
        --total-timesteps 30000 --eval-frequency 2500"
mkdir -p runs/skills
for seed in 1 2 3; do  # pretraining only (--total-timesteps 0), two seeds at a time
  python supe.py --env pointmaze-umaze-v2 --dataset-id $DATASET $SKILLS --total-timesteps 0 --seed $seed \
    --exp-name sanity_skills > runs/sanity_skills_$seed.log 2>&1 &
  if [ $seed = 2 ]; then wait; fi
done
wait
for seed in 1 2 3; do
  skills=$(ls -d runs/pointmaze-umaze-v2__sanity_skills__${seed}__*/skills.pt | tail -n 1)
  python supe.py $CONFIG --seed $seed --skill-checkpoint $skills --exp-name supe_sanity > runs/supe_sanity_$seed.log 2>&1 &
  python online_traj_skill.py $CONFIG --seed $seed --skill-checkpoint $skills --exp-name online_traj_skill_sanity \
    > runs/online_traj_skill_sanity_$seed.log 2>&1 &
  wait
done
python tools/plot_runs.py --groups "SUPE=runs/pointmaze-umaze-v2__supe_sanity__*" \
  "Online w/ Traj. Skill=runs/pointmaze-umaze-v2__online_traj_skill_sanity__*" \
  --out docs/benchmarks/supe_sanity --title "pointmaze-umaze-v2: SUPE vs Online w/ Traj. Skill (3 seeds)"
