#!/usr/bin/env bash
# GPU evaluation of a trained run (MJX Monte Carlo, obstacle test, figures, videos, report.md):
#   bash experiments/eval_gpu.sh RUN [DATA] [more `doi eval` options, e.g. --seeds 3 --fixed-sigma-run RUN_FS]
# Writes RUN/eval.json, RUN/figures/, RUN/videos/, RUN/report.md. Rendering uses EGL (set by gpu_setup.sh).
set -euo pipefail
RUN=${1:?usage: eval_gpu.sh RUN [DATA] [options]}
shift
DATA_ARGS=()
if [[ $# -gt 0 && $1 != --* ]]; then DATA_ARGS=(--data "$1"); shift; fi
source experiments/gpu_setup.sh
python -m doi_jax.cli eval --run "$RUN" "${DATA_ARGS[@]}" --episodes 64 --obstacle-episodes 64 "$@"
