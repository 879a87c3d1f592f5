#!/usr/bin/env bash
# The paper-scale pipeline on one GPU, in as many device calls as it takes:
#   bash experiments/gpu_paper_pipeline.sh [SECONDS]        (default 540: fits one 10-minute call)
# Each stage resumes where the previous call stopped (data/paper and runs/paper are ignored by
# git, so they stay on a warm machine between calls): doi collect --config paper, then
# doi train --config paper (ε ∈ {0, 1, 2, 4}), then doi eval. When the time is up the stage in
# progress is stopped (its checkpoints keep the work) and what exists so far is packed into
# $OUT/paper_results.tar.gz (metrics, eval.json, report.md, figures; datasets and videos stay).
set -uo pipefail
budget=${1:-540}
start=$(date +%s)
left() { echo $(( budget - ($(date +%s) - start) )); }
source experiments/gpu_setup.sh || exit 1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
log="$OUT/paper_pipeline.log"
stage() {  # stage NAME DONE-FILE COMMAND...
  local name=$1 done_file=$2; shift 2
  [ -e "$done_file" ] && { echo "[$name] already complete" | tee -a "$log"; return 0; }
  local t; t=$(left)
  (( t > 30 )) || { echo "[$name] no time left in this call" | tee -a "$log"; return 1; }
  echo "[$name] running for at most ${t}s: $*" | tee -a "$log"
  timeout "$t" "$@" 2>&1 | tr '\r' '\n' | grep -v warp | tail -20 | tee -a "$log"
  [ -e "$done_file" ]
}
stage collect data/paper/expert.hdf5 python3 -m doi_jax.cli collect --config paper --out data/paper --no-progress \
  && stage train runs/paper/ratios.npz python3 -m doi_jax.cli train --data data/paper --config paper \
       --out runs/paper --epsilon 0 1 2 4 \
  && stage eval runs/paper/report.md python3 -m doi_jax.cli eval --run runs/paper --data data/paper \
       --episodes 64 --obstacle-episodes 64 --video-format gif
files=()
for f in data/paper/training/metrics.jsonl runs/paper/metrics.jsonl runs/paper/precompute.json \
         runs/paper/eval.json runs/paper/report.md runs/paper/figures; do [ -e "$f" ] && files+=("$f"); done
[ ${#files[@]} -gt 0 ] && tar czf "$OUT/paper_results.tar.gz" "${files[@]}"
echo "packed: ${files[*]:-nothing}" | tee -a "$log"
