#!/usr/bin/env bash
# The D4RL experiments in as few device calls as possible, the DOI results first:
#   bash experiments/gpu_d4rl_run.sh [SECONDS] [ENV ...]        (default 580 s; walker2d halfcheetah ant)
# One budget for the whole call. For each env in turn:
#   1. gpu_d4rl_collect.sh with RECIPES=mixture BENCH=0: the PPO expert's remaining segments, then the mixture;
#   2. gpu_d4rl_pipeline.sh: doi train (ε ∈ {0, 0.5, 1, 2, 4}), doi eval, doi export on that mixture;
#   3. gpu_d4rl_collect.sh: the recipes random, medium and expert, then the benchmark against bare ppo.train.
# Step 2 is skipped for an env whose results are already in the repository (experiments/results/d4rl/ENV/doi/
# report.md; RERUN=1 runs it again): the DOI run itself is not carried between machines, only what it reports.
# When a step stops for time (exit 3) the call ends with exit 3: carry $OUT/d4rl_small.tgz back as
# .carry/d4rl_small.tgz and run the same command on the next machine, which continues from the finished PPO
# segments and recipes. Any other failure ends the call with that step's exit code. What comes back is what the
# two scripts leave in $OUT (d4rl_small.tgz, d4rl_results.tgz, ENV_all_skills.gif, ENV_policies.npz, bench and logs).
# Environment: as the two scripts (DATA, RUNS, OUT, PY, COLLECT_ARGS, TRAIN_ARGS, EVAL_ARGS), with
# COLLECT_CONFIG (d4rl; d4rl_smoke for a CPU check) for the collection and TRAIN_CONFIG (d4rl; d4rl_cpu) for doi train.
source experiments/gpu_d4rl_common.sh 580 "$@"
export NO_GPU_SETUP=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"; export OUT
log="$OUT/gpu_d4rl_run.log"
cc=${COLLECT_CONFIG:-d4rl}
step() {  # step NAME SCRIPT ENV: `bash SCRIPT SECONDS-LEFT ENV`; its exit code
  local name=$1 script=$2 env=$3
  local t; t=$(left)
  echo "[run] $(date +%T) $name with ${t}s left" | tee -a "$log"
  (( t > 60 )) || { echo "[run] $name: no time left in this call; run again to continue" | tee -a "$log"; return 3; }
  bash "$script" "$t" "$env"
}
status=0
for env in "${envs_list[@]}"; do
  CONFIG=$cc RECIPES=mixture BENCH=0 step "$env collect (mixture)" experiments/gpu_d4rl_collect.sh "$env"
  rc=$?; [ "$rc" = 0 ] || { status=$rc; break; }
  if [ -e "experiments/results/d4rl/$env/doi/report.md" ] && [ "${RERUN:-0}" != 1 ]; then
    echo "[run] $env: DOI results already in experiments/results/d4rl/$env/doi (RERUN=1 runs them again)" | tee -a "$log"
  else
    CONFIG=${TRAIN_CONFIG:-d4rl} COLLECT_CONFIG=$cc step "$env DOI pipeline" experiments/gpu_d4rl_pipeline.sh "$env"
    rc=$?; [ "$rc" = 0 ] || { status=$rc; break; }
  fi
  CONFIG=$cc step "$env recipes and benchmark" experiments/gpu_d4rl_collect.sh "$env"
  rc=$?; [ "$rc" = 0 ] || { status=$rc; break; }
done
echo "[run] total $(( $(date +%s) - start )) s, exit $status" | tee -a "$log"
exit $status
