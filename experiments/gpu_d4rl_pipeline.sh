#!/usr/bin/env bash
# DOI on the D4RL mixtures on one GPU, in as many device calls as it takes (each resumes where the last stopped):
#   bash experiments/gpu_d4rl_pipeline.sh [SECONDS] [ENV ...]     (default 540 s; walker2d halfcheetah ant)
# Needs the data of experiments/gpu_d4rl_collect.sh ($DATA/ENV-mixture: offline.hdf5, expert.hdf5, collect.json). For
# each env: `doi train --config d4rl --epsilon 0 0.5 1 2 4` (one vmapped program; checkpoints every 10 outer steps,
# so a call cut short loses at most that) into $RUNS/ENV, then `doi eval` (Monte Carlo in MJX, the normalised score
# per skill, ψ distances, torso-height spread, figures and a strip video), then `doi export`. What exists so far is packed into
# $OUT/d4rl_results.tgz after every call (config.json, metrics, precompute.json, eval.json, report.md, figures);
# each env's strip video is copied beside it as $OUT/ENV_all_skills.gif (or .mp4) when under 16 MiB (GIF tiles of
# 240 x 180 px: a Walker2d strip of 6 tiles x 150 frames is 7.8 MB, 12.3 MB at doi eval's 320 x 240), and its
# policies, exported by `doi export` (NumPy, for MuJoCo or a robot), as $OUT/ENV_policies.npz.
# On a fresh machine .carry/d4rl_small.tgz (gpu_d4rl_collect.sh's) is unpacked into DATA as there, and a mixture
# collected on an earlier machine (its collect.json and training/ came back, no .hdf5) is collected again first from
# the kept policies (`doi collect --config COLLECT_CONFIG --recipe mixture`, about a minute).
# Environment (optional): DATA (data/d4rl, as gpu_d4rl_collect.sh), RUNS (runs/d4rl), CONFIG (d4rl; d4rl_cpu
# with NO_GPU_SETUP=1 for a CPU run), TRAIN_ARGS and EVAL_ARGS (word-split, added to every doi train / doi eval after
# the env's own options of doi_jax/doi/config.py ENV_TRAIN_ARGS; a
# later option wins, e.g. EVAL_ARGS="--episodes 8"), COLLECT_CONFIG and COLLECT_ARGS (d4rl and none: as the
# collection was made), PY (python3).
source experiments/gpu_d4rl_common.sh 540 "$@"
D=${DATA:-data/d4rl}; R=${RUNS:-runs/d4rl}; CONFIG=${CONFIG:-d4rl}; PY=${PY:-python3}
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT" "$R"
log="$OUT/gpu_d4rl_pipeline.log"
unpack_carry "$D" "$log"
stage() {  # stage NAME DONE-FILE COMMAND...: runs COMMAND for the time left unless DONE-FILE exists
  local name=$1 done_file=$2; shift 2
  [ -e "$done_file" ] && { echo "[$name] already complete" | tee -a "$log"; return 0; }
  local t; t=$(( $(left) - 20 ))
  (( t > 30 )) || { echo "[$name] no time left in this call; run again to continue" | tee -a "$log"; return 3; }
  echo "[$name] $(date +%T) running for at most ${t}s: $*" | tee -a "$log"
  local t0; t0=$(date +%s)
  timeout "$t" "$@" 2>&1 | tr '\r' '\n' | grep -v warp | grep -v "^W[0-9]" | tail -40 | tee -a "$log"
  local rc=${PIPESTATUS[0]}
  echo "TIME $name: $(( $(date +%s) - t0 )) s (exit $rc)" | tee -a "$log"
  [ -e "$done_file" ] && return 0
  # cut short by the time limit (timeout: 124; doi's --max-seconds: 3): run again; any other failure is reported
  if [ "$rc" = 0 ] || [ "$rc" = 124 ] || [ "$rc" = 3 ]; then return 3; fi
  echo "[$name] failed (exit $rc): see the lines above" | tee -a "$log"; return "$rc"
}
status=0
for env in "${envs_list[@]}"; do
  data="$D/$env-mixture" run="$R/$env"
  if carried "$data"; then
    # collected on an earlier machine (its collect.json and PPO policies came back in the carry): the same data
    # again from the kept policies, no training
    # shellcheck disable=SC2086
    stage "$env data" "$data/expert.hdf5" $PY -m doi_jax.cli collect --config "${COLLECT_CONFIG:-d4rl}" --env "$env" \
        --recipe mixture --out "$data" --no-progress ${COLLECT_ARGS:-} || { status=$?; break; }
  fi
  if [ ! -e "$data/expert.hdf5" ]; then
    echo "[$env] no data at $data: run experiments/gpu_d4rl_collect.sh first" | tee -a "$log"; status=2; continue
  fi
  # the env's own measured options (doi_jax/doi/config.py ENV_TRAIN_ARGS), e.g. walker2d's --bc-weight-clip 10
  env_args=$($PY -c "import sys; from doi_jax.doi.config import env_train_args; print(' '.join(env_train_args(sys.argv[1])))" "$env")
  # shellcheck disable=SC2086
  stage "$env train" "$run/ratios.npz" $PY -m doi_jax.cli train --data "$data" --config "$CONFIG" --out "$run" \
      --epsilon 0 0.5 1 2 4 --no-progress $env_args ${TRAIN_ARGS:-} \
    && stage "$env eval" "$run/report.md" $PY -m doi_jax.cli eval --run "$run" --data "$data" --episodes 32 \
      --video-format gif --render-width 240 --render-height 180 ${EVAL_ARGS:-} \
    && stage "$env export" "$run/export/policies.npz" $PY -m doi_jax.cli export --run "$run" --data "$data"
  rc=$?
  if [ "$rc" != 0 ]; then status=$rc; [ "$rc" = 3 ] && break; fi
  if [ -e "$run/report.md" ]; then  # the headline of the report: π_E and the normalised score per ε
    grep -m1 "^SMODICE expert" "$run/report.md" | cut -c1-200 | sed "s/^/[$env] /" | tee -a "$log"
    grep -A7 "mean over skills of normalised score" "$run/report.md" | sed "s/^/[$env] /" | tee -a "$log"
  fi
done
files=()
# every env run on this machine so far, not only this call's: the tar is rewritten by each call
# (gpu_d4rl_run.sh calls this script once per env)
for dir in "$R"/*/; do
  env=$(basename "$dir")
  for f in "$R/$env/config.json" "$R/$env/metrics.jsonl" "$R/$env/precompute.json" "$R/$env/eval.json" \
           "$R/$env/report.md" "$R/$env/figures"; do
    [ -e "$f" ] && files+=("$f")
  done
  # every policy of the run as NumPy (`doi export`, under 1 MB): replayed or rendered later without the GPU
  if [ -e "$R/$env/export/policies.npz" ]; then cp "$R/$env/export/policies.npz" "$OUT/${env}_policies.npz"; fi
  # one strip per env, beside the tar (a GIF does not compress), when it fits what comes back (16 MiB a file)
  for v in "$R/$env"/videos/*_all_skills.gif "$R/$env"/videos/*_all_skills.mp4; do
    if [ -e "$v" ] && [ "$(stat -c %s "$v")" -lt 16000000 ]; then
      cp "$v" "$OUT/${env}_all_skills.${v##*.}"; break
    elif [ -e "$v" ]; then
      echo "[$env] $v is $(stat -c %s "$v") bytes, over the 16 MiB that come back: not copied" | tee -a "$log"
    fi
  done
done
if [ ${#files[@]} -gt 0 ]; then
  tar czf "$OUT/.d4rl_results.tgz.tmp" "${files[@]}" && mv -f "$OUT/.d4rl_results.tgz.tmp" "$OUT/d4rl_results.tgz"
fi
echo "[total] $(( $(date +%s) - start )) s, exit $status; packed ${#files[@]} paths" | tee -a "$log"
exit $status
