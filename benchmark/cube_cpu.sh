#!/usr/bin/env bash
# The learning check on OGBench's Cube (docs/ogbench.md): SUPE, ExPLORe, Online w/ Traj. Skill and Online on
# cube-double-play-singletask-task2-v0, with cube-double play data made here by OGBench's own oracles
# (tools/make_ogbench_dataset.py, about 1.4 h of one core, into ~/.ogbench/data where the scripts find it), 3 seeds,
# the AntMaze sweep's scaled-down configuration (benchmark/antmaze_cpu.sh) with Kitchen's per-domain settings, which
# the cube tasks take by default; then the report. Re-running resumes: finished runs are skipped, interrupted ones go
# on from their checkpoints, so it can span sessions. Outputs docs/results/cube_cpu_<task>/.
#   TASK=cube-single-play-singletask-task2-v0 DATA=cube-single-play-v0 bash benchmark/cube_cpu.sh   # a cheaper pass
# A smoke run of the whole pipeline: STEPS=600 OFFLINE_STEPS=20 EPISODES=4 SEEDS=1 OUT=/tmp/c/sweep
#   SKILLS_DIR=/tmp/c/skills RESULTS=/tmp/c/results DATA_DIR=/tmp/c/data
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
export OMP_NUM_THREADS=1
TASK=${TASK:-cube-double-play-singletask-task2-v0}
DATA=${DATA:-cube-double-play-v0}  # the dataset the task's name implies
DATA_DIR=${DATA_DIR:-$HOME/.ogbench/data}  # OGBench's own folder
SEEDS=${SEEDS:-1 2 3}
STEPS=${STEPS:-150000}  # env steps per run: 300 episodes of 500 steps
OFFLINE_STEPS=${OFFLINE_STEPS:-50000}  # VAE pretraining steps per seed
WORKERS=${WORKERS:-1}  # runs at a time, one core each
OUT=${OUT:-$REPO/runs/cube_cpu_$TASK}
SKILLS_DIR=${SKILLS_DIR:-$REPO/runs/cube_cpu_skills_$DATA}
RESULTS=${RESULTS:-$REPO/docs/results/cube_cpu_$TASK}
if [ ! -f $DATA_DIR/$DATA.npz ]; then  # OGBench's default size, or EPISODES of them for a smoke run
  python tools/make_ogbench_dataset.py --env $DATA --dataset-dir $DATA_DIR \
    ${EPISODES:+--num-episodes $EPISODES --num-val-episodes 1}
fi
# VAE skills once per seed, shared by the two methods that use them, one seed at a time; checkpointed every 5k steps,
# and an interrupted pretraining resumes
for seed in $SEEDS; do
  folder=$SKILLS_DIR/seed$seed
  [ -f $folder/skills.pt ] && continue
  mkdir -p $folder
  (cd $folder && checkpoint=$(ls $PWD/runs/*/checkpoint.pt 2>/dev/null | head -1 || true) &&
   python $REPO/supe.py --env $TASK --dataset-path $DATA_DIR/$DATA.npz --offline-steps $OFFLINE_STEPS \
     --vae-hidden-dim 128 --total-timesteps 0 --seed $seed --exp-name skills --checkpoint-frequency 5000 \
     ${checkpoint:+--resume $checkpoint} >> log.txt 2>&1 && cp runs/*/skills.pt .) ||
    { echo "pretraining failed: $folder/log.txt"; exit 1; }
done
# the shared configuration: 64-wide critics and actor, 10 critics, batch 256, 2 critic steps per env step
# (ExPLORe/Online: UTD 2; skill methods: 4 update calls of UTD 2 per 4-step skill)
COMMON="--dataset-path $DATA_DIR/$DATA.npz --hidden-dim 64 --total-timesteps $STEPS --eval-frequency 5000"
SKILLS="--utd-ratio 2 --updates-per-step 4 --vae-hidden-dim 128 --skill-checkpoint $SKILLS_DIR/seed{seed}/skills.pt"
python tools/benchmark.py --out $OUT --workers $WORKERS --tasks $TASK --seeds $SEEDS --extra="$COMMON" --methods \
  "SUPE=supe.py $SKILLS" \
  "Online w/ Traj. Skill=online_traj_skill.py $SKILLS" \
  "ExPLORe=explore_baseline.py --utd-ratio 2" \
  "Online=explore_baseline.py --utd-ratio 2 --offline-ratio 0 --no-rnd-offline"
python tools/report.py --sweep $OUT --out $RESULTS
