#!/usr/bin/env bash
# One device call: every benchmark, each under its own time limit, results tee'd into $OUT.
#   bash experiments/gpu_benchmarks.sh [env] [doi] [domino] [ppo]      (default: all)
set -uo pipefail
source experiments/gpu_setup.sh || exit 1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
what=${*:-env doi domino ppo}
for w in $what; do
  case $w in
    env)    timeout 150 python3 experiments/bench_env.py --num-envs 1024 4096 8192 --steps 100 --repeats 2 \
              --json "$OUT/bench_env.json" 2>&1 | grep -v warp | tee "$OUT/bench_env.txt" ;;
    doi)    timeout 240 python3 experiments/bench_doi.py --outer 3 --out "$OUT/bench_doi.json" 2>&1 \
              | grep -v warp | tee "$OUT/bench_doi.txt" ;;
    domino) timeout 200 python3 experiments/bench_domino.py --iterations 10 --out "$OUT/bench_domino.json" 2>&1 \
              | grep -v warp | tail -40 | tee "$OUT/bench_domino.txt" ;;
    ppo)    timeout 300 python3 experiments/ppo_learnability.py --out "$OUT/ppo.json" 2>&1 | grep -v warp \
              | tail -40 | tee "$OUT/ppo.txt" ;;
  esac
done
