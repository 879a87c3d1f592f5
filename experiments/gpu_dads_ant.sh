#!/usr/bin/env bash
# off-DADS on the ant (the papers' x-y set-up, `doi dads train --config ant`) on one GPU, in one device call:
#   bash experiments/gpu_dads_ant.sh [SECONDS]            (default 560)
# Trains for at most the time left less RESERVE seconds (--max-seconds; default 170, for the evaluation at the end of
# training and the planner), evaluates (videos as small gifs, every second step: the GPU machine has no
# ffmpeg, and what comes back from a call is limited), then `doi dads plan`. A run stopped by
# the time limit says at which iteration in done.json and eval.json. The small part of the run — config.json,
# done.json, metrics.jsonl, policy/, eval.json, skills.png, videos/all_skills.gif (every skill in a grid), plan.json,
# plan.png, plan.gif — is packed into
# $OUT/dads_ant.tgz (`doi dads eval|plan --run` work on it anywhere); the whole-state checkpoint (replay buffer
# included, about 0.5 GB) stays on the machine.
# Environment (optional): RUN (runs/dads_ant), TRAIN_ARGS / PLAN_ARGS (word-split, added to the commands), PY.
set -uo pipefail
budget=${1:-560}
start=$(date +%s)
left() { echo $(( budget - ($(date +%s) - start) )); }
[ "${NO_GPU_SETUP:-0}" = 1 ] || { source experiments/gpu_setup.sh || exit 1; }
export PYTHONUNBUFFERED=1
R=${RUN:-runs/dads_ant}; PY=${PY:-python3}; OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
log="$OUT/gpu_dads_ant.log"
run_logged() {  # the command's output, line by line into the log (a call cut short keeps what was printed); its status
  "$@" 2>&1 | grep --line-buffered -v -e warp -e "^W[0-9]" | tee -a "$log"
  return "${PIPESTATUS[0]}"
}
pack() {
  [ -e "$R/done.json" ] || return 0
  local have=()
  for f in config.json done.json metrics.jsonl policy eval.json skills.png videos/all_skills.gif plan.json plan.png plan.gif; do
    [ -e "$R/$f" ] && have+=("$f")
  done
  tar czf "$OUT/.dads_ant.tgz.tmp" -C "$R" "${have[@]}" && mv -f "$OUT/.dads_ant.tgz.tmp" "$OUT/dads_ant.tgz"
}
train_s=$(( $(left) - ${RESERVE:-170} ))
echo "[train] $(date +%T) for at most ${train_s}s" | tee -a "$log"
# shellcheck disable=SC2086
(( train_s > 30 )) && run_logged timeout $(( $(left) - 40 )) $PY -m doi_jax.cli dads train --config ant --out "$R" \
    --no-progress --video-format gif --render-height 144 --render-width 192 --video-stride 2 --max-seconds "$train_s" ${TRAIN_ARGS:-}
tail -n 1 "$R/metrics.jsonl" 2>/dev/null | cut -c1-400 | tee -a "$log"
pack
status=1
if [ -e "$R/done.json" ] && (( $(left) > 40 )); then
  echo "[plan] $(date +%T)" | tee -a "$log"
  rm -f "$R/plan.json" "$R/plan.png" "$R/plan.gif"  # a plan that fails here must not ship an earlier call's
  # shellcheck disable=SC2086
  run_logged timeout $(( $(left) - 15 )) $PY -m doi_jax.cli dads plan --run "$R" --video-format gif \
      --render-height 144 --render-width 192 --video-stride 2 ${PLAN_ARGS:-}
  status=$?
  pack
fi
ls -la "$OUT" | tee -a "$log"
echo "[done] plan status $status" | tee -a "$log"
exit "$status"
