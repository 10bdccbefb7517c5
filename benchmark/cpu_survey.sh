#!/usr/bin/env bash
# The speed measurements for a CPU not measured yet, in one command: the float32 GEMM routes for the critic ensemble
# (benchmark/gemm_routes.py), whole ExPLORe env steps against the JAX worker of the official update's structure
# (benchmark/vs_jax.py --end-to-end, UTD 2 and 20, eager and compiled) and the update against its float32 floor
# (benchmark/update_flops.py), one thread each. Writes docs/benchmarks/cpus/<cpu>/ (gemm_routes.md,
# vs_jax_end_to_end.md and .json, update_flops.md), <cpu> naming the model, family, model
# number and ISA flags, so that each CPU the project meets keeps its own tables. Makes the JAX venv first if
# JAXVENV (default /tmp/jaxvenv) lacks it (pip). Both cores should be otherwise idle. The full run was not
# timed here; SMOKE=1 took 1 min 4 s on an AMD EPYC (family 25 model 1), the other core running a training job.
#   JAXVENV=/path/to/venv bash benchmark/cpu_survey.sh
# A smoke run of the pipeline (two short rounds, the small shapes, into /tmp/cpu_survey): SMOKE=1
set -euo pipefail
cd "$(dirname "$0")/.."
JAXVENV=${JAXVENV:-/tmp/jaxvenv}
if ! "$JAXVENV/bin/python" -c "import jax, flax, optax, ogbench" 2> /dev/null; then
  echo "making the JAX venv in $JAXVENV (the versions benchmark/jax_rlpd_worker.py names)"
  python3 -m venv "$JAXVENV"
  "$JAXVENV/bin/pip" install -q "jax==0.4.30" "jaxlib==0.4.30" "flax==0.10.0" "optax==0.2.3" "numpy==1.26.4" \
    "ogbench==1.2.2" "mujoco==3.11.0" "dm_control==1.0.44" "gymnasium==1.4.0"
fi
CPU=$(python -c "
import re, sys
from experiment import cpu_description
print(re.sub(r'[^a-z0-9]+', '-', cpu_description().lower()).strip('-'))")
OUT=docs/benchmarks/cpus/$CPU
GEMM=() VS_JAX=(--utd 2 20) FLOPS=()
if [ "${SMOKE:-0}" = 1 ]; then
  OUT=/tmp/cpu_survey/$CPU
  GEMM=(--rounds 2 --batches 256 --widths 64 --no-inductor --no-mkl-env)
  VS_JAX=(--utd 2 --rounds 2 --calls 1)
  FLOPS=(--utd 2 --rounds 1)
fi
# written into a folder of its own first: a survey that fails half-way leaves no half-filled $OUT
PARTIAL=$OUT.partial
rm -rf "$PARTIAL" && mkdir -p "$PARTIAL"
trap 'rm -rf "$PARTIAL"' EXIT
echo "measuring $CPU into $OUT"
OMP_NUM_THREADS=1 python benchmark/gemm_routes.py --jax-python "$JAXVENV/bin/python" --out "$PARTIAL/gemm_routes.md" \
  ${GEMM[@]+"${GEMM[@]}"}
python benchmark/vs_jax.py --jax-python "$JAXVENV/bin/python" --threads 1 --variants eager compile --end-to-end \
  --out "$PARTIAL/vs_jax_end_to_end" "${VS_JAX[@]}"
OMP_NUM_THREADS=1 python benchmark/update_flops.py --out "$PARTIAL/update_flops.md" ${FLOPS[@]+"${FLOPS[@]}"}
rm -rf "$OUT" && mv "$PARTIAL" "$OUT"
sed -i "s#$PARTIAL/#$OUT/#g" "$OUT"/*.md "$OUT"/*.json  # the commands the files name write where the files now are
echo "wrote $OUT"
