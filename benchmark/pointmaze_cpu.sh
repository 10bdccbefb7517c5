#!/usr/bin/env bash
# The paper's comparison on this CPU: six methods on one point maze (default: pointmaze-medium-v2-2, SUPE's goal
# cell (1,5), which no constant push reaches: docs/benchmarks/constant_push.md) with the same 1M-step unlabeled planner
# dataset, 3 seeds, one shared scaled-down configuration (10-30 min per run here, two at a time: 2.5-4 h in all with
# the pretraining, so it spans sessions). Re-running resumes: finished runs are skipped, interrupted ones continue
# from their checkpoints.
# Outputs docs/results/pointmaze_cpu_<maze><goal>/ (curves, first-goal table, IQM, raw CSVs).
#   GOAL= bash benchmark/pointmaze_cpu.sh   # D4RL's goal (6,6), reached by a constant push: docs/results/pointmaze_cpu_medium
#   MAZE=large GOAL=-3 bash benchmark/pointmaze_cpu.sh   # another maze and goal; the skills are shared by a maze's goals
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
MAZE=${MAZE:-medium}
GOAL=${GOAL--2}  # SUPE's goal variants -2/-3/-4; empty: D4RL's goal
TASKS=pointmaze-$MAZE-v2$GOAL
SEEDS="1 2 3"
OUT=$REPO/runs/pointmaze_cpu_$MAZE$GOAL
SKILLS_DIR=$REPO/runs/pointmaze_cpu_skills_$MAZE  # outside the sweep folder, which the report reads
DATASET=local/pointmaze/$MAZE-planner-v0
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  python tools/make_maze_dataset.py --env pointmaze-$MAZE-v2 --num-steps 1000000 --dataset-id $DATASET
# skills once per seed, shared by the two methods that use them (the paper's protocol) and by every goal of the maze;
# the VAE and the HILP pretraining of a seed run side by side, one core each, checkpointed every 2k steps and resumed
for seed in $SEEDS; do
  for family in supe hilp_offline; do
    folder=$SKILLS_DIR/$family/seed$seed
    [ -f $folder/skills.pt ] && continue
    mkdir -p $folder
    if [ $family = supe ]; then flags="--offline-steps 20000 --vae-hidden-dim 64"; else
      flags="--offline-steps 20000 --hilp-hidden-dim 128 --hilp-batch-size 256"; fi
    (cd $folder && checkpoint=$(ls $PWD/runs/*/checkpoint.pt 2>/dev/null | head -1 || true) &&
     python $REPO/$family.py --env pointmaze-$MAZE-v2 --dataset-id $DATASET $flags --total-timesteps 0 --seed $seed \
       --exp-name skills --checkpoint-frequency 2000 ${checkpoint:+--resume $checkpoint} >> log.txt 2>&1 &&
     cp runs/*/skills.pt skills.pt) &
  done
  wait
done
for seed in $SEEDS; do for family in supe hilp_offline; do
  [ -f $SKILLS_DIR/$family/seed$seed/skills.pt ] || { echo "pretraining failed: $SKILLS_DIR/$family/seed$seed/log.txt"; exit 1; }
done; done
# the shared configuration: 64-wide networks (HILP 128), 10 critics, batch 256, 2 critic steps per env step
# (ExPLORe/Online: UTD 2; skill methods: 4 update calls of UTD 2 per 4-step skill), 50k env steps
COMMON="--dataset-id $DATASET --hidden-dim 64 --total-timesteps 50000 --eval-frequency 2500"
SKILLS="--utd-ratio 2 --updates-per-step 4"
VAE="--vae-hidden-dim 64 --skill-checkpoint $SKILLS_DIR/supe/seed{seed}/skills.pt"
HILP="--hilp-hidden-dim 128 --skill-checkpoint $SKILLS_DIR/hilp_offline/seed{seed}/skills.pt"
python tools/benchmark.py --out $OUT --workers 2 --tasks $TASKS --seeds $SEEDS --extra="$COMMON" --methods \
  "SUPE=supe.py $SKILLS $VAE" \
  "Online w/ Traj. Skill=online_traj_skill.py $SKILLS $VAE" \
  "HILP w/ Offline Data=hilp_offline.py $SKILLS $HILP" \
  "Online w/ HILP Skills=hilp_offline.py $SKILLS $HILP --offline-ratio 0 --no-rnd-offline" \
  "ExPLORe=explore_baseline.py --utd-ratio 2" \
  "Online=explore_baseline.py --utd-ratio 2 --offline-ratio 0 --no-rnd-offline"
python tools/report.py --sweep runs/pointmaze_cpu_$MAZE$GOAL --out docs/results/pointmaze_cpu_$MAZE$GOAL  # relative: the tables name it
