"""The D4RL device-call scripts (experiments/gpu_d4rl_*.sh): what they run, in which order, and how they stop.

The scripts run as they are, from a copy of experiments/ in a temporary folder, with PY set to a stand-in that
logs every `-m doi_jax...` command and writes the files the real one would (the real Python runs everything
else: the scripts' own inline Python). The real commands are exercised by the CPU smoke runs of
experiments/results/d4rl_cpu/ and on the GPU; this checks the orchestration: the DOI pipeline right after the
mixture, the other recipes and the benchmark after it, the skip of an env whose results are in the repository,
exit 3 when the time is up and a failure's own exit code.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ["gpu_d4rl_run.sh", "gpu_d4rl_collect.sh", "gpu_d4rl_pipeline.sh", "gpu_d4rl_common.sh"]

# Stand-in for `python`: `-m doi_jax.cli CMD ...` and `-m doi_jax.collection.d4rl --bench ...` are logged and
# make their outputs; anything else (-c, - with a script on stdin) goes to the real interpreter.
FAKE_PY = r"""#!/usr/bin/env bash
if [ "$1" = -m ] && { [ "$2" = doi_jax.cli ] || [ "$2" = doi_jax.collection.d4rl ]; }; then
  mod=$2; shift 2
  echo "$*" >> "$FAKE_LOG"
  cmd=$1; out=; run=; json=
  while [ $# -gt 0 ]; do
    case $1 in --out) out=$2; shift;; --run) run=$2; shift;; --json) json=$2; shift;; esac; shift
  done
  [ "${FAKE_FAIL:-}" = "$cmd" ] && { echo "stand-in: $cmd fails"; exit 7; }
  case $cmd in
    collect)
      mkdir -p "$out/training"
      : > "$out/offline.hdf5"; : > "$out/expert.hdf5"
      echo '{"segments": [{"seconds": 1.0}]}' > "$out/training/done.json"
      echo '{"results": {"reference_returns": {"random": 1.0, "expert": 10.0},
             "medium": {"return": 4.0, "checkpoint": 5, "fraction_of_expert": 0.4},
             "ppo": {"total_steps": 10, "train_seconds": 1.0}, "rows": {"offline": 3}}}' > "$out/collect.json";;
    train) mkdir -p "$out"; : > "$out/ratios.npz"; echo '{}' > "$out/config.json";;
    eval) printf 'SMODICE expert: normalised score 90\n' > "$run/report.md";;
    export) mkdir -p "$run/export"; : > "$run/export/policies.npz";;
    --bench) echo '{"env": "e", "ours_steady_sps": 1, "ours_train_sps": 1, "ours_collection_sps": 1,
               "bare_steady_sps": 1, "ratio_steady": 1, "ratio_train": 1, "ratio_collection": 1}' > "$json";;
  esac
  exit 0
fi
exec "$REAL_PY" "$@"
"""


def _setup(tmp_path, done_envs=(), carry=False):
  work = tmp_path / "work"
  (work / "experiments").mkdir(parents=True)
  for s in SCRIPTS:
    shutil.copy(ROOT / "experiments" / s, work / "experiments" / s)
  for env in done_envs:  # results already kept in the repository
    p = work / "experiments" / "results" / "d4rl" / env / "doi"
    p.mkdir(parents=True)
    (p / "report.md").write_text("kept\n")
  fake = tmp_path / "fake_python"
  fake.write_text(FAKE_PY)
  fake.chmod(0o755)
  (tmp_path / "data").mkdir()
  if carry:  # what an earlier machine brought back: halfcheetah's finished PPO run and collect.json, no .hdf5
    packed = tmp_path / "packed" / "halfcheetah-mixture"
    (packed / "training").mkdir(parents=True)
    (packed / "training" / "done.json").write_text('{"segments": [{"seconds": 1.0}]}')
    (packed / "collect.json").write_text('{"results": {}}')
    (work / ".carry").mkdir()
    subprocess.run(["tar", "czf", str(work / ".carry" / "d4rl_small.tgz"), "-C", str(tmp_path / "packed"), "."],
                   check=True)
  else:
    (tmp_path / "data" / ".unpacked").touch()  # no carry to unpack
  env = {**os.environ, "NO_GPU_SETUP": "1", "PY": str(fake), "REAL_PY": sys.executable,
         "FAKE_LOG": str(tmp_path / "calls.log"), "DATA": str(tmp_path / "data"),
         "RUNS": str(tmp_path / "runs"), "OUT": str(tmp_path / "out")}
  return work, env


def _run(work, env, *args, **extra):
  r = subprocess.run(["bash", "experiments/gpu_d4rl_run.sh", *args], cwd=work, env={**env, **extra},
                     capture_output=True, text=True, timeout=120)
  log = Path(env["FAKE_LOG"])
  calls = [line.split()[0] + ("" if line.split()[0] != "collect" else " " + line.split()[line.split().index("--recipe") + 1])
           for line in (log.read_text().splitlines() if log.exists() else [])]
  return r, calls


def test_doi_pipeline_runs_right_after_the_mixture_and_a_kept_env_skips_it(tmp_path):
  work, env = _setup(tmp_path, done_envs=["walker2d"])
  r, calls = _run(work, env, "500", "halfcheetah", "walker2d")
  assert r.returncode == 0, r.stdout + r.stderr
  assert calls == ["collect mixture", "train", "eval", "export", "collect random", "collect medium",
                   "collect expert", "--bench",
                   # walker2d: its DOI results are in the repository, so no train / eval / export
                   "collect mixture", "collect random", "collect medium", "collect expert", "--bench"]
  out = tmp_path / "out"
  assert (out / "halfcheetah_policies.npz").exists() and (out / "d4rl_small.tgz").exists()
  assert "DOI results already in experiments/results/d4rl/walker2d/doi" in r.stdout
  # the same command again on the same machine: everything is done, nothing runs
  r2, calls2 = _run(work, env, "500", "halfcheetah", "walker2d")
  assert r2.returncode == 0 and calls2 == calls, r2.stdout


def test_pipeline_tar_keeps_every_env_run_on_the_machine(tmp_path):
  work, env = _setup(tmp_path)
  r, _ = _run(work, env, "500", "halfcheetah", "ant")
  assert r.returncode == 0, r.stdout + r.stderr
  names = subprocess.run(["tar", "tzf", str(tmp_path / "out" / "d4rl_results.tgz")], capture_output=True,
                         text=True, check=True).stdout
  assert "halfcheetah/report.md" in names and "ant/report.md" in names


def test_time_up_exits_3_before_starting_anything(tmp_path):
  work, env = _setup(tmp_path)
  r, calls = _run(work, env, "40", "ant")
  assert r.returncode == 3 and calls == [], r.stdout
  assert "no time left in this call; run again to continue" in r.stdout


@pytest.mark.parametrize("failing", ["train", "collect"])
def test_a_failure_stops_the_call_with_its_exit_code(tmp_path, failing):
  work, env = _setup(tmp_path)
  r, calls = _run(work, env, "500", "halfcheetah", "ant", FAKE_FAIL=failing)
  assert r.returncode == 7, r.stdout + r.stderr
  assert "collect random" not in calls and not any(c.startswith("collect") for c in calls[1:])
  assert json.dumps(calls).count("mixture") == 1  # the second env never started


def test_a_fresh_machine_unpacks_the_carry_and_makes_the_kept_mixture_again_for_the_pipeline(tmp_path):
  work, env = _setup(tmp_path, carry=True)
  r, calls = _run(work, env, "500", "halfcheetah")
  assert r.returncode == 0, r.stdout + r.stderr
  assert "[carry] unpacked into" in r.stdout
  assert "collected on an earlier machine" in r.stdout  # the collection step does not collect it again ...
  # ... the pipeline does, from the kept policies (no training), before it trains on it
  assert calls[:4] == ["collect mixture", "train", "eval", "export"]
  assert "--ppo-checkpoint" not in Path(env["FAKE_LOG"]).read_text().splitlines()[0]


@pytest.mark.parametrize("budget", ["ten", "5m", "-1"])
def test_a_bad_budget_is_refused_by_name_before_anything_runs(tmp_path, budget):
  work, env = _setup(tmp_path)
  for script in ("gpu_d4rl_run.sh", "gpu_d4rl_collect.sh", "gpu_d4rl_pipeline.sh"):
    r = subprocess.run(["bash", f"experiments/{script}", budget, "ant"], cwd=work, env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2, (script, r.stdout, r.stderr)
    assert f"{script}: SECONDS (the first argument) must be a whole number of seconds, got '{budget}'" in r.stderr
  assert not Path(env["FAKE_LOG"]).exists() and not (tmp_path / "out").exists()
