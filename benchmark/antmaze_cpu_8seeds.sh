#!/usr/bin/env bash
# The AntMaze comparison with 8 seeds (docs/results/antmaze.md): seeds 4-8 of SUPE, Online w/ Traj. Skill and ExPLORe
# at benchmark/antmaze_cpu.sh's configuration, in its sweep folder, one run at a time (one core, the other left free):
# for each seed its VAE skills (shared by the two skill methods), SUPE, then Online w/ Traj. Skill; then ExPLORe's
# seeds. On an AMD EPYC (family 25 model 1), one core, the other busy: SUPE seed 4 ran at 23-34 env steps/s (about
# 1.5 h a run), Online w/ Traj. Skill seed 4 at about 39, the VAE skills took 35-55 min a seed (docs/results/antmaze.md),
# so about 3.5 h a seed for the skill methods; it spans sessions: re-running resumes. Then one report of seeds 1-8
# into docs/results/antmaze_cpu_medium_8seeds/: seeds 1-3 come from the committed 3-seed report (docs/results/antmaze_cpu_medium/) through `tools/report.py --earlier` where their run folders are gone.
# A smoke run: STEPS=300 OFFLINE_STEPS=20 SEEDS=4 OUT=/tmp/e/sweep SKILLS_DIR=/tmp/e/skills RESULTS=/tmp/e/results
#   EARLIER= (no seeds 1-3: 300-step runs do not pool with 150k-step ones)
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
export OMP_NUM_THREADS=1
ENV=antmaze-medium-diverse-v2
DATASET=local/antmaze/medium-diverse-d4rl-ant-v0
SEEDS=${SEEDS:-4 5 6 7 8}
STEPS=${STEPS:-150000}  # env steps per run
OFFLINE_STEPS=${OFFLINE_STEPS:-50000}  # VAE pretraining steps per seed
OUT=${OUT:-$REPO/runs/antmaze_cpu_medium}  # benchmark/antmaze_cpu.sh's sweep folder
SKILLS_DIR=${SKILLS_DIR:-$REPO/runs/antmaze_cpu_skills_medium}
EARLIER=${EARLIER-$REPO/docs/results/antmaze_cpu_medium}  # the report of seeds 1-3 (empty: none)
RESULTS=${RESULTS:-$REPO/docs/results/antmaze_cpu_medium_8seeds}
# seeds 1-3 ran 150k env steps on 50k-step skills: other lengths do not pool with them
if [ -n "$EARLIER" ] && { [ "$STEPS" != 150000 ] || [ "$OFFLINE_STEPS" != 50000 ]; }; then
  echo "error: STEPS=$STEPS OFFLINE_STEPS=$OFFLINE_STEPS would pool with seeds 1-3 (150000 and 50000): pass EARLIER= too" >&2
  exit 2
fi
# skills already made for another number of pretraining steps are refused, not reused as if they were these
for seed in $SEEDS; do
  skills=$SKILLS_DIR/seed$seed/skills.pt
  [ -f $skills ] || continue
  python -c "
import sys, torch
made = torch.load(sys.argv[1], weights_only=True).get('args', {}).get('offline_steps')
if made != int(sys.argv[2]):
    sys.exit(f'error: {sys.argv[1]} was pretrained for {made} steps, not OFFLINE_STEPS={sys.argv[2]}')" $skills $OFFLINE_STEPS
done
python -c "import minari, sys; sys.exit('$DATASET' not in minari.list_local_datasets())" 2>/dev/null ||
  MAZE=medium bash benchmark/ant_data.sh
# benchmark/antmaze_cpu.sh's configuration, so that the new runs join its seeds 1-3
COMMON="--ant d4rl --dataset-id $DATASET --hidden-dim 64 --total-timesteps $STEPS --eval-frequency 5000"
SKILLS="--utd-ratio 2 --updates-per-step 4 --vae-hidden-dim 128 --skill-checkpoint $SKILLS_DIR/seed{seed}/skills.pt"
for seed in $SEEDS; do
  folder=$SKILLS_DIR/seed$seed
  if [ ! -f $folder/skills.pt ]; then  # checkpointed every 5k steps; an interrupted pretraining resumes
    mkdir -p $folder
    (cd $folder && checkpoint=$(ls $PWD/runs/*/checkpoint.pt 2>/dev/null | head -1 || true) &&
     python $REPO/supe.py --env $ENV --dataset-id $DATASET --offline-steps $OFFLINE_STEPS \
       --vae-hidden-dim 128 --total-timesteps 0 --seed $seed --exp-name skills --checkpoint-frequency 5000 \
       ${checkpoint:+--resume $checkpoint} >> log.txt 2>&1 && cp runs/*/skills.pt .) ||
      { echo "error: pretraining failed: $folder/log.txt" >&2; exit 1; }
  fi
  python tools/benchmark.py --out $OUT --workers 1 --tasks $ENV --seeds $seed --extra="$COMMON" --methods \
    "SUPE=supe.py $SKILLS" "Online w/ Traj. Skill=online_traj_skill.py $SKILLS"
done
python tools/benchmark.py --out $OUT --workers 1 --tasks $ENV --seeds $SEEDS --extra="$COMMON" \
  --methods "ExPLORe=explore_baseline.py --utd-ratio 2"
# seeds 1-3 from their report where their run folders are gone (as here); relative paths: the tables name them
earlier=()
[ -z "$EARLIER" ] || [ -f $OUT/SUPE/$ENV/seed1/done ] || earlier=(--earlier "${EARLIER#"$REPO"/}")
python tools/report.py --sweep "${OUT#"$REPO"/}" ${earlier[@]+"${earlier[@]}"} --out $RESULTS
