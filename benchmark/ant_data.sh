#!/usr/bin/env bash
# AntMaze data on the D4RL ant, made on this machine: the directional expert (OGBench's SAC recipe, 400k steps, about
# 1.7 h of one core; an interrupted training resumes from its checkpoint), its check table, then 1M transitions of
# antmaze-medium-diverse data steered by it. Outputs: assets/ant_expert.pt, docs/benchmarks/ant_expert.md, and the
# Minari dataset local/antmaze/medium-diverse-d4rl-ant-v0 under $MINARI_DATASETS_PATH (default runs/datasets).
set -euo pipefail
cd "$(dirname "$0")/.."
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-$PWD/runs/datasets}
if [ ! -f runs/ant_expert/actor.pt ]; then
    resume=$([ -f runs/ant_expert/checkpoint.pt ] && echo --resume || true)
    python tools/train_ant_expert.py --out-dir runs/ant_expert $resume
fi
cp runs/ant_expert/actor.pt assets/ant_expert.pt
python tools/check_ant_expert.py --expert assets/ant_expert.pt --episodes 50 --out docs/benchmarks/ant_expert.md
python tools/make_maze_dataset.py --env antmaze-medium-diverse-v2 --expert assets/ant_expert.pt
