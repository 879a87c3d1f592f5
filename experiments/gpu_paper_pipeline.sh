#!/usr/bin/env bash
# The paper-scale pipeline on one GPU, in as many device calls as it takes:
#   bash experiments/gpu_paper_pipeline.sh [SECONDS]        (default 540: fits one 10-minute call)
# Each stage resumes where the previous call stopped (data/ and runs/ are ignored by git, so they
# stay on a warm machine between calls): doi collect, then doi train (ε ∈ {0, 1, 2, 4}), then
# doi eval, then the data's own DOMINO policies at the obstacle boxes (experiments/obstacle_geometry.py
# --data-policies: can any behaviour in the data pass them more often than π_E?). When the time is
# up the stage in progress is stopped (its checkpoints keep the work) and what exists so far is
# packed into $OUT/paper_results.tar.gz (metrics, eval.json, report.md, figures, the probe, a few
# videos; the datasets stay).
# Environment (optional): CONFIG (paper), DATA (data/$CONFIG), RUN (runs/$CONFIG), and extra
# options COLLECT_ARGS, TRAIN_ARGS, EVAL_ARGS (word-split), e.g.
#   COLLECT_ARGS="--domino.num-iterations 1200 --domino.checkpoint-iters 0 30 60 300 900 1200"
# PROBE_HEIGHTS (word-split, default "0.05 0.1"): the box heights of the data-policy probe.
# STUDY_ARGS (e.g. "--gp-weights 10 1 0 --reward-scales 1 4") adds a stage after collect:
# experiments/expert_ratio_study.py on the data, results in $DATA/expert_ratio_study.json (and $OUT).
# Carry .whl (and .gl, from experiments/make_gl_loader.sh, where the machine lacks a GL loader for EGL).
# NO_GPU_SETUP=1 skips experiments/gpu_setup.sh (a CPU dry run). Every call first checks the
# renderer (experiments/render_check.py → $OUT/render_check.gif, a few seconds).
set -uo pipefail
budget=${1:-540}
start=$(date +%s)
left() { echo $(( budget - ($(date +%s) - start) )); }
[ "${NO_GPU_SETUP:-0}" = 1 ] || { source experiments/gpu_setup.sh || exit 1; }
CONFIG=${CONFIG:-paper}; DATA=${DATA:-data/$CONFIG}; RUN=${RUN:-runs/$CONFIG}
PY=${PY:-python3}
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
log="$OUT/paper_pipeline.log"
stage() {  # stage NAME DONE-FILE COMMAND...
  local name=$1 done_file=$2; shift 2
  [ -e "$done_file" ] && { echo "[$name] already complete" | tee -a "$log"; return 0; }
  local t; t=$(left)
  (( t > 30 )) || { echo "[$name] no time left in this call" | tee -a "$log"; return 1; }
  echo "[$name] $(date +%T) running for at most ${t}s: $*" | tee -a "$log"
  local t0; t0=$(date +%s)
  timeout "$t" "$@" 2>&1 | tr '\r' '\n' | grep -v warp | tail -20 | tee -a "$log"
  echo "[$name] $(date +%T) stopped after $(( $(date +%s) - t0 ))s" | tee -a "$log"
  [ -e "$done_file" ]
}
$PY experiments/render_check.py "$OUT/render_check.gif" 2>&1 | grep -v warp | tail -2 | tee -a "$log"
study() {  # optional: η_E's mass on the expert rows against λ_gp / κ (pre-compute only)
  [ -n "${STUDY_ARGS:-}" ] || return 0
  # shellcheck disable=SC2086
  stage study "$DATA/expert_ratio_study.json" $PY experiments/expert_ratio_study.py --data "$DATA" \
      --config "$CONFIG" --out "$DATA/expert_ratio_study.json" $STUDY_ARGS
  (( $(left) > 30 ))  # a failed study does not hold up training; running out of time does
}
# shellcheck disable=SC2086
stage collect "$DATA/expert.hdf5" $PY -m doi_jax.cli collect --config "$CONFIG" --out "$DATA" --no-progress \
    ${COLLECT_ARGS:-} \
  && study \
  && stage train "$RUN/ratios.npz" $PY -m doi_jax.cli train --data "$DATA" --config "$CONFIG" \
       --out "$RUN" --epsilon 0 1 2 4 ${TRAIN_ARGS:-} \
  && stage eval "$RUN/report.md" $PY -m doi_jax.cli eval --run "$RUN" --data "$DATA" \
       --episodes 64 --obstacle-episodes 64 --video-format gif ${EVAL_ARGS:-} \
  && stage probe "$RUN/obstacle_data_policies.json" $PY experiments/obstacle_geometry.py --run "$RUN" \
       --data "$DATA" --heights ${PROBE_HEIGHTS:-0.05 0.1} --widths 0.3 0.6 --episodes 64 --data-policies -1 \
       --out "$RUN/obstacle_data_policies.json"
files=()
for f in "$DATA/training/metrics.jsonl" "$DATA/collect.json" "$RUN/config.json" "$RUN/metrics.jsonl" \
         "$RUN/precompute.json" "$RUN/eval.json" "$RUN/report.md" "$RUN/figures" \
         "$RUN/obstacle_data_policies.json"; do
  [ -e "$f" ] && files+=("$f")
done
[ -e "$DATA/expert_ratio_study.json" ] && cp "$DATA/expert_ratio_study.json" "$OUT/"
[ ${#files[@]} -gt 0 ] && tar czf "$OUT/paper_results.tar.gz" "${files[@]}"
echo "packed: ${files[*]:-nothing}" | tee -a "$log"
# One strip of all skills comes back beside the tarball when it is small enough to be fetched.
for v in "$RUN"/videos/*_all_skills.gif; do
  [ -e "$v" ] && [ "$(stat -c %s "$v")" -lt 12000000 ] && { cp "$v" "$OUT/"; echo "copied $v" | tee -a "$log"; break; }
done
[ -e "$RUN/report.md" ] && [ -e "$RUN/obstacle_data_policies.json" ]  # the exit status: is every stage done?
