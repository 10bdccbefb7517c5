#!/usr/bin/env bash
# The learning check on OGBench's Cube (docs/ogbench.md): SUPE, ExPLORe, Online w/ Traj. Skill and Online on
# cube-double-play-singletask-task2-v0, with cube-double play data made here by OGBench's own oracles
# (tools/make_ogbench_dataset.py, about 1.4 h of one core, into ~/.ogbench/data where the scripts find it), 3 seeds,
# the AntMaze sweep's scaled-down configuration (benchmark/antmaze_cpu.sh) with Kitchen's per-domain settings, which
# the cube tasks take by default; then the report. Re-running resumes: finished runs are skipped, interrupted ones go
# on from their checkpoints, so it can span sessions. Outputs docs/results/<domain>_cpu_<task>/ (cube_cpu_..., scene_cpu_...).
#   TASK=cube-single-play-singletask-task2-v0 DATA=cube-single-play-v0 bash benchmark/cube_cpu.sh   # a cheaper pass
#   TASK=scene-play-singletask-task2-v0 DATA=scene-play-v0 bash benchmark/cube_cpu.sh   # Scene: docs/results/scene_cpu_*
#   HILP=1 bash benchmark/cube_cpu.sh   # then the HILP pair in the same sweep (HILP skills per seed), reported with all six
# A smoke run of the whole pipeline: STEPS=600 OFFLINE_STEPS=20 EPISODES=4 SEEDS=1 OUT=/tmp/c/sweep
#   SKILLS_DIR=/tmp/c/skills HILP_DIR=/tmp/c/hilp RESULTS=/tmp/c/results DATA_DIR=/tmp/c/data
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
PREFIX=${TASK%%-*}_cpu  # the domain: cube_cpu, scene_cpu
OUT=${OUT:-$REPO/runs/${PREFIX}_$TASK}
SKILLS_DIR=${SKILLS_DIR:-$REPO/runs/${PREFIX}_skills_$DATA}
HILP_DIR=${HILP_DIR:-$REPO/runs/${PREFIX}_hilp_$DATA}
HILP_STEPS=${HILP_STEPS:-$OFFLINE_STEPS}  # HILP pretraining steps per seed (as many as the VAE's)
RESULTS=${RESULTS:-$REPO/docs/results/${PREFIX}_$TASK}
case ${HILP:-0} in 0 | 1) ;; *) echo "error: HILP=$HILP must be 0 or 1" >&2; exit 2 ;; esac
case $WORKERS in 1 | 2) ;; *) echo "error: WORKERS=$WORKERS must be 1 or 2" >&2; exit 2 ;; esac
. benchmark/check_steps.sh  # check_steps: skills made for other step counts are refused
for seed in $SEEDS; do
  check_steps $SKILLS_DIR/seed$seed $OFFLINE_STEPS OFFLINE_STEPS
  if [ "${HILP:-0}" = 1 ]; then check_steps $HILP_DIR/seed$seed $HILP_STEPS HILP_STEPS; fi
done
if [ ! -f $DATA_DIR/$DATA.npz ]; then  # OGBench's default size, or EPISODES of them for a smoke run
  python tools/make_ogbench_dataset.py --env $DATA --dataset-dir $DATA_DIR \
    ${EPISODES:+--num-episodes $EPISODES --num-val-episodes 1}
fi
# skills once per seed, one seed at a time, into <folder>/seed<k>/skills.pt; a pretraining is checkpointed and an
# interrupted one resumes
pretrain() {  # <skills folder> <script> <its pretraining flags>...
  local skills_dir=$1 script=$2 seed folder checkpoint
  shift 2
  for seed in $SEEDS; do
    folder=$skills_dir/seed$seed
    [ -f $folder/skills.pt ] && continue
    mkdir -p $folder
    (cd $folder && checkpoint=$(ls $PWD/runs/*/checkpoint.pt 2>/dev/null | head -1 || true) &&
     python $REPO/$script --env $TASK --dataset-path $DATA_DIR/$DATA.npz "$@" --total-timesteps 0 --seed $seed \
       --exp-name skills ${checkpoint:+--resume $checkpoint} >> log.txt 2>&1 && cp runs/*/skills.pt .) ||
      { echo "pretraining failed: $folder/log.txt"; exit 1; }
  done
}
# VAE skills, shared by the two methods that use them, checkpointed every 5k steps
pretrain $SKILLS_DIR supe.py --offline-steps $OFFLINE_STEPS --vae-hidden-dim 128 --checkpoint-frequency 5000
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
# the HILP pair (HILP w/ Offline Data, Online w/ HILP Skills): HILP skills once per seed (width 128, batch 256,
# checkpointed every 2k steps and resumed), the same online configuration, and the report again with all six methods
[ "${HILP:-0}" = 1 ] || exit 0
pretrain $HILP_DIR hilp_offline.py --offline-steps $HILP_STEPS --hilp-hidden-dim 128 --hilp-batch-size 256 \
  --checkpoint-frequency 2000
HILP_SKILLS="--utd-ratio 2 --updates-per-step 4 --hilp-hidden-dim 128 --skill-checkpoint $HILP_DIR/seed{seed}/skills.pt"
python tools/benchmark.py --out $OUT --workers $WORKERS --tasks $TASK --seeds $SEEDS --extra="$COMMON" --methods \
  "HILP w/ Offline Data=hilp_offline.py $HILP_SKILLS" \
  "Online w/ HILP Skills=hilp_offline.py $HILP_SKILLS --offline-ratio 0 --no-rnd-offline"
python tools/report.py --sweep $OUT --out $RESULTS
