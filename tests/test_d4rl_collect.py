"""`doi collect --env walker2d --recipe ...`: the Brax-PPO expert, its kept checkpoints, the four recipes' files,
the reference returns, resumption (PPO segments under a time limit, a kill while writing) and byte-identical
re-collection from the saved PPO parameters; plus clear messages for bad input.

CPU budget: the two MJX programs (PPO's training epoch, the rollout) are built once, in ONE subprocess
(`collection`) that runs every collection of the module in a row, with XLA's CPU optimisations off (`FAST_XLA`, as
tests/test_d4rl_envs.py: these programs run a few steps, so building them is what costs). The PPO segment logic (resume, time limit, a segment killed half-way) is
tested with a stand-in for brax's ppo.train; the other tests compile nothing.
"""

from __future__ import annotations

import dataclasses
import filecmp
import json
import os
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

import envs
from doi_jax import collect
from doi_jax.collection import d4rl, ppo_expert
from doi_jax.dataset import load_pair
from doi_jax.errors import UserError
from doi_jax.train import disc_projection_of
from repo_scripts import ROOT, load_script

ENV = "walker2d"
SMOKE = d4rl.named("d4rl_smoke", ENV)
T = SMOKE.episode_length
FAST_XLA = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
COMMON = ["--env", ENV, "--config", "d4rl_smoke", "--no-progress"]

# Runs in the subprocess: every collection of this module, in order; prints what it saw between them as JSON.
SCRIPT = r"""
import json, sys
from pathlib import Path
from doi_jax import collect
from doi_jax.collection import d4rl
root, common = Path(sys.argv[1]), json.loads(sys.argv[2])
seen = {}
mix = root / "mixture"
seen["rc_mixture"] = collect.main(common + ["--recipe", "mixture", "--out", str(mix)])
src = str(mix / "training")
# 2. A re-collection from the saved PPO parameters, killed while writing offline.hdf5, then resumed.
cfg = d4rl.named("d4rl_smoke", "walker2d")
cfg = d4rl.configs.replace(cfg, {"recipe": "mixture", "ppo_checkpoint": src})
def kill(which, chunk):
  if which == 0 and chunk == 1:
    raise KeyboardInterrupt
try:
  d4rl.collect(cfg, root / "re_mixture", progress=False, interrupt=kill)
except KeyboardInterrupt:
  seen["after_kill"] = sorted(p.name for p in (root / "re_mixture").iterdir())
seen["rc_re_mixture"] = collect.main(common + ["--recipe", "mixture", "--out", str(root / "re_mixture"),
                                               "--ppo-checkpoint", src])
# 3. The other recipes from the same expert.
for recipe in ("random", "medium", "expert"):
  seen["rc_" + recipe] = collect.main(common + ["--recipe", recipe, "--out", str(root / recipe),
                                                "--ppo-checkpoint", src])
# 4. A mixture with an extra expert (a copy of this run stands for another one: any finished run on the env
#    serves), acting by the mean; given by a relative path. Its collection recorded the middle checkpoint as its
#    expert, which the extra windows must then act by.
import os, shutil
shutil.copytree(src, root / "other" / "training")
steps = json.loads((mix / "training" / "done.json").read_text())["checkpoints"]
other = json.loads((mix / "collect.json").read_text())
other["results"]["expert"]["checkpoint"] = steps[1]
(root / "other" / "collect.json").write_text(json.dumps(other))
os.chdir(root)
seen["rc_extra"] = collect.main(common + ["--recipe", "mixture", "--out", str(root / "extra"), "--ppo-checkpoint",
                                          src, "--extra-experts", "other/training", "--deterministic"])
# 5. The expert by --expert-checkpoint: the final checkpoint, and the untrained one named by its steps (0).
for rule in ("last", "0"):
  seen["rc_expert_" + rule] = collect.main(common + ["--recipe", "expert", "--out", str(root / ("expert_" + rule)),
                                                     "--ppo-checkpoint", src, "--expert-checkpoint", rule])
print("SEEN " + json.dumps(seen))
"""


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
  root = tmp_path_factory.mktemp("d4rl")
  env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=FAST_XLA, JAX_COMPILATION_CACHE_DIR=str(root / "jax_cache"),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5")
  r = subprocess.run([sys.executable, "-c", SCRIPT, str(root), json.dumps(COMMON)], env=env, capture_output=True,
                     text=True, timeout=900)
  assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-6000:]
  seen = json.loads(next(line for line in r.stdout.splitlines() if line.startswith("SEEN "))[5:])
  seen["next_commands"] = [line for line in r.stdout.splitlines() if line.startswith("next: doi train")]
  return root, seen


def _results(folder):
  return json.loads((folder / "collect.json").read_text())["results"]


def test_next_command_names_the_envs_measured_train_options(collection):
  """`doi collect --env walker2d` ends with the `doi train` command to run next, with walker2d's own options
  (doi_jax/doi/config.py ENV_TRAIN_ARGS); an env without any gets none."""
  from doi_jax.doi.config import env_train_args
  _, seen = collection
  assert len(seen["next_commands"]) == 8  # one per collection of the module
  assert env_train_args("walker2d") == ("--bc-weight-clip", "10") and env_train_args("halfcheetah") == ()
  for line in seen["next_commands"]:
    assert "--config d4rl --bc-weight-clip 10 --out RUN" in line


def test_ppo_run_keeps_its_checkpoints(collection):
  root, seen = collection
  assert all(v == 0 for k, v in seen.items() if k.startswith("rc_")), seen
  training = root / "mixture" / "training"
  plan = ppo_expert.planned_steps(SMOKE.ppo)
  done = json.loads((training / "done.json").read_text())
  per = plan["steps_per_segment"] // plan["checkpoints_per_segment"]
  assert done["total_steps"] == plan["total"] == 2 * per >= SMOKE.ppo.num_timesteps
  assert ppo_expert.policy_steps(training) == done["checkpoints"] == [0, per, 2 * per]
  steps = [json.loads(line)["step"] for line in (training / "metrics.jsonl").read_text().splitlines()]
  assert steps == [per, 2 * per]  # brax's progress_fn, once per checkpoint interval
  # Small files (policy: normaliser + MLP), restorable into this config's networks.
  assert max(f.stat().st_size for f in (training / "policies").iterdir()) < 100_000
  stack = ppo_expert.load_policies(training, SMOKE.ppo, 17, 6, done["checkpoints"])
  assert stack["policy"]["params"]["hidden_0"]["kernel"].shape == (3, 17, 8)
  with pytest.raises(UserError, match="do not fit this config's networks"):
    ppo_expert.load_policies(training, dataclasses.replace(SMOKE.ppo, policy_hidden_sizes=(4,)), 17, 6, [0])


def test_ppo_segments_resume_under_a_time_limit_and_after_a_kill(tmp_path, monkeypatch):
  # brax's ppo.train replaced by a stand-in with its callback contract: policy_params_fn at step 0 and after each
  # of num_evals - 1 intervals, progress_fn after each; params (normaliser, policy, value) move by `seed + 1`.
  import jax
  from doi_jax import brax_compat
  brax_compat.install()
  from brax.training.agents.ppo import train as brax_ppo
  p = dataclasses.replace(SMOKE.ppo, num_checkpoints=4, segments=2, num_timesteps=4 * 160)
  env = type("Env", (), {"observation_size": 17, "action_size": 6})()
  calls, kill = [], {}

  def fake_train(environment, num_timesteps, num_evals, seed, restore_params, progress_fn, policy_params_fn, **kw):
    calls.append({"seed": seed, "restored": restore_params is not None})
    t = ppo_expert.params_template(p, 17, 6)
    params = restore_params or (t["normalizer"], t["policy"], t["value"])
    for i in range(num_evals):
      if i:
        params = jax.tree.map(lambda x: x + (seed + 1), params)
        progress_fn(i * num_timesteps // (num_evals - 1), {"training/sps": 1.0})
      policy_params_fn(i * num_timesteps // (num_evals - 1), None, params)
      if kill.get("at") == (seed, i):
        raise KeyboardInterrupt
    return None, params, {}

  monkeypatch.setattr(brax_ppo, "train", fake_train)
  root = tmp_path / "training"
  with pytest.raises(ppo_expert.OutOfTime, match="after PPO segment 1 of 2 .320 env steps"):
    ppo_expert.train(env, ENV, p, root, 10, deadline=0.0)  # passed: one segment runs, then it stops
  assert sorted(f.name for f in (root / "segments").iterdir()) == ["0.json", "0.msgpack"]
  kill["at"] = (1, 1)  # segment 1 killed after its first interval: a checkpoint and a log line past its start
  with pytest.raises(KeyboardInterrupt):
    ppo_expert.train(env, ENV, p, root, 10)
  assert ppo_expert.policy_steps(root) == [0, 160, 320, 480] and not (root / "done.json").exists()
  kill.clear()
  done = ppo_expert.train(env, ENV, p, root, 10)
  assert calls == [{"seed": 0, "restored": False}, {"seed": 1, "restored": True}, {"seed": 1, "restored": True}]
  assert done["total_steps"] == 640 and done["checkpoints"] == [0, 160, 320, 480, 640]
  assert [json.loads(line)["step"] for line in (root / "metrics.jsonl").read_text().splitlines()] == [160, 320, 480,
                                                                                                      640]
  # Segment 1 started from segment 0's end: the last policy moved by 2 x 1 (seed 0) + 2 x 2 (seed 1).
  t = ppo_expert.params_template(p, 17, 6)
  last = ppo_expert.load_policies(root, p, 17, 6, [640])["policy"]
  np.testing.assert_allclose(jax.tree.leaves(last)[0][0], np.asarray(jax.tree.leaves(t["policy"])[0]) + 6, rtol=1e-6)
  assert ppo_expert.train(env, ENV, p, root, 10) == done and len(calls) == 3  # finished: nothing runs
  with pytest.raises(ppo_expert.OutOfTime):
    ppo_expert.train(env, ENV, dataclasses.replace(p, learning_rate=1.0), tmp_path / "other", 10, deadline=0.0)
  with pytest.raises(UserError, match="another config"):  # a half-trained folder of other settings is refused
    ppo_expert.train(env, ENV, p, tmp_path / "other", 10)
  # The env settings that change what is learnt (the ant's heading) are part of the run's record.
  with pytest.raises(ppo_expert.OutOfTime):
    ppo_expert.train(env, "ant", p, tmp_path / "h90", 10, deadline=0.0, env_settings={"heading_deg": 90.0})
  assert json.loads((tmp_path / "h90" / "config.json").read_text())["env_settings"] == {"heading_deg": 90.0}
  with pytest.raises(UserError, match="another config"):
    ppo_expert.train(env, "ant", p, tmp_path / "h90", 10, env_settings={"heading_deg": -90.0})
  assert "env_settings" not in json.loads((root / "config.json").read_text())  # none: the record as before


def test_benchmark_times_our_trainer_and_bare_ppo_train_in_one_run_with_the_same_arguments(collection, tmp_path,
                                                                                            monkeypatch):
  # brax's ppo.train replaced by a stand-in that records its arguments and reports an sps per interval: the
  # benchmark must run our trainer and the bare one now, with the same ppo.train arguments and steps, and
  # compute the same-run ratios from those two runs (not from the recorded collection).
  from doi_jax import brax_compat
  brax_compat.install()
  from brax.training.agents.ppo import train as brax_ppo
  calls = []

  def fake_train(environment, num_timesteps, num_evals, seed, progress_fn, policy_params_fn=None,
                 restore_params=None, **kw):
    # a program new to the cache, compiled during the timed run: it must not be written to the cache
    jax.jit(lambda x: x * (3.0 + len(calls)))(np.ones(3, np.float32)).block_until_ready()
    calls.append({"num_timesteps": num_timesteps, "num_evals": num_evals, "seed": seed,
                  "restored": restore_params is not None, "cache_files": cache_files(),
                  "ours": policy_params_fn is not None,
                  **{k: v for k, v in kw.items() if k != "network_factory"}})
    t = ppo_expert.params_template(SMOKE.ppo, environment.observation_size, environment.action_size)
    params = (t["normalizer"], t["policy"], t["value"])
    rate = 100.0 if policy_params_fn is None else 80.0  # bare passes no policy_params_fn
    for i in range(num_evals):
      if i:
        progress_fn(i * num_timesteps // (num_evals - 1), {"training/sps": rate * i})
      if policy_params_fn is not None:
        policy_params_fn(i * num_timesteps // (num_evals - 1), None, params)
    return None, params, {}

  monkeypatch.setattr(brax_ppo, "train", fake_train)
  # A persistent compilation cache in use before the benchmark (as gpu_d4rl_collect.sh sets one): JAX decides
  # once per process whether to use it, so switching the option off alone would not stop it.
  from jax.experimental.compilation_cache import compilation_cache
  cache_dir = tmp_path / "xla_cache"
  options = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
             "jax_persistent_cache_min_entry_size_bytes", "jax_enable_compilation_cache")
  before = {k: getattr(jax.config, k) for k in options}

  def cache_files():
    return sorted(f.name for f in cache_dir.rglob("*") if f.is_file())

  try:
    for k, v in zip(options, (str(cache_dir), 0.0, 0, True)):
      jax.config.update(k, v)
    compilation_cache.reset_cache()
    jax.jit(lambda x: x * 2.0)(np.ones(3, np.float32)).block_until_ready()
    live = cache_files()
    assert live, "the cache did not take the first program: the test would prove nothing"
    r = d4rl.benchmark(collection[0] / "mixture", epochs=2, rounds=2, isolate=False)
    # every run compiles for itself: nothing was written to the cache while they ran (what it holds is
    # the first program and what the benchmark compiled before the runs) ...
    seen = [c.pop("cache_files") for c in calls]
    assert all(x == seen[0] for x in seen) and r["persistent_cache"] is False and r["isolated"] is False
    assert [f for f in seen[-1] if f.startswith("jit__lambda")] == [f for f in live if f.startswith("jit__lambda")]
    # ... and afterwards the cache is back in use
    jax.jit(lambda x: x * 9.0)(np.ones(3, np.float32)).block_until_ready()
    assert len(cache_files()) > len(live) and jax.config.jax_enable_compilation_cache
  finally:
    for k, v in before.items():
      jax.config.update(k, v)
    compilation_cache.reset_cache()
  # two rounds, the order alternating: ours, bare, then bare, ours; the same ppo.train arguments every time
  assert [c.pop("ours") for c in calls] == [True, False, False, True]
  assert len(calls) == 4 and all(c == calls[0] for c in calls)
  assert [x["order"] for x in r["rounds"]] == [["ours", "bare"], ["bare", "ours"]]
  assert calls[0]["num_evals"] == 3 and not calls[0]["restored"]
  assert r["ours_now_steps"] == r["bare_steps"] == calls[0]["num_timesteps"]
  assert r["ours_now_sps"] == [80.0, 160.0] and r["bare_sps"] == [100.0, 200.0]
  assert r["ratio_same_run_steady"] == pytest.approx(0.8)
  assert r["ratio_same_run_wall"] == pytest.approx(r["bare_wall_s"] / r["ours_now_wall_s"])
  assert r["bare_wall_s"] == pytest.approx(float(np.median([x["bare_wall_s"] for x in r["rounds"]])))
  with pytest.raises(UserError, match="--rounds must be at least 1"):
    d4rl.benchmark(collection[0] / "mixture", rounds=0)
  with pytest.raises(UserError, match="--epochs must be at least 1, got 0"):
    d4rl.benchmark(collection[0] / "mixture", epochs=0)
  recorded = json.loads((collection[0] / "mixture" / "training" / "done.json").read_text())
  assert r["ours_steps"] == recorded["total_steps"]  # the recorded run's figures are kept beside them
  (tmp_path / "half").mkdir()  # a collection whose PPO run is not there
  shutil.copy(collection[0] / "mixture" / "collect.json", tmp_path / "half" / "collect.json")
  with pytest.raises(UserError, match=r"--bench .*half: no training/done.json there"):
    d4rl.benchmark(tmp_path / "half")
  with pytest.raises(UserError, match=r"no collect.json there"):
    d4rl.benchmark(tmp_path / "missing")


# Loaded at start-up by each benchmark child process (a sitecustomize module on its PYTHONPATH): brax's ppo.train
# replaced by a stand-in that logs which run called it and from which process.
FAKE_PPO_SITE = r"""
import json, os
from doi_jax import brax_compat
brax_compat.install()
from brax.training.agents.ppo import train as _brax_ppo
from doi_jax.collection import d4rl as _d4rl, ppo_expert as _ppo_expert

def _fake_train(environment, num_timesteps, num_evals, seed, progress_fn, policy_params_fn=None, **kw):
  ours = policy_params_fn is not None
  with open(os.environ["DOI_TEST_BENCH_LOG"], "a") as f:
    f.write(json.dumps({"pid": os.getpid(), "ours": ours, "num_timesteps": num_timesteps}) + "\n")
  t = _ppo_expert.params_template(_d4rl.named("d4rl_smoke", "walker2d").ppo, environment.observation_size,
                                  environment.action_size)
  params = (t["normalizer"], t["policy"], t["value"])
  for i in range(num_evals):
    if i:
      progress_fn(i * num_timesteps // (num_evals - 1), {"training/sps": (80.0 if ours else 100.0) * i})
    if ours:
      policy_params_fn(i * num_timesteps // (num_evals - 1), None, params)
  return None, params, {}

_brax_ppo.train = _fake_train
"""


def test_benchmark_times_each_run_in_a_fresh_process_of_its_own(collection, tmp_path, monkeypatch):
  # The real child processes (python -m doi_jax.collection.d4rl --bench DIR --only ours|bare), with ppo.train
  # replaced in each: four runs in four processes, not this one, in the alternating order, and their figures
  # (written by each child as JSON) are what the benchmark reports.
  site = tmp_path / "site"
  site.mkdir()
  (site / "sitecustomize.py").write_text(FAKE_PPO_SITE)
  log = tmp_path / "runs.jsonl"
  monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")])))
  monkeypatch.setenv("DOI_TEST_BENCH_LOG", str(log))
  monkeypatch.setenv("JAX_PLATFORMS", "cpu")
  said = []
  r = d4rl.benchmark(collection[0] / "mixture", epochs=2, rounds=2, log=said.append)
  assert [m.split(": ")[1].split()[0] for m in said] == ["ours", "ours", "bare", "bare", "bare", "bare", "ours", "ours"]
  assert all("a fresh process" in m for m in said[::2]) and all(" done in " in m for m in said[1::2])
  runs_ = [json.loads(line) for line in log.read_text().splitlines()]
  assert [x["ours"] for x in runs_] == [True, False, False, True]
  assert len({x["pid"] for x in runs_}) == 4 and os.getpid() not in {x["pid"] for x in runs_}
  assert r["isolated"] is True and [x["order"] for x in r["rounds"]] == [["ours", "bare"], ["bare", "ours"]]
  assert r["ours_now_sps"] == [80.0, 160.0] and r["bare_sps"] == [100.0, 200.0]
  assert r["ratio_same_run_steady"] == pytest.approx(0.8)
  assert r["ours_now_steps"] == r["bare_steps"] == runs_[0]["num_timesteps"]
  # a child that fails says which run, the command and its last lines
  with pytest.raises(RuntimeError, match=r"(?s)the benchmark's ours run failed .*--only ours.*no collect.json there"):
    d4rl._bench_child(tmp_path / "missing", "ours", 2)
  # --only is one run in this process: options of the whole benchmark are refused with it, nothing written
  bad = subprocess.run([sys.executable, "-m", "doi_jax.collection.d4rl", "--bench", str(collection[0] / "mixture"),
                        "--only", "bare", "--rounds", "3", "--json", str(tmp_path / "x.json")],
                       capture_output=True, text=True)
  assert bad.returncode == 2 and "--rounds and --same-process do not apply" in bad.stderr
  assert not (tmp_path / "x.json").exists()


def test_files_validate_with_the_projects_loader(collection):
  root, _ = collection
  for recipe in d4rl.RECIPES:
    folder = root / recipe
    offline, expert = load_pair(folder)
    assert offline.num_rows == SMOKE.offline_episodes * T
    assert expert.observations.shape == (SMOKE.expert_episodes * T, 17)
    assert offline.obs_dim == 17 and offline.act_dim == 6 and np.abs(offline.actions).max() <= 1.0
    assert offline.env_name == ENV and offline.projection.tolist() == envs.projection(ENV) == list(range(17))
    assert offline.attrs["disc_projection"] == expert.attrs["disc_projection"] == envs.disc_projection(ENV)
    assert disc_projection_of(offline).tolist() == [8, 0, 1]  # what `doi train` gives the discriminator
    assert offline.attrs["obs_names"] == envs.observation_names(ENV) and offline.attrs["recipe"] == recipe
    assert offline.attrs["kind"] == "offline" and expert.attrs["kind"] == "expert"
    for key in ("checkpoint", "is_expert", "qpos", "qvel", "base_height"):
      assert key in offline.infos
    assert offline.infos["qpos"].shape == (offline.num_rows, 9)
    # Episode structure: s' is the next row's s inside an episode; every window of T rows ends one.
    cont = np.all(offline.next_observations[:-1] == offline.observations[1:], axis=1)
    assert np.all(cont | offline.init_mask[1:])
    assert (offline.terminals | offline.timeouts).reshape(-1, T)[:, -1].all()
    assert not np.any(offline.terminals & offline.timeouts)
    # The row's qpos is the state the observation shows (walker2d: obs[1:8] = the angles qpos[2:]).
    np.testing.assert_allclose(offline.observations[:, 1:8], offline.infos["qpos"][:, 2:], atol=1e-5)


def test_recipes_rows_expert_shares_and_attributes(collection):
  root, _ = collection
  res = _results(root / "mixture")
  steps = [int(s) for s in sorted(res["checkpoint_returns"], key=int)]
  returns = [res["checkpoint_returns"][str(s)] for s in steps]
  # --expert-checkpoint best (the default): the checkpoint of highest return, the later of equal ones.
  best = max(range(len(steps)), key=lambda i: (returns[i], i))
  last = steps[best]
  assert res["expert"]["checkpoint"] == last and res["expert"]["rule"] == "best"
  assert res["expert"]["eval_return"] == max(returns)
  n_exp = round(SMOKE.offline_episodes * SMOKE.expert_share)
  for recipe in d4rl.RECIPES:
    offline, expert = load_pair(root / recipe)
    ckpt, is_exp = offline.infos["checkpoint"], offline.infos["is_expert"].astype(bool)
    r = _results(root / recipe)
    if recipe == "random":
      assert np.all(ckpt == -1) and not is_exp.any()
    elif recipe == "medium":
      assert np.all(ckpt == r["medium"]["checkpoint"]) and not is_exp.any()
    elif recipe == "expert":
      assert np.all(ckpt == last) and is_exp.all()
    else:  # random windows first, then the expert's: the stated share
      assert is_exp.sum() == n_exp * T == r["rows"]["offline_expert"]
      assert np.all(is_exp.reshape(-1, T)[-n_exp:]) and not is_exp[:-n_exp * T].any()
      assert np.all(ckpt[is_exp] == last) and np.all(ckpt[~is_exp] == -1)
    assert np.all(expert.infos["is_expert"]) and np.all(expert.infos["checkpoint"] == last)
    assert offline.attrs["expert_checkpoint"] == last and offline.attrs["ppo_checkpoints"] == steps
    assert r["rows"] == {"offline": offline.num_rows, "offline_expert": int(is_exp.sum()),
                         "expert": expert.observations.shape[0]}
  # medium: the checkpoint (not the expert's) whose return is nearest 1/3 of the expert's.
  target = res["reference_returns"]["expert"] / 3
  others = [i for i in range(len(steps)) if i != best]
  want = steps[min(others, key=lambda i: (abs(returns[i] - target), i))]
  assert res["medium"]["checkpoint"] == want == load_pair(root / "medium")[0].attrs["medium_checkpoint"]


def test_extra_experts_fill_their_share_of_the_mixture(collection):
  """--extra-experts: each extra expert (its collection's recorded expert checkpoint) fills as many D_O windows as
  the expert, taken from the random part, marked infos/source 1.. and is_expert 0; D_E is the collection's own
  expert, as without extras."""
  root, _ = collection
  src = str((root / "other" / "training").resolve())
  offline, expert = load_pair(root / "extra")
  last = offline.attrs["expert_checkpoint"]
  steps = json.loads((root / "other" / "training" / "done.json").read_text())["checkpoints"]
  theirs = json.loads((root / "other" / "collect.json").read_text())["results"]["expert"]["checkpoint"]
  assert theirs == steps[1] != steps[-1]
  k, n = round(SMOKE.offline_episodes * SMOKE.expert_share), SMOKE.offline_episodes
  window = lambda x: x.reshape(-1, T)[:, 0].tolist()
  assert window(offline.infos["source"]) == [0] * (n - k) + [1] * k
  assert window(offline.infos["is_expert"].astype(int)) == [0] * (n - 2 * k) + [1] * k + [0] * k
  assert window(offline.infos["checkpoint"]) == [-1] * (n - 2 * k) + [last] * k + [theirs] * k
  assert json.loads(offline.attrs["extra_experts"]) == [{"checkpoint": theirs, "heading_deg": 0.0, "source": 1}]
  res = _results(root / "extra")
  assert res["extra_experts"] == [{"source": 1, "checkpoint": theirs, "heading_deg": 0.0, "from": src,
                                   "rows": k * T}]
  # A run whose collection recorded no expert (a PPO run alone): its last checkpoint.
  assert d4rl.recorded_expert(root / "mixture" / "training", {"checkpoints": steps}) == _results(
      root / "mixture")["expert"]["checkpoint"]
  lone = root / "lone" / "training"
  shutil.copytree(root / "other" / "training", lone)
  assert d4rl.recorded_expert(lone, {"checkpoints": steps}) == steps[-1]
  assert res["rows"]["offline_expert"] == k * T
  assert json.loads((root / "extra" / "collect.json").read_text())["extra_experts"] == [src]  # resolved
  assert json.loads(offline.attrs["config"])["extra_experts"] == 1  # the files hold no path
  # The extra windows act by the extra expert's policy (deterministic here: its tanh(mean)), the random ones do not.
  import jax
  policy = jax.tree.map(lambda x: x[0], ppo_expert.load_policies(src, SMOKE.ppo, 17, 6, [last]))
  act = jax.jit(jax.vmap(lambda o: ppo_expert.make_act(SMOKE.ppo, 17, 6)(policy, o, jax.random.PRNGKey(0), True)))
  rows = offline.infos["source"] == 1
  np.testing.assert_allclose(np.asarray(act(offline.observations[rows])), offline.actions[rows], atol=1e-5)
  rand = offline.infos["checkpoint"] == -1
  assert np.abs(np.asarray(act(offline.observations[rand])) - offline.actions[rand]).max() > 0.1
  assert np.all(expert.infos["checkpoint"] == last) and np.all(expert.infos["source"] == 0)
  assert "source" not in load_pair(root / "mixture")[0].infos  # without extras the files stay as they were


def test_reference_returns_are_recorded(collection):
  root, _ = collection
  res = _results(root / "mixture")
  ref = res["reference_returns"]
  ev = json.loads((root / "mixture" / "training" / "evaluation.json").read_text())
  step = res["expert"]["checkpoint"]
  # The last checkpoint's reference comes with the evaluation; another expert's is measured on its own episodes.
  mine = ev["expert"] if step == ev["key"]["checkpoints"][-1] else ev["experts"][str(step)]
  assert ref == {"random": ev["random"]["mean"], "expert": mine["mean"]}
  assert res["expert"]["last_checkpoint_return"] == ev["expert"]["mean"]
  assert ev["random"]["episodes"] == mine["episodes"] == SMOKE.reference_episodes == res["reference_episodes"]
  assert all(np.isfinite(v) for v in ref.values()) and "normalized_score" in res
  assert 0 < ev["random"]["mean_length"] <= T and ev["expert"]["mean_length"] <= T
  # --expert-checkpoint last and 0: the final and the untrained checkpoint are the expert of every expert row, D_E
  # and the reference return; the untrained one's reference is measured on fresh episodes and kept.
  steps = ev["key"]["checkpoints"]
  for rule, want in (("last", steps[-1]), ("0", 0)):
    folder = root / ("expert_" + rule)
    r = _results(folder)
    offline, expert = load_pair(folder)
    assert r["expert"]["checkpoint"] == want == offline.attrs["expert_checkpoint"] and r["expert"]["rule"] == rule
    assert np.all(offline.infos["checkpoint"] == want) and np.all(expert.infos["checkpoint"] == want)
    kept = json.loads((folder / "training" / "evaluation.json").read_text())
    measured = kept["expert"] if rule == "last" else kept["experts"]["0"]
    assert r["reference_returns"] == {"random": ev["random"]["mean"], "expert": measured["mean"]}
    assert json.loads(offline.attrs["reference_returns"]) == r["reference_returns"]
    assert r["medium"]["checkpoint"] != want
    worse = r["reference_returns"]["expert"] <= r["reference_returns"]["random"]
    assert bool(r["warnings"]) == worse and all("normalised scores against it have no meaning" in w
                                                for w in r["warnings"])
  assert _results(root / "expert_0")["reference_returns"]["expert"] != ev["expert"]["mean"]
  for recipe in d4rl.RECIPES:  # the same expert, seed and episodes: the same references in every folder
    assert _results(root / recipe)["reference_returns"] == ref
    assert json.loads(load_pair(root / recipe)[0].attrs["reference_returns"]) == ref
  meta = json.loads((root / "mixture" / "collect.json").read_text())
  assert meta["provenance"]["package"] == "doi-jax" and meta["recipe"] == "mixture"
  assert res["ppo"]["total_steps"] == ppo_expert.planned_steps(SMOKE.ppo)["total"]
  assert "overridden here" in res["ppo"]["hyperparameter_source"]  # the smoke config is not Brax's settings


def test_policy_study_runs_on_d4rl_data_and_reports_the_normalised_score(collection, tmp_path):
  # experiments/policy_study.py on a D4RL env: only the env settings the env takes (no velocity command, no domain
  # randomisation), no |vx - 1| (null), and the normalised score from the data's reference returns.
  root, _ = collection
  out = tmp_path / "study.json"
  env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=FAST_XLA)
  r = subprocess.run([sys.executable, str(ROOT / "experiments" / "policy_study.py"), "--data", str(root / "mixture"),
                      "--variants", "eta", "expert_rows", "eta+clip5+resample", "--episodes", "2", "--out", str(out),
                      "--classifier-steps", "3", "--expert-value-steps", "3", "--expert-policy-steps", "3",
                      "--batch-size", "16", "--projection", "8,0"], env=env, capture_output=True, text=True,
                     timeout=600)
  assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
  ref = _results(root / "mixture")["reference_returns"]
  study = json.loads(out.read_text())
  assert [v["name"] for v in study["variants"]] == ["eta", "expert_rows", "eta+clip5+resample"]
  assert study["projection"] == [8, 0]
  clipped = study["variants"][2]
  assert clipped["clip"] == 5.0 and clipped["resample"] and clipped["weight_report"]["ess_share"] > 0
  for v in study["variants"]:
    o = v["online"]["mean"]
    assert o["vel_err"] is None and 0 < o["length"] <= T
    assert o["normalised_score"] == pytest.approx(100 * (o["return"] - ref["random"]) / (ref["expert"] - ref["random"]))
  assert "normalised score = 100 (R - " in r.stdout


def test_policy_study_refuses_a_bad_projection(collection, tmp_path, capsys):
  root, _ = collection
  out = tmp_path / "study.json"
  rc = load_script("experiments/policy_study.py").main(
      ["--data", str(root / "mixture"), "--projection", "0,99", "--out", str(out)])
  assert rc == 2 and not out.exists()
  err = capsys.readouterr().err
  assert "--projection" in err and "99" in err


def test_recollection_from_saved_ppo_params_gives_identical_bytes(collection):
  root, seen = collection
  assert seen["after_kill"] == ["collect.json", "training"]  # killed while writing: no file, no temp file left
  for name in d4rl.DATA_FILES:
    assert filecmp.cmp(root / "mixture" / name, root / "re_mixture" / name, shallow=False), name
  assert _results(root / "re_mixture")["ppo"]["from"].endswith("mixture/training")


def test_finished_collection_is_reused_and_config_changes_refused(collection, tmp_path):
  root, _ = collection
  folder = root / "random"
  with pytest.raises(UserError, match="different config.*seed"):
    collect.main(COMMON + ["--recipe", "random", "--out", str(folder), "--seed", "1",
                           "--ppo-checkpoint", str(root / "mixture" / "training")])
  src = str(root / "mixture" / "training")
  with pytest.raises(UserError, match="networks do not match.*policy_hidden_sizes"):
    collect.collect_dataset(tmp_path / "a", "d4rl_smoke", env=ENV, ppo_checkpoint=src,
                            ppo={"policy_hidden_sizes": (4,)}, progress=False)
  with pytest.raises(UserError, match="trained on env 'walker2d'.*'halfcheetah'"):
    collect.collect_dataset(tmp_path / "b", "d4rl_smoke", env="halfcheetah", ppo_checkpoint=src, progress=False)
  assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
  # An expert rewarded for another heading is not this collection's expert (it can be an extra one).
  other = tmp_path / "h90"
  shutil.copytree(src, other / "training")
  (other / "collect.json").write_text(json.dumps({"heading_deg": 90.0}))
  with pytest.raises(UserError, match="rewarded for heading 90.0 deg.*--heading-deg is 0.0.*--extra-experts"):
    collect.collect_dataset(tmp_path / "c", "d4rl_smoke", env=ENV, ppo_checkpoint=str(other / "training"),
                            progress=False)
  assert d4rl.trained_heading(other / "training") == 90.0 and d4rl.trained_heading(src) == 0.0
  done = json.loads((other / "training" / "done.json").read_text())
  (other / "training" / "done.json").write_text(json.dumps({**done, "env_settings": {"heading_deg": -90.0}}))
  assert d4rl.trained_heading(other / "training") == -90.0  # the run's own record first
  assert d4rl.same_heading(450.0, 90.0) and d4rl.same_heading(-90.0, 270.0) and not d4rl.same_heading(90.0, 90.01)
  # --extra-experts: not the collection's own expert, not twice, not a collection folder for its training/.
  for extras, message in (([src], "the collection's own expert"), ([str(other / "training")] * 2, "the same run as"),
                          ([str(root / "mixture")], "a collection folder; give its PPO run")):
    with pytest.raises(UserError, match=message):
      collect.collect_dataset(tmp_path / "d", "d4rl_smoke", env=ENV, ppo_checkpoint=src, extra_experts=extras,
                              progress=False)
  assert not (tmp_path / "d").exists()
  # A collection made before a config field existed resumes: the field counts as its default there.
  old = tmp_path / "old"
  old.mkdir()
  meta = json.loads((folder / "collect.json").read_text())
  for key in ("heading_deg", "extra_experts", "results", "expert_checkpoint"):
    meta.pop(key)
  (old / "collect.json").write_text(json.dumps(meta))
  cfg = d4rl.configs.from_dict(d4rl.D4RLCollectConfig, d4rl.runs.comparable(meta))
  d4rl.prepare_out(old, cfg, force=False)
  with pytest.raises(UserError, match="different config.*heading_deg"):
    d4rl.prepare_out(old, dataclasses.replace(cfg, heading_deg=90.0), force=False)
  # Before --expert-checkpoint the expert was the last checkpoint. With no file made yet (a PPO run alone, as the
  # device scripts carry) the expert is chosen anew; with files made, only `last` continues them.
  assert json.loads((old / "collect.json").read_text())["expert_checkpoint"] == "best"
  (old / "collect.json").write_text(json.dumps(meta))
  shutil.copytree(src, old / "training")
  shutil.copy(folder / "offline.hdf5", old / "offline.hdf5")
  with pytest.raises(UserError, match=r"made with the last PPO checkpoint as the expert.*--expert-checkpoint is "
                                      r"'best'.*--expert-checkpoint last"):
    d4rl.prepare_out(old, cfg, force=False)
  assert json.loads((old / "collect.json").read_text()) == meta  # nothing rewritten
  d4rl.prepare_out(old, dataclasses.replace(cfg, expert_checkpoint="last"), force=False)
  assert json.loads((old / "collect.json").read_text())["expert_checkpoint"] == "last"
  # A finished folder asked for another expert: the way without training again (not --force), nothing rewritten.
  before = (old / "collect.json").read_text()
  with pytest.raises(UserError, match=r"made with --expert-checkpoint 'last'; this command has 'best'.*new --out with "
                                      r"--ppo-checkpoint .*old/training.*--force would delete the PPO run"):
    d4rl.prepare_out(old, cfg, force=False)
  with pytest.raises(UserError, match="different config.*seed"):  # other fields too: the full list of differences
    d4rl.prepare_out(old, dataclasses.replace(cfg, seed=5), force=False)
  assert (old / "collect.json").read_text() == before
  # A step the run does not have is refused before anything is copied, trained or written, naming the folder given.
  for where, kw in (("--ppo-checkpoint", {"ppo_checkpoint": src}), ("the PPO run this config trains", {})):
    with pytest.raises(UserError, match=rf"--expert-checkpoint 7: {where}.* has no checkpoint at 7 env steps; its "
                                        r"checkpoints: 0, \d+, \d+"):
      collect.collect_dataset(tmp_path / "e7", "d4rl_smoke", env=ENV, recipe="expert", expert_checkpoint="7",
                              progress=False, **kw)
    assert not (tmp_path / "e7").exists()
  planned, _ = d4rl.known_checkpoints(SMOKE, tmp_path / "nothing", None)
  assert planned == json.loads((root / "mixture" / "training" / "done.json").read_text())["checkpoints"]


# --- no simulation below ------------------------------------------------------------------------------------------

def test_bad_input_names_the_option(tmp_path):
  out = ["--out", str(tmp_path / "x")]
  cases = [
      (["--env", "hopper", "--recipe", "mixture"], r"--env 'hopper' is not a D4RL locomotion env; known: walker2d"),
      (["--recipe", "mixture"], "--env NAME is required"),
      (["--env", ENV, "--recipe", "bogus"], r"--recipe 'bogus' is unknown; choose from random, medium, expert, mix"),
      (["--env", ENV, "--recipe", "mixture", "--expert-share", "0"], r"--expert-share must be in \(0, 1\)"),
      (["--env", ENV, "--recipe", "mixture", "--expert-share", "1.5"], r"--expert-share must be in \(0, 1\)"),
      (["--env", ENV, "--recipe", "mixture", "--expert-share", "0.01"], "--expert-share 0.01 .* gives 0 expert"),
      (["--env", ENV, "--recipe", "mixture", "--offline-episodes", "0"], "--offline-episodes must be >= 1"),
      (["--env", ENV, "--recipe", "medium", "--medium-fraction", "1"], r"--medium-fraction must be in \(0, 1\)"),
      (["--env", ENV, "--recipe", "expert", "--expert-checkpoint", "final"],
       r"--expert-checkpoint 'final': choose best, last, or a PPO checkpoint's env steps"),
      (["--env", ENV, "--recipe", "expert", "--expert-checkpoint", "1.5"], r"--expert-checkpoint '1.5': choose best"),
      (["--env", ENV, "--recipe", "expert", "--expert-checkpoint", "0640"], r"'0640': .*without leading zeros"),
      (["--env", ENV, "--recipe", "mixture", "--ppo.batch-size", "3"], "--ppo.batch-size x --ppo.num-minibatches"),
      (["--env", ENV, "--recipe", "mixture", "--ppo.segments", "3"], "--ppo.num-checkpoints .* multiple of --ppo.segm"),
      (["--env", ENV, "--recipe", "mixture", "--ppo-checkpoint", str(tmp_path / "nope")], "--ppo-checkpoint .*not a"),
      (["--env", ENV, "--recipe", "mixture", "--ppo-checkpoint", str(tmp_path)], "done.json missing"),
      (["--env", ENV, "--recipe", "mixture", "--max-seconds", "-1"], "--max-seconds must be >= 0"),
      (["--env", ENV, "--recipe", "mixture", "--heading-deg", "90"], "--heading-deg: only ant .* walker2d runs along"),
      (["--env", "ant", "--recipe", "mixture", "--heading-deg", "nan"], "--heading-deg must be a finite angle"),
      (["--env", ENV, "--recipe", "random", "--extra-experts", str(tmp_path)], "--extra-experts adds .*'random'"),
      (["--env", ENV, "--recipe", "mixture", "--extra-experts", "a", "b", "c"], "3 extra expert.*leave no random"),
      (["--env", ENV, "--recipe", "mixture", "--extra-experts", str(tmp_path / "nope")], "--extra-experts .*not a f"),
      (["--env", ENV, "--recipe", "mixture", "--extra-experts", str(tmp_path)], "--extra-experts .*done.json miss"),
      (["--env", ENV, "--config", "nope"], "unknown config 'nope'; known: d4rl, d4rl_smoke"),
  ]
  for argv, message in cases:
    with pytest.raises(UserError, match=message):
      collect.main(argv + ["--config", "d4rl_smoke"] + out if "--config" not in argv else argv + out)
  with pytest.raises(UserError, match="--out DIR is required"):
    collect.main(COMMON + ["--recipe", "mixture"])
  with pytest.raises(UserError, match="env= is required"):
    collect.collect_dataset(tmp_path / "y", "d4rl_smoke", recipe="mixture")
  full = tmp_path / "full"
  full.mkdir()
  (full / "notes.txt").write_text("mine")
  with pytest.raises(UserError, match="not empty.*--force"):
    d4rl.prepare_out(full, SMOKE, force=False)
  assert not any((tmp_path / n).exists() for n in ("x", "y"))


def test_command_line_dispatch_and_help(capsys):
  assert d4rl.wants(["--env", "ant"]) and d4rl.wants(["--recipe", "random"]) and d4rl.wants(["--config", "d4rl"])
  assert not d4rl.wants(["--config", "default", "--out", "x"]) and not d4rl.wants(["--env", "solo12_locomotion"])
  assert collect.main(["--env", "ant", "--recipe", "mixture", "--help"]) == 0
  text = capsys.readouterr().out
  assert "--recipe" in text and "--ppo.reward-scaling" in text and "4096" in text  # ant's published num_envs
  cmd = d4rl.parse_command(["--env", "halfcheetah", "--recipe", "expert", "--out", "d", "--ppo.seed", "4"])
  assert cmd.cfg.ppo == ppo_expert.published("halfcheetah", seed=4) and cmd.cfg.recipe == "expert"


def test_published_ppo_settings_and_brax_step_arithmetic():
  # The values of the sources (ppo_expert.BRAX_PPO_SOURCES), guarded against accidental edits.
  ant, cheetah, walker = (ppo_expert.published(e) for e in ("ant", "halfcheetah", "walker2d"))
  assert (ant.reward_scaling, ant.unroll_length, ant.num_updates_per_batch, ant.discounting, ant.entropy_cost,
          ant.num_envs, ant.batch_size, ant.num_minibatches) == (10, 5, 4, 0.97, 1e-2, 4096, 2048, 32)
  assert (cheetah.reward_scaling, cheetah.unroll_length, cheetah.num_updates_per_batch, cheetah.discounting,
          cheetah.entropy_cost, cheetah.num_envs, cheetah.batch_size) == (1, 20, 8, 0.95, 1e-3, 2048, 512)
  assert (walker.learning_rate, walker.discounting, walker.unroll_length, walker.num_updates_per_batch,
          walker.entropy_cost, walker.batch_size) == (1e-3, 0.995, 30, 16, 1e-2, 1024)
  assert ant.policy_hidden_sizes == (32,) * 4 and ant.value_hidden_sizes == (256,) * 5  # brax's defaults
  for e in d4rl.ENVS:
    cfg = d4rl.named("d4rl", e)
    d4rl.validate_config(cfg)
    plan = ppo_expert.planned_steps(cfg.ppo)
    assert cfg.ppo.num_timesteps <= plan["total"] <= 1.06 * cfg.ppo.num_timesteps, (e, plan)
    assert cfg.episode_length == 1000 and cfg.ppo.num_checkpoints == 20
  assert ppo_expert.planned_steps(walker)["total"] == walker.num_timesteps == 60 * 983_040
  # brax's own formula (ppo/train.py) for one of our segments: ceil(T / (evals x steps x max(resets, 1))) steps.
  p = ppo_expert.planned_steps(ant)
  assert p["training_steps_per_epoch"] == -(-(ant.num_timesteps // 5) // (4 * 327_680))
  # SMODICE's mixture counts: 1000 random + 200 expert episodes, walker2d 1000 + 100; one expert trajectory as D_E.
  assert [(c.offline_episodes - d4rl.expert_windows(c), d4rl.expert_windows(c), c.expert_episodes)
          for c in (d4rl.named("d4rl", e) for e in ("halfcheetah", "ant", "walker2d"))] == [(1000, 200, 1)] * 2 + [
              (1000, 100, 1)]
  with pytest.raises(UserError, match="would run .* env steps"):
    ppo_expert.validate(dataclasses.replace(walker, num_resets_per_eval=10))


def test_plan_and_medium_choice():
  cfg = dataclasses.replace(SMOKE, offline_episodes=10, expert_share=0.3, expert_episodes=3, deterministic=True)
  for recipe, rows in {"random": [(-1, 0, 0)] * 10, "medium": [(1, 1, 0)] * 10, "expert": [(4, 1, 1)] * 10,
                       "mixture": [(-1, 0, 0)] * 7 + [(4, 1, 1)] * 3}.items():
    specs = d4rl.plan(dataclasses.replace(cfg, recipe=recipe), medium=1, expert=4)
    assert specs["offline"].tolist() == [list(r) for r in rows] and specs["expert"].tolist() == [[4, 1, 1]] * 3
  assert d4rl.pick_medium([0.0, 10.0, 35.0, 80.0, 100.0], 100.0, 1 / 3) == 2
  assert d4rl.pick_medium([0.0, 90.0, 100.0], 100.0, 1 / 3) == 0     # the expert itself is never "medium"
  assert d4rl.pick_medium([5.0, 100.0], 100.0, 1 / 3) == 0
  assert d4rl.pick_medium([0.0, 100.0, 20.0, 35.0], 100.0, 1 / 3, expert=1) == 3  # the chosen expert is left out
  assert d4rl.pick_medium([100.0], 100.0, 1 / 3, expert=0) == 0


def test_expert_checkpoint_rules():
  steps, returns = [0, 10, 20, 30], [1.0, 50.0, 50.0, 20.0]
  assert d4rl.pick_expert(returns, steps, "best") == 2  # of equal returns the later checkpoint
  assert d4rl.pick_expert(returns, steps, "last") == 3
  assert d4rl.pick_expert(returns, steps, "10") == 1 and d4rl.pick_expert(returns, steps, "0") == 0
  with pytest.raises(UserError, match=r"--expert-checkpoint 15: RUN has no checkpoint at 15 env steps; its "
                                      r"checkpoints: 0, 10, 20, 30"):
    d4rl.pick_expert(returns, steps, "15", where="RUN")


SHIPPED_WALKER = ROOT / "experiments/results/d4rl/walker2d/short_expert/training"


def test_the_committed_walker2d_expert_recollects_and_walks_on_cpu(tmp_path):
  """The PPO run kept in the repository (policies, config, record) makes a Walker2d mixture again without training,
  reads its folder without writing into it, and its expert walks where the random policy falls."""
  before = {p.relative_to(SHIPPED_WALKER): p.read_bytes() for p in SHIPPED_WALKER.rglob("*") if p.is_file()}
  res = d4rl.collect_dataset(tmp_path / "w", "d4rl", env="walker2d", recipe="mixture", progress=False,
                             ppo_checkpoint=str(SHIPPED_WALKER), expert_checkpoint="29491200", episode_length=300,
                             offline_episodes=3, expert_share=1 / 3, collect_envs=3, eval_episodes=1,
                             reference_episodes=2)
  after = {p.relative_to(SHIPPED_WALKER): p.read_bytes() for p in SHIPPED_WALKER.rglob("*") if p.is_file()}
  assert after == before
  assert res["expert"]["checkpoint"] == 29491200
  # 300 steps: the expert walks all of them (~4 reward per step); the random policy falls within ~20 (the GPU's
  # 1000-step references: 4095.0 and 3.0)
  assert res["expert"]["return"] > 900, res["expert"]
  assert res["reference_returns"]["random"] < 50, res["reference_returns"]
  offline, expert = load_pair(tmp_path / "w")
  assert offline.observations.shape == (900, 17) and expert.observations.shape == (300, 17)
