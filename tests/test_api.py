"""The Python API (`from doi_jax import fit, collect, load_run, make_inference_fn`), the run-folder toolkit
(doi_jax/runs.py) and the shape of `doi train --help` / `doi collect --help`."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import doi_jax
from doi_jax import collect, configs, fit, load_run, make_inference_fn, runs
from doi_jax.cli import main as cli_main
from doi_jax.doi.config import DEFAULT, NAMED
from doi_jax.errors import UserError
from doi_jax.synthetic import write_synthetic

# The smallest run that exercises every phase (as tests/test_doi_train.py's TINY), as keyword overrides.
TINY = dict(num_skills=2, batch_size=16, outer_steps=4, grad_steps=3, classifier_steps=10, expert_value_steps=10,
            expert_policy_steps=10, value_hidden=[8], policy_hidden=[8], disc_hidden=[8], classifier_hidden=[8],
            disdain_members=2, checkpoint_every=2, epsilon=[0, 1])


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
  return write_synthetic(tmp_path_factory.mktemp("syn"), n_episodes=10, episode_length=30, seed=0)


@pytest.fixture(scope="module")
def fitted(data_dir, tmp_path_factory):
  """A tiny `fit` with str paths; the global matmul precision is recorded around it."""
  run = str(tmp_path_factory.mktemp("api") / "run")
  before = jax.config.jax_default_matmul_precision
  out = fit(str(data_dir), run, "default", progress=False, **TINY)
  return Path(run), out, before, jax.config.jax_default_matmul_precision


def test_fit_with_str_paths_trains_a_run_and_leaves_the_global_precision_alone(fitted, data_dir):
  run, out, before, after = fitted
  assert out["outer_step"] == 4
  assert after == before, "fit changed jax_default_matmul_precision"
  record = json.loads((run / "config.json").read_text())
  assert record["config_name"] == "default" and record["data"] == str(Path(data_dir).resolve())
  assert record["config"]["epsilon"] == [0.0, 1.0] and record["config"]["value_hidden"] == [8]
  prov = record["provenance"]
  assert prov["package"] == "doi-jax" and prov["jax"] == jax.__version__ and prov["devices"]
  assert (run / "ratios.npz").is_file()


def test_fit_equals_the_command_line(fitted, data_dir, tmp_path):
  """`fit(..., **overrides)` and `doi train --FIELD VALUE ...` are the same run: the CLI resumes the API's run (same
  config) and changes nothing, and a fresh CLI run gives bit-identical ratios."""
  run, _, _, _ = fitted
  argv = ["train", "--data", str(data_dir), "--no-progress"]
  for k, v in TINY.items():
    argv += [f"--{k.replace('_', '-')}", *map(str, v if isinstance(v, list) else [v])]
  before = (run / "ratios.npz").read_bytes()
  assert cli_main([*argv, "--out", str(run)]) == 0
  assert (run / "ratios.npz").read_bytes() == before
  assert cli_main([*argv, "--out", str(tmp_path / "cli")]) == 0
  a, b = np.load(run / "ratios.npz"), np.load(tmp_path / "cli" / "ratios.npz")
  for k in ("eta", "eta_expert"):
    np.testing.assert_array_equal(a[k], b[k])


def test_a_resume_ignores_the_provenance(fitted, data_dir):
  """A run made on another machine (other provenance) still resumes; another config is still refused."""
  run, _, _, _ = fitted
  path = run / "config.json"
  record = json.loads(path.read_text())
  record["provenance"] = {"package": "doi-jax", "git": {"commit": "0" * 40, "dirty": True}, "devices": ["TPU v9"]}
  path.write_text(json.dumps(record))
  fit(str(data_dir), str(run), "default", progress=False, **TINY)  # resumes: nothing to do
  with pytest.raises(UserError, match="another run.*grad_steps: 3 in RUN, 5 now"):
    fit(str(data_dir), str(run), "default", progress=False, **{**TINY, "grad_steps": 5})


def test_make_inference_fn_gives_load_runs_actions(fitted, data_dir):
  run_dir, _, _, _ = fitted
  run = load_run(run_dir)
  cfg = run.config
  from doi_jax.dataset import load_offline
  obs = jnp.asarray(load_offline(Path(data_dir) / "offline.hdf5").observations[:9])
  act = make_inference_fn(run.params["doi"].policy.params, run.obs_mean, run.obs_std, act_dim=run.act_dim,
                          hidden=cfg.policy_hidden, num_skills=cfg.num_skills)
  key = jax.random.PRNGKey(3)
  for e in range(len(run.epsilons)):
    for z in range(run.num_skills):
      np.testing.assert_array_equal(jax.jit(act, static_argnums=())(obs, e, z), run.policy_apply(obs, e, z))
      np.testing.assert_array_equal(act(obs, e, z, key), run.policy_apply(obs, e, z, key))
  # ... and they are the trainer's policy network applied to the normalised observations.
  from doi_jax.doi.trainer import Trainer, make_mesh
  tr = Trainer(cfg, run.obs_dim, run.act_dim, len(run.projection), 300, make_mesh(1))
  params = jax.tree.map(lambda x: x[1], run.params["doi"].policy.params)
  mean, _ = tr.policy_net.apply(params, (obs - run.obs_mean) / run.obs_std, jnp.eye(cfg.num_skills)[jnp.ones(9, int)])
  np.testing.assert_allclose(act(obs, 1, 1), jnp.tanh(mean), rtol=1e-6, atol=1e-6)
  # Indices out of range are refused where they are plain integers (not under jit, where they are traced).
  e_n, z_n = len(run.epsilons), run.num_skills
  for e, z, what in [(e_n, 0, f"eps_index {e_n} out of range: the run has {e_n}"), (0, z_n, f"skill {z_n} out of"),
                     (-1, 0, "eps_index -1 out of range"), (0, np.int64(-1), "skill -1 out of range")]:
    with pytest.raises(IndexError, match=re.escape(what)):
      run.policy_apply(obs, e, z)


def test_fit_refuses_bad_input_before_writing(data_dir, tmp_path):
  with pytest.raises(UserError, match="unknown config 'nope'"):
    fit(str(data_dir), str(tmp_path / "a"), "nope")
  with pytest.raises(UserError, match="'no_such_field' is not a field of DOIConfig"):
    fit(str(data_dir), str(tmp_path / "b"), no_such_field=1)
  with pytest.raises(UserError, match="--epsilon -1"):
    fit(str(data_dir), str(tmp_path / "c"), DEFAULT, epsilon=(-1,))
  assert not any(tmp_path.iterdir())


def test_collect_is_the_module_and_callable():
  import doi_jax.collect as module
  assert collect is module and doi_jax.collect is module and callable(collect)
  assert collect.collect_dataset.__doc__ and collect.collect  # the low-level entry point stays


# ------------------------------------------------------------------ configs
def test_resolve_names_instances_and_nested_overrides():
  from doi_jax.domino.config import NAMED as CNAMED
  name, cfg = configs.resolve(NAMED, "paper", {"epsilon": [0, 2], "value_lr": 1})
  assert name == "paper" and cfg.epsilon == (0.0, 2.0) and isinstance(cfg.value_lr, float)
  assert configs.resolve(NAMED, DEFAULT, {})[1] is DEFAULT
  _, c = configs.resolve(CNAMED, "smoke", {"seed": 3, "domino": {"num_iterations": 2}})
  assert c.seed == 3 and c.domino.num_iterations == 2 and c.domino.num_envs == CNAMED["smoke"].domino.num_envs
  with pytest.raises(UserError, match="not a field of DominoConfig"):
    configs.resolve(CNAMED, "smoke", {"domino": {"nope": 1}})


def test_the_named_config_is_the_base_of_the_command_line():
  from doi_jax import train
  cmd = train.parse_command(["--config", "paper", "--data", "d", "--out", "o", "--epsilon", "0", "1"])
  assert cmd.config == "paper" and cmd.cfg.outer_steps == NAMED["paper"].outer_steps and cmd.cfg.epsilon == (0, 1)
  assert train.parse_command(["--out", "o", "--config=paper"]).cfg == NAMED["paper"]
  cmd = collect.parse_command(["--config", "smoke", "--out", "x", "--no-progress", "--force",
                               "--domino.num_iterations", "7", "--domino-checkpoints", "P"])
  assert (cmd.config, cmd.force, cmd.progress, cmd.cfg.domino.num_iterations) == ("smoke", True, False, 7)
  assert cmd.cfg.domino.num_envs == collect.NAMED["smoke"].domino.num_envs and cmd.cfg.domino_checkpoints == "P"


@pytest.mark.parametrize("command, options", [
    ("train", ["--data DIR", "--out RUN", "--config {default,paper,d4rl,d4rl_cpu}", "--progress, --no-progress", "--epsilon",
               "--fixed-sigma", "--variant {doi,smodice-dagger}", "--outer-steps INT", "--matmul-precision"]),
    ("collect", ["--out DIR", "--config {default,paper,smoke}", "--force, --no-force", "--progress, --no-progress",
                 "--domino-checkpoints", "--offline-episodes INT", "--domino.num-iterations INT"]),
])
def test_help_lists_every_option_with_its_default(command, options, capsys):
  assert cli_main([command, "--help"]) == 0
  text = capsys.readouterr().out
  for opt in options:
    assert opt in text, (opt, text)
  flat = " ".join(text.replace("│", " ").split())  # the help's box, unwrapped
  assert "(required)" in flat and "(default: default)" in flat


# ------------------------------------------------------------------ runs.py
def test_truncate_log_drops_later_and_torn_records(tmp_path):
  path = tmp_path / "metrics.jsonl"
  path.write_text("".join(json.dumps({"step": i}) + "\n" for i in range(1, 5)) + '{"step": 5, "x"')
  runs.truncate_log(path, "step", 2)
  assert [json.loads(l)["step"] for l in path.read_text().splitlines()] == [1, 2]
  mtime = path.stat().st_mtime_ns
  runs.truncate_log(path, "step", 2)
  assert path.stat().st_mtime_ns == mtime  # nothing to drop: untouched
  runs.truncate_log(tmp_path / "none.jsonl", "step", 1)  # no log yet


def test_json_floats_and_config_diff():
  assert runs.json_floats(np.array([1.5, np.nan, np.inf], np.float32)) == [1.5, None, None]
  assert runs.json_floats(np.float32(np.nan)) is None and runs.json_floats(2) == 2.0
  assert runs.config_diff({"a": 1, "b": {"c": 2}}, {"a": 1, "b": {"c": 3}, "d": 0}) == [
      "b.c: 3 in RUN, 2 now", "d: 0 in RUN, '<absent>' now"]
  assert runs.comparable({"x": 1, "provenance": {}}) == {"x": 1}


def test_importing_the_library_prints_nothing():
  """mujoco.mjx prints "Failed to import warp" where its optional GPU backend is absent; brax imports mjx, so every
  module that imports brax takes mjx from envs/_mjx.py first, and a library user sees no such lines."""
  import subprocess
  import sys
  mods = ["doi_jax", "doi_jax.collect", "doi_jax.domino.trainer", "doi_jax.dads.trainer", "doi_jax.dads.losses",
          "doi_jax.domino.testing", "envs.point", "envs.solo12", "envs.d4rl.walker2d", "envs.d4rl.halfcheetah",
          "envs.d4rl.ant"]
  for m in mods:  # one process each: the first import of brax is the one that prints
    r = subprocess.run([sys.executable, "-c", f"import {m}"], capture_output=True, text=True, timeout=300,
                       env={**__import__("os").environ, "JAX_PLATFORMS": "cpu"})
    assert r.returncode == 0, (m, r.stderr[-2000:])
    assert "warp" not in r.stdout + r.stderr, (m, r.stdout, r.stderr)


def test_an_interrupted_command_leaves_without_tearing_down_the_interpreter():
  """From the command line, an interrupted command exits 130 straight after its message (os._exit): the
  interpreter's teardown after an interrupt mid-computation could crash in XLA's or OpenGL's threads (exit 139).
  Called from Python, main returns 130 as before."""
  import subprocess
  import sys
  probe = (
      "import atexit, sys\n"
      "from doi_jax import cli, evaluate\n"
      "atexit.register(lambda: print('TEARDOWN', flush=True))\n"
      "def interrupted(argv):\n"
      "  raise KeyboardInterrupt\n"
      "evaluate.main = interrupted\n"
      "assert cli.main(['eval', '--run', 'x']) == 130\n"
      "sys.argv = ['doi', 'eval', '--run', 'x']\n"
      "sys.exit(cli.main())\n")
  r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300,
                     env={**__import__("os").environ, "JAX_PLATFORMS": "cpu"})
  assert r.returncode == 130, (r.returncode, r.stderr[-2000:])
  assert r.stderr.count("doi eval: interrupted; nothing half-written") == 2, r.stderr
  assert "TEARDOWN" not in r.stdout
