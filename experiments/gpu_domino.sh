#!/usr/bin/env bash
# DOMINO by the paper's recipe on one GPU, in as many device calls as it takes (each resumes):
#   bash experiments/gpu_domino.sh [SECONDS]            (default 560)
# Trains `doi collect --config paper` into data/paper (2000 iterations, checkpoints 0/50/100/500/
# 1500/2000, then the 1M-row offline and expert files), and packs the small part — the policy
# checkpoints, metrics.jsonl, done.json, collect.json — into $OUT/domino_policies.tgz after every
# call (and every minute while it trains, so a call cut short still brings the latest back), so the
# checkpoints survive the machine: carry that file back as .carry/domino_policies.tgz
# and a fresh machine continues from it (training/resume_portable: the learners, new env resets).
# With time left once the data exist, it runs
# experiments/policy_study.py on them (STUDY_ARGS, word-split) → $OUT/policy_study_paper.json.
set -uo pipefail
budget=${1:-560}
start=$(date +%s)
left() { echo $(( budget - ($(date +%s) - start) )); }
[ "${NO_GPU_SETUP:-0}" = 1 ] || { source experiments/gpu_setup.sh || exit 1; }
export PYTHONUNBUFFERED=1
D=${DATA:-data/paper}; PY=${PY:-python3}; OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
log="$OUT/gpu_domino.log"
if [ ! -e "$D/training" ] && [ -e .carry/domino_policies.tgz ]; then
  mkdir -p "$D" && tar xzf .carry/domino_policies.tgz -C "$D" && echo "[carry] unpacked into $D" | tee -a "$log"
fi
pack() {  # the small part of the training folder, written under a temporary name, then renamed
  [ -d "$D/training" ] || return 0
  tar czf "$OUT/.domino_policies.tgz.tmp" --exclude=resume --exclude=tb --exclude='*orbax-checkpoint-tmp*' \
      -C "$D" collect.json training 2>/dev/null && mv -f "$OUT/.domino_policies.tgz.tmp" "$OUT/domino_policies.tgz"
}
( while sleep 60; do pack; done ) </dev/null >/dev/null 2>&1 & packer=$!
stop_packer() { pkill -P "$packer" 2>/dev/null; kill "$packer" 2>/dev/null; wait "$packer" 2>/dev/null; }
trap stop_packer EXIT
echo "[collect] $(date +%T) for at most $(( $(left) - 25 ))s" | tee -a "$log"
# shellcheck disable=SC2086
timeout $(( $(left) - 25 )) $PY -m doi_jax.cli collect --config "${CONFIG:-paper}" --out "$D" --no-progress ${COLLECT_ARGS:-} 2>&1 \
  | grep -v warp | tail -8 | tee -a "$log"
tail -n 1 "$D/training/metrics.jsonl" 2>/dev/null | cut -c1-300 | tee -a "$log"
if [ -e "$D/expert.hdf5" ] && [ -n "${STUDY_ARGS:-}" ] && (( $(left) > 120 )); then
  echo "[study] $(date +%T) for at most $(( $(left) - 20 ))s: $STUDY_ARGS" | tee -a "$log"
  # shellcheck disable=SC2086
  timeout $(( $(left) - 20 )) $PY experiments/policy_study.py --data "$D" --config "${STUDY_CONFIG:-paper}" \
      --out "$OUT/policy_study_paper.json" $STUDY_ARGS 2>&1 | grep -v warp | tail -25 | tee -a "$log"
fi
stop_packer
pack
ls -la "$OUT" | tee -a "$log"
[ -e "$D/training/done.json" ]
