#!/usr/bin/env bash
# D4RL locomotion data on one GPU, in as many device calls as it takes (each resumes where the last stopped):
#   bash experiments/gpu_d4rl_collect.sh [SECONDS] [ENV ...]      (default 480 s; walker2d halfcheetah ant)
# For each env: `doi collect --config d4rl --recipe mixture` trains the Brax-PPO expert (Brax's published settings,
# doi_jax/collection/ppo_expert.py) into $D/ENV-mixture/training, in 5 segments, stopping between segments before
# the call's time is up (exit 3 = run again); then the recipes random, medium and expert are re-collected from that
# training folder (--ppo-checkpoint, no training). Every step prints its wall time ("TIME ..."). Once an env's data
# exist and time is left, a benchmark runs our PPO trainer and bare brax ppo.train on the same env with the same
# settings, each in a fresh process (BENCH_ROUNDS rounds, default 1, the order alternating between rounds), and
# prints "BENCH ...": their env steps/s and wall times and the ratios, plus the recorded run's rates against the
# bare one (doi_jax.collection.d4rl.benchmark) -> $OUT/bench_ENV.json.
# After every call the small part (each ENV-mixture/training: policies, segments, metrics, evaluation; every
# collect.json; the bench JSONs) is packed into $OUT/d4rl_small.tgz: carried back as .carry/d4rl_small.tgz, a fresh
# machine continues from the finished segments. A recipe whose collect.json came back counts as done there: its .hdf5
# files are not made again unless RECOLLECT=1 (the same bytes from the kept policies for the same expert checkpoint:
# a collection made before --expert-checkpoint existed used the last one, COLLECT_ARGS="--expert-checkpoint last");
# gpu_d4rl_pipeline.sh makes the mixture again itself when it needs it.
# RECIPES (word-split, default "mixture random medium expert") picks which recipes this call collects, e.g.
# RECIPES=mixture when the call should leave time for gpu_d4rl_pipeline.sh (the others need the finished expert only);
# BENCH=0 leaves the benchmark out.
# CONFIG picks the named config (default d4rl; d4rl_smoke: a CPU check of this script). COLLECT_ARGS (word-split)
# is added to every `doi collect`, e.g. "--ppo.segments 10" if one segment does not fit a call (the TIME lines and
# "ppo segment k/5 done: ... s" say how long they take; a changed config needs a fresh $D or --force).
source experiments/gpu_d4rl_common.sh 480 "$@"
D=${DATA:-data/d4rl}; PY=${PY:-python3}; OUT=${OUT:-/tmp/out}; mkdir -p "$OUT" "$D"
# One persistent XLA cache for every call and process: a resumed segment, the second ppo.train of a run and the
# re-collections reuse the compiled programs instead of compiling them again.
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$D/.jax_cache}
log="$OUT/gpu_d4rl_collect.log"
unpack_carry "$D" "$log"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null | sed 's/^/[gpu] /' | tee -a "$log"
pack() {  # the PPO runs (policies, metrics, evaluation; the segment state only where training is unfinished) and
          # every collect.json and bench JSON; no .hdf5 (re-collected from the kept policies, same bytes)
  (cd "$D" && {
    for t in ./*-mixture/training; do
      [ -d "$t" ] || continue
      find "$t" -type f ! -name '.*.tmp' ! -path '*/segments/*.msgpack'
      # resuming needs only the last finished segment's state (policy, value net and normaliser, ~1 MB); a
      # segment is finished once its K.json is written (after K.msgpack)
      if [ ! -e "$t/done.json" ]; then
        last=$(ls "$t"/segments/*.json 2>/dev/null | sort -V | tail -1)
        [ -n "$last" ] && [ -e "${last%.json}.msgpack" ] && echo "${last%.json}.msgpack"
      fi
    done
    ls ./*-*/collect.json ./bench_*.json 2>/dev/null || true  # either may match nothing yet
  } > .pack.list && tar czf "$OUT/.d4rl_small.tgz.tmp" -T .pack.list && mv -f "$OUT/.d4rl_small.tgz.tmp" "$OUT/d4rl_small.tgz")
  cp "$D"/bench_*.json "$OUT"/ 2>/dev/null || true
}
# finished: the data are here. kept: the collection finished on an earlier machine and its collect.json came back in
# the carry, but not its .hdf5 files: nothing to do for this script unless RECOLLECT=1 (gpu_d4rl_pipeline.sh makes
# the mixture again from the kept policies when it needs it).
finished() { [ -e "$1/offline.hdf5" ] && [ -e "$1/expert.hdf5" ] && grep -q '"results"' "$1/collect.json" 2>/dev/null; }
kept() { [ "${RECOLLECT:-0}" != 1 ] && carried "$1"; }
status=0
for env in "${envs_list[@]}"; do
  for recipe in ${RECIPES:-mixture random medium expert}; do
    dir="$D/$env-$recipe"
    if finished "$dir"; then echo "[done] $dir" | tee -a "$log"; continue; fi
    if kept "$dir"; then echo "[done] $dir (collected on an earlier machine; RECOLLECT=1 makes its .hdf5 again)" | tee -a "$log"; continue; fi
    t_left=$(left)
    if (( t_left < 90 )); then
      echo "[stop] $(date +%T) time is up; run again to continue" | tee -a "$log"; status=3; break 2
    fi
    extra=()
    [ "$recipe" = mixture ] || extra=(--ppo-checkpoint "$D/$env-mixture/training")
    t0=$(date +%s)
    echo "[collect] $(date +%T) $env $recipe for at most $(( t_left - 30 ))s" | tee -a "$log"
    timeout $(( t_left - 30 )) $PY -m doi_jax.cli collect --config "${CONFIG:-d4rl}" --env "$env" --recipe "$recipe" --out "$dir" \
        --no-progress --max-seconds $(( t_left > 91 ? t_left - 90 : 1 )) "${extra[@]}" ${COLLECT_ARGS:-} 2>&1 \
      | grep -v warp | grep -v "^W[0-9]" | tail -30 | tee -a "$log"
    rc=${PIPESTATUS[0]}
    echo "TIME $env $recipe: $(( $(date +%s) - t0 )) s (exit $rc)" | tee -a "$log"
    pack
    if [ "$rc" = 3 ] || [ "$rc" = 124 ]; then
      echo "[stop] $env: PPO training stopped for time; run this script again to continue" | tee -a "$log"; status=3; break 2
    elif [ "$rc" != 0 ]; then
      status=$rc; break 2
    fi
  done
  bench="$D/bench_$env.json"
  if [ "${BENCH:-1}" = 0 ]; then
    :  # BENCH=0: no benchmark in this call (gpu_d4rl_run.sh runs it after the DOI pipeline)
  elif [ -e "$bench" ]; then
    $PY - "$bench" <<'EOF' | tee -a "$log"
import json, sys
r = json.load(open(sys.argv[1]))
if "ratio_same_run_steady" in r:
  print(f"BENCH {r['env']} (earlier call, same run): ours steady {r['ours_now_steady_sps']:,.0f} env steps/s, "
        f"{r['ours_now_wall_s']:.0f} s | bare ppo.train steady {r['bare_steady_sps']:,.0f}, {r['bare_wall_s']:.0f} s | "
        f"ratio ours/bare: steady {r['ratio_same_run_steady']:.3f}, wall {r['ratio_same_run_wall']:.3f}")
print(f"BENCH {r['env']} (earlier call, the recorded run): ours steady {r['ours_steady_sps']:,.0f} env steps/s, training end to end "
      f"{r['ours_train_sps']:,.0f}, collection {r['ours_collection_sps']:,.0f} | bare ppo.train steady "
      f"{r['bare_steady_sps']:,.0f} | ratio ours/bare: steady {r['ratio_steady']:.3f}, training "
      f"{r['ratio_train']:.3f}, collection {r['ratio_collection']:.3f}")
EOF
  elif finished "$D/$env-mixture" || kept "$D/$env-mixture"; then
    # our trainer, then bare ppo.train, each in a fresh process for 2 of our checkpoint intervals (about 2/4 of
    # one segment) plus its compilation and start-up; BENCH_ROUNDS rounds (default 1), the order alternating
    rounds=${BENCH_ROUNDS:-1}
    need=$($PY -c "import json; s = json.load(open('$D/$env-mixture/training/done.json'))['segments']
print(int((max(r['seconds'] for r in s) * 1.2 + 170) * $rounds))")
    if (( $(left) > need + 30 )); then
      t0=$(date +%s)
      echo "[bench] $(date +%T) $env: our PPO trainer and bare brax ppo.train, each in a fresh process, $rounds round(s) (needs ~${need}s)" | tee -a "$log"
      timeout $(( $(left) - 20 )) $PY -m doi_jax.collection.d4rl --bench "$D/$env-mixture" --rounds "$rounds" \
        --json "$bench" 2>&1 | grep -v warp | grep -v "^W[0-9]" | tail -12 | tee -a "$log"
      echo "TIME $env bench: $(( $(date +%s) - t0 )) s" | tee -a "$log"
      pack
    else
      echo "[bench] $env: skipped for time (needs ~${need}s, $(left)s left); runs on the next call" | tee -a "$log"
    fi
  fi
done
# The reference returns so far (normalised score = 100 (R - random) / (expert - random)).
$PY - "$D" <<'EOF' | tee -a "$log"
import json, pathlib, sys
for f in sorted(pathlib.Path(sys.argv[1]).glob("*-*/collect.json")):
  r = json.loads(f.read_text()).get("results")
  if r:
    ref = r["reference_returns"]
    print(f"[returns] {f.parent.name}: random {ref['random']:.1f}, expert {ref['expert']:.1f}, medium "
          f"{r['medium']['return']:.1f} (checkpoint {r['medium']['checkpoint']:,}, "
          f"{r['medium']['fraction_of_expert'] or float('nan'):.2f} of the expert); PPO {r['ppo']['total_steps']:,} steps in "
          f"{r['ppo']['train_seconds']:.0f} s; rows {r['rows']}")
EOF
echo "[total] $(( $(date +%s) - start )) s, exit $status" | tee -a "$log"
exit $status
