# Sourced by the sweep scripts (benchmark/antmaze_cpu.sh, benchmark/cube_cpu.sh): skills already made for another
# number of pretraining steps are refused up front, not reused as if they were the ones asked for.
check_steps() {  # <skills folder> <steps asked for> <the variable that asks>
  [ -f $1/skills.pt ] || return 0
  python -c "
import sys, torch
made = torch.load(sys.argv[1], weights_only=True).get('args', {}).get('offline_steps')
if made != int(sys.argv[2]):
    sys.exit(f'error: {sys.argv[1]} was pretrained for {made} steps, not {sys.argv[3]}={sys.argv[2]}: pass '
             f'{sys.argv[3]}={made}, or delete {sys.argv[1]} and the sweep runs that used it')" $1/skills.pt $2 $3
}
