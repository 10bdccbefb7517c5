#!/usr/bin/env bash
# AntMaze data on the D4RL ant, made on this machine: 1M transitions of antmaze-$MAZE-diverse data (MAZE=medium by
# default, large, or ultra: TAP's 12 x 16 maze) steered by the committed directional expert assets/ant_expert.pt, written
# as the Minari dataset local/antmaze/$MAZE-diverse-d4rl-ant-v0 under $MINARI_DATASETS_PATH (default ~/.minari/datasets),
# about 10 min of one core.
# TRAIN_EXPERT=1 (or a missing asset) first retrains that expert in two stages and rewrites its check table
# docs/benchmarks/ant_expert.md: OGBench's SAC recipe on the open floor (400k steps, about 1.7 h of one core), then
# 150k steps inside the medium maze on the data generator's own commands (about 40 min); an interrupted stage resumes
# from its checkpoint, and a finished stage (runs/ant_expert/actor.pt, runs/ant_expert_maze/actor.pt) is reused:
# delete those folders to train from scratch.
set -euo pipefail
cd "$(dirname "$0")/.."
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$HOME/.minari/datasets}  # Minari's default
MAZE=${MAZE:-medium}
case $MAZE in
    medium | large) TASK=antmaze-$MAZE-diverse-v2 ;;
    ultra) TASK=antmaze-ultra-diverse-v0 ;;  # TAP's maze has only a v0
    *) echo "error: MAZE=$MAZE is not a maze with AntMaze data; valid: medium, large, ultra" >&2; exit 2 ;;
esac
resume() { [ -f "$1/checkpoint.pt" ] && echo --resume || true; }
if [ "${TRAIN_EXPERT:-0}" = 1 ] || [ ! -f assets/ant_expert.pt ]; then
    if [ ! -f runs/ant_expert/actor.pt ]; then
        python tools/train_ant_expert.py --out-dir runs/ant_expert $(resume runs/ant_expert)
    fi
    if [ ! -f runs/ant_expert_maze/actor.pt ]; then  # starts from the first stage's last checkpoint (step 380,480)
        python tools/train_ant_expert.py --out-dir runs/ant_expert_maze --maze medium --init-from runs/ant_expert/checkpoint.pt \
            --total-timesteps 150000 --learning-starts 5000 --eval-frequency 25000 --checkpoint-frequency 10000 \
            $(resume runs/ant_expert_maze)
    fi
    cp runs/ant_expert_maze/actor.pt assets/ant_expert.pt
    python tools/check_ant_expert.py --expert assets/ant_expert.pt --episodes 50 --out docs/benchmarks/ant_expert.md
fi
python tools/make_maze_dataset.py --env "$TASK" --expert assets/ant_expert.pt
