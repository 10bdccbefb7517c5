#!/usr/bin/env bash
# How fast is the dataset generator? 1M planner transitions of pointmaze-medium-v2 (the default size), written as a
# Minari dataset into a throwaway folder; wall time and peak memory from GNU time. Writes docs/benchmarks/dataset_speed.md.
set -euo pipefail
cd "$(dirname "$0")/.."
export MINARI_DATASETS_PATH=$(mktemp -d)
trap 'rm -rf "$MINARI_DATASETS_PATH"' EXIT
LOG=$MINARI_DATASETS_PATH/log.txt
COMMAND="python tools/make_maze_dataset.py --env pointmaze-medium-v2 --num-steps 1000000 --dataset-id local/pointmaze/medium-speed-v0"
/usr/bin/time -f "wall %e s, peak RSS %M KiB" $COMMAND > $LOG 2>&1 || { cat $LOG; exit 1; }
LOAD=$(cut -d" " -f1 /proc/loadavg)
CPU=$(python -c "from experiment import cpu_description; print(cpu_description())")
{
  echo "# Dataset generator speed"
  echo
  echo "Written by \`bash benchmark/dataset_speed.sh\` on $(nproc --all) CPU cores of an $CPU (load average $LOAD at the end: other jobs share them when it is above 1), $(date -u +%Y-%m-%d), commit $(git rev-parse --short HEAD)."
  echo "Command: \`$COMMAND\` (target: under 3 minutes)."
  echo
  echo '```'
  grep -E "steps/s" $LOG | head -n 1 || true
  grep -E "^1,000,000/|^wrote|^wall" $LOG || true
  echo '```'
} > docs/benchmarks/dataset_speed.md
cat docs/benchmarks/dataset_speed.md
