#!/usr/bin/env bash
# The paper's comparison on its own domain, on this CPU: SUPE, ExPLORe, Online w/ Traj. Skill and Online on
# antmaze-medium-diverse-v2 with the D4RL ant and the 1M-step data made here by benchmark/ant_data.sh, 3 seeds, one
# shared scaled-down configuration, reported; then the HILP pair in the same sweep, and the report again. Re-running
# resumes: finished runs are skipped, interrupted ones continue from their checkpoints, so it can span sessions.
# Outputs docs/results/antmaze_cpu_<maze><goal>/.
#   MAZE=large bash benchmark/antmaze_cpu.sh   # antmaze-large-diverse-v2 on its own data and skills
#   MAZE=ultra STEPS=300000 bash benchmark/antmaze_cpu.sh   # antmaze-ultra-diverse-v0 (TAP's maze, 2,000-step episodes)
#   GOAL=-2 bash benchmark/antmaze_cpu.sh      # SUPE's other goals: the same data and the maze's skills
#   WORKERS=1 MAZE=large bash benchmark/antmaze_cpu.sh   # one core: one pretraining and one run at a time
# A smoke run of the whole pipeline: STEPS=300 OFFLINE_STEPS=20 HILP_STEPS=20 OUT=/tmp/s/sweep SKILLS_DIR=/tmp/s/skills
#   HILP_DIR=/tmp/s/hilp RESULTS=/tmp/s/results (HILP=0 leaves out the HILP pair)
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
MAZE=${MAZE:-medium}
GOAL=${GOAL:-}  # SUPE's goal variants -2/-3/-4; empty: D4RL's goal
case $MAZE in  # the data's task name: the data and the skills are goal-agnostic
    medium | large) ENV=antmaze-$MAZE-diverse-v2 ;;
    ultra) ENV=antmaze-ultra-diverse-v0 ;;  # TAP's maze has only a v0 (2,000-step episodes)
    *) echo "error: MAZE=$MAZE is not a maze with AntMaze data; valid: medium, large, ultra" >&2; exit 2 ;;
esac
TASKS=${TASKS:-$ENV$GOAL}
SEEDS="1 2 3"
STEPS=${STEPS:-150000}  # env steps per run
OFFLINE_STEPS=${OFFLINE_STEPS:-50000}  # VAE pretraining steps per seed
WORKERS=${WORKERS:-2}  # runs and pretrainings at a time, one core each: 1 or 2
[ "$WORKERS" = 1 ] || [ "$WORKERS" = 2 ] || { echo "error: WORKERS=$WORKERS must be 1 or 2" >&2; exit 2; }
OUT=${OUT:-$REPO/runs/antmaze_cpu_$MAZE$GOAL}
SKILLS_DIR=${SKILLS_DIR:-$REPO/runs/antmaze_cpu_skills_$MAZE}  # outside the sweep folder (the report reads it); every goal's
RESULTS=${RESULTS:-$REPO/docs/results/antmaze_cpu_$MAZE$GOAL}
HILP_DIR=${HILP_DIR:-$REPO/runs/antmaze_cpu_hilp_$MAZE}
HILP_STEPS=${HILP_STEPS:-50000}  # HILP pretraining steps per seed (as many as the VAE's)
. benchmark/check_steps.sh  # check_steps: skills made for other step counts are refused
for seed in $SEEDS; do
  check_steps $SKILLS_DIR/seed$seed $OFFLINE_STEPS OFFLINE_STEPS
  [ "${HILP:-1}" = 1 ] && check_steps $HILP_DIR/seed$seed $HILP_STEPS HILP_STEPS
done
# the maze's 1M-step data, made here on first use (benchmark/ant_data.sh)
DATASET=local/antmaze/$MAZE-diverse-d4rl-ant-v0
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  MAZE=$MAZE bash benchmark/ant_data.sh
# VAE skills once per seed, shared by the two methods that use them (the paper's protocol), two seeds at a time;
# checkpointed every 5k steps, and an interrupted pretraining resumes (seed 3 alone, on 2 threads); WORKERS=1: one at
# a time, on one thread
pretrain() {
  local folder=$SKILLS_DIR/seed$1
  [ -f $folder/skills.pt ] && return
  mkdir -p $folder
  (cd $folder && checkpoint=$(ls $PWD/runs/*/checkpoint.pt 2>/dev/null | head -1 || true) &&
   python $REPO/supe.py --env $ENV --dataset-id $DATASET --offline-steps $OFFLINE_STEPS \
     --vae-hidden-dim 128 --total-timesteps 0 --seed $1 --exp-name skills --checkpoint-frequency 5000 \
     ${checkpoint:+--resume $checkpoint} >> log.txt 2>&1 && cp runs/*/skills.pt .) || true  # reported below
}
if [ "$WORKERS" = 1 ]; then
  for seed in $SEEDS; do pretrain $seed; [ -f $SKILLS_DIR/seed$seed/skills.pt ] || break; done
else
  pretrain 1 & pretrain 2 & wait
  [ -f $SKILLS_DIR/seed1/skills.pt ] && [ -f $SKILLS_DIR/seed2/skills.pt ] && OMP_NUM_THREADS=2 pretrain 3  # both cores
fi
for seed in $SEEDS; do
  [ -f $SKILLS_DIR/seed$seed/skills.pt ] || { echo "pretraining failed: $SKILLS_DIR/seed$seed/log.txt"; exit 1; }
done
# every method on the D4RL ant, also those that read no data online (Online, Online w/ Traj. Skill)
# the shared configuration: 64-wide critics and actor, 10 critics, batch 256, 2 critic steps per env step
# (ExPLORe/Online: UTD 2; skill methods: 4 update calls of UTD 2 per 4-step skill), 150k env steps
COMMON="--ant d4rl --dataset-id $DATASET --hidden-dim 64 --total-timesteps $STEPS --eval-frequency 5000"
SKILLS="--utd-ratio 2 --updates-per-step 4 --vae-hidden-dim 128 --skill-checkpoint $SKILLS_DIR/seed{seed}/skills.pt"
python tools/benchmark.py --out $OUT --workers $WORKERS --tasks $TASKS --seeds $SEEDS --extra="$COMMON" --methods \
  "SUPE=supe.py $SKILLS" \
  "Online w/ Traj. Skill=online_traj_skill.py $SKILLS" \
  "ExPLORe=explore_baseline.py --utd-ratio 2" \
  "Online=explore_baseline.py --utd-ratio 2 --offline-ratio 0 --no-rnd-offline"
python tools/report.py --sweep $OUT --out $RESULTS
# then the HILP pair (HILP w/ Offline Data, Online w/ HILP Skills) in the same sweep folder, and the report again with
# all six methods: HILP skills once per seed (50k steps as the VAE skills, width 128, batch 256, WORKERS seeds at a time,
# about 50-75 ms per step on one core, checkpointed every 2k steps and resumed), the same online configuration
[ "${HILP:-1}" = 1 ] || exit 0
pretrain_hilp() {
  local folder=$HILP_DIR/seed$1
  [ -f $folder/skills.pt ] && return
  mkdir -p $folder
  (cd $folder && checkpoint=$(ls $PWD/runs/*/checkpoint.pt 2>/dev/null | head -1 || true) &&
   python $REPO/hilp_offline.py --env $ENV --ant d4rl --dataset-id $DATASET \
     --offline-steps $HILP_STEPS --hilp-hidden-dim 128 --hilp-batch-size 256 --total-timesteps 0 --seed $1 \
     --exp-name skills --checkpoint-frequency 2000 ${checkpoint:+--resume $checkpoint} >> log.txt 2>&1 &&
   cp runs/*/skills.pt .) || true  # reported below
}
if [ "$WORKERS" = 1 ]; then
  for seed in $SEEDS; do pretrain_hilp $seed; [ -f $HILP_DIR/seed$seed/skills.pt ] || break; done
else
  pretrain_hilp 1 & pretrain_hilp 2 & wait
  OMP_NUM_THREADS=2 pretrain_hilp 3  # alone: both cores
fi
for seed in $SEEDS; do
  [ -f $HILP_DIR/seed$seed/skills.pt ] || { echo "HILP pretraining failed: $HILP_DIR/seed$seed/log.txt"; exit 1; }
done
HILP_SKILLS="--utd-ratio 2 --updates-per-step 4 --hilp-hidden-dim 128 --skill-checkpoint $HILP_DIR/seed{seed}/skills.pt"
python tools/benchmark.py --out $OUT --workers $WORKERS --tasks $TASKS --seeds $SEEDS --extra="$COMMON" --methods \
  "HILP w/ Offline Data=hilp_offline.py $HILP_SKILLS" \
  "Online w/ HILP Skills=hilp_offline.py $HILP_SKILLS --offline-ratio 0 --no-rnd-offline"
python tools/report.py --sweep $OUT --out $RESULTS
