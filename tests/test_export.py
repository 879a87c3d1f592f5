"""`doi export` and `doi_jax.deploy`: a trained run's policies as a NumPy file that acts as the trained policy."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from doi_jax import deploy, export
from doi_jax.cli import main as cli_main
from doi_jax.doi.inference import make_inference_fn, policy_network
from doi_jax.errors import UserError
from doi_jax.synthetic import write_synthetic

REPO = Path(__file__).resolve().parents[1]
TINY_TRAIN = ["--num-skills", "3", "--batch-size", "16", "--outer-steps", "2", "--grad-steps", "2",
              "--classifier-steps", "5", "--expert-value-steps", "5", "--expert-policy-steps", "20",
              "--value-hidden", "8", "--policy-hidden", "16", "16", "--disc-hidden", "8", "--classifier-hidden", "8",
              "--disdain-members", "2", "--checkpoint-every", "2", "--epsilon", "0", "1",
              "--skill-policy-init", "random"]


def test_folded_layers_act_as_the_skill_conditioned_network():
  """Folding the skill's one-hot into the first bias gives each skill's own policy (random parameters, so that
  every skill acts differently and a wrong row would show)."""
  obs_dim, act_dim, skills = 5, 3, 4
  net = policy_network(act_dim, (16, 8))
  params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, obs_dim)), jnp.zeros((1, skills)))
  params = jax.tree.map(lambda x: x + 0.3 * jax.random.normal(jax.random.PRNGKey(1), x.shape), params)
  mean, std = np.linspace(-1, 1, obs_dim).astype(np.float32), np.linspace(0.5, 2, obs_dim).astype(np.float32)
  act = make_inference_fn(jax.tree.map(lambda x: x[None], params), mean, std, act_dim=act_dim, hidden=(16, 8),
                          num_skills=skills)
  obs = np.random.default_rng(0).normal(size=(64, obs_dim)).astype(np.float32) * 3
  outs = []
  for z in range(skills):
    layers = export.folded_layers(params, obs_dim, skills, z)
    assert [w.shape for w, _ in layers] == [(obs_dim, 16), (16, 8), (8, 2 * act_dim)]
    p = deploy.Policy(f"s{z}", layers, mean, std, act_dim, 7.24, (-5.0, 2.0))
    ref = np.asarray(act(jnp.asarray(obs), 0, z))
    np.testing.assert_allclose(p(obs), ref, atol=1e-5)
    outs.append(p(obs))
  assert min(np.max(np.abs(outs[i] - outs[j])) for i in range(skills) for j in range(i)) > 1e-2
  with pytest.raises(UserError, match="first layer takes"):
    export.folded_layers(params, obs_dim, skills + 1, 0)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
  root = tmp_path_factory.mktemp("export")
  data = write_synthetic(root / "data", n_episodes=10, episode_length=20, seed=0)
  run = root / "run"
  assert cli_main(["train", "--data", str(data), "--out", str(run), *TINY_TRAIN]) == 0
  return root, data, run


def test_export_writes_every_policy_and_they_act_as_the_trained_ones(tiny_run, capsys):
  from doi_jax import load_run
  root, data, run = tiny_run
  assert cli_main(["export", "--run", str(run)]) == 0
  out = run / "export" / "policies.npz"
  assert "match the trained ones" in capsys.readouterr().out
  pols = deploy.load(out)
  assert pols.names == ("expert", "eps=0/skill=0", "eps=0/skill=1", "eps=0/skill=2", "eps=1/skill=0",
                        "eps=1/skill=1", "eps=1/skill=2")
  assert pols["eps=1/skill=2"].info == {"kind": "skill", "epsilon": 1.0, "fixed_sigma": None, "skill": 2}
  assert pols.meta["check"]["max_abs_action_diff"] <= export.CHECK_TOL
  assert not [f for f in out.parent.iterdir() if f.name != out.name]  # no temporary file left behind

  trained = load_run(run)
  obs = np.asarray(json.loads(json.dumps(
      np.random.default_rng(3).normal(size=(32, trained.obs_dim)).tolist())), np.float32)
  np.testing.assert_allclose(pols["expert"](obs), np.asarray(trained.expert_apply(jnp.asarray(obs))), atol=1e-5)
  acts = {}
  for e in range(2):
    for z in range(3):
      name = f"eps={int(trained.epsilons[e])}/skill={z}"
      acts[name] = pols[name](obs)
      np.testing.assert_allclose(acts[name], np.asarray(trained.policy_apply(jnp.asarray(obs), e, z)), atol=1e-5)
  assert np.max(np.abs(acts["eps=1/skill=0"] - acts["eps=1/skill=1"])) > 1e-4  # skills are told apart
  noise = np.random.default_rng(4).standard_normal((32, trained.act_dim)).astype(np.float32)
  sampled = pols["eps=1/skill=2"](obs, noise=noise)
  assert np.all(np.abs(sampled) < 1) and np.max(np.abs(sampled - acts["eps=1/skill=2"])) > 1e-3

  # the reader alone: a fresh interpreter that imports only NumPy and the module file, not JAX
  code = ("import sys, importlib.util as u; s = u.spec_from_file_location('deploy', sys.argv[1]); "
          "m = u.module_from_spec(s); s.loader.exec_module(m); p = m.load(sys.argv[2]); "
          "import numpy as np; print(p['expert'](np.zeros(p['expert'].obs_dim)).shape, 'jax' in sys.modules)")
  r = subprocess.run([sys.executable, "-c", code, str(REPO / "doi_jax" / "deploy.py"), str(out)],
                     capture_output=True, text=True, timeout=120)
  assert r.returncode == 0, r.stderr
  assert r.stdout.split() == [f"({trained.act_dim},)", "False"]
  r = subprocess.run([sys.executable, "-m", "doi_jax.deploy", str(out)], capture_output=True, text=True,
                     timeout=120, cwd=REPO)
  assert r.returncode == 0 and "7 policies" in r.stdout and "eps=1/skill=2" in r.stdout, r.stdout + r.stderr


def test_export_refuses_bad_input_and_keeps_what_exists(tiny_run, capsys, tmp_path):
  root, data, run = tiny_run
  out = tmp_path / "two.npz"
  assert cli_main(["export", "--run", str(run), "--out", str(out), "--policies", "eps=1/skill=0", "expert"]) == 0
  assert deploy.load(out).names == ("eps=1/skill=0", "expert")
  before = out.read_bytes()
  assert cli_main(["export", "--run", str(run), "--out", str(out)]) == 2
  assert "exists; pass --force" in capsys.readouterr().err
  assert out.read_bytes() == before
  assert cli_main(["export", "--run", str(run), "--out", str(tmp_path / "x.npz"), "--policies", "eps=2/skill=0"]) == 2
  err = capsys.readouterr().err
  assert "'eps=2/skill=0' not in this run" in err and "eps=1/skill=2" in err
  assert cli_main(["export", "--run", str(run), "--out", str(tmp_path / "x.npz"), "--policies", "expert",
                   "expert"]) == 2
  assert "twice" in capsys.readouterr().err
  assert cli_main(["export", "--run", str(run), "--out", str(tmp_path / "x.txt")]) == 2
  assert "must end in .npz" in capsys.readouterr().err
  assert cli_main(["export", "--run", str(tmp_path / "nope")]) == 2
  assert "no such folder" in capsys.readouterr().err
  assert cli_main(["export", "--run", str(run), "--out", str(tmp_path / "x.npz"), "--data", str(tmp_path)]) == 2
  assert "is a folder, not an HDF5 file" in capsys.readouterr().err
  assert not (tmp_path / "x.npz").exists() and not (tmp_path / "x.txt").exists()
  assert cli_main(["export", "--run", str(run), "--out", str(out), "--force", "--policies", "expert"]) == 0
  assert deploy.load(out).names == ("expert",)


def test_deploy_reader_names_the_file_and_field_of_a_bad_file(tiny_run, tmp_path):
  root, data, run = tiny_run
  good = tmp_path / "good.npz"
  assert cli_main(["export", "--run", str(run), "--out", str(good), "--policies", "expert"]) == 0
  with np.load(good) as f:
    arrays = {k: f[k] for k in f.files}
  meta = json.loads(str(arrays["meta"]))

  def write(name, **change):
    path = tmp_path / name
    a = {**arrays, **{k: v for k, v in change.items() if v is not None}}
    for k in [k for k, v in change.items() if v is None]:
      a.pop(k)
    np.savez(path, **a)
    return path

  cases = [
      (write("nometa.npz", meta=None), "no `meta` entry"),
      (write("version.npz", meta=np.array(json.dumps({**meta, "format_version": 99}))), "format_version"),
      (write("format.npz", meta=np.array(json.dumps({**meta, "format": "other"}))), "meta.format"),
      (write("std.npz", obs_std=np.zeros_like(arrays["obs_std"])), "obs_std"),
      (write("layer.npz", p0_w1=arrays["p0_w1"][:, :1]), "layer 1"),
      (write("missing.npz", p0_b0=None), "missing array 'p0_b0'"),
      (write("nan.npz", p0_w0=np.full_like(arrays["p0_w0"], np.nan)), "non-finite"),
  ]
  for path, msg in cases:
    with pytest.raises(deploy.PolicyFileError, match=msg) as e:
      deploy.load(path)
    assert str(path) in str(e.value)
  junk = tmp_path / "junk.npz"
  junk.write_bytes(b"not a zip")
  with pytest.raises(deploy.PolicyFileError, match="cannot be read"):
    deploy.load(junk)
  text = tmp_path / "notes.txt"   # np.load would call it "pickled (object) data"
  text.write_text("obs_dim 12\n")
  with pytest.raises(deploy.PolicyFileError, match="not an .npz file") as e:
    deploy.load(text)
  assert str(text) in str(e.value) and "pickle" not in str(e.value)
  with pytest.raises(deploy.PolicyFileError, match="no such file"):
    deploy.load(tmp_path / "absent.npz")
  p = deploy.load(good)
  with pytest.raises(KeyError, match="no policy 'eps=0/skill=0'; it has expert"):
    p["eps=0/skill=0"]
  with pytest.raises(ValueError, match="expected"):
    p["expert"](np.zeros(3))


@pytest.mark.parametrize("name,gears", [("walker2d", [100.0] * 6),
                                        ("halfcheetah", [120.0, 90.0, 60.0, 120.0, 60.0, 30.0]),
                                        ("ant", [150.0] * 8)])
def test_control_mapping_of_the_d4rl_envs_is_gyms(name, gears):
  """The actuators a user must drive, as gym's v2 models define them (torque = gear · action)."""
  import envs
  env = envs.make(name)
  c = export.control_of(env)
  assert [a["gear"] for a in c["actuators"]] == gears
  assert all(a["ctrlrange"] == [-1.0, 1.0] for a in c["actuators"])
  assert c["dt"] == pytest.approx({"walker2d": 0.008, "halfcheetah": 0.05, "ant": 0.05}[name])
  assert c["dt"] == pytest.approx(float(env.dt))
  assert "qvel" in c["observation"] and "order (the names)" in c["observation"]


def test_control_mapping_of_solo12_is_the_pd_the_env_simulates():
  import envs
  from envs.solo12 import constants as C
  c = export.control_of(envs.make("solo12_locomotion"))
  assert c["dt"] == pytest.approx(0.02) and c["lag_s"] == pytest.approx(0.015)
  assert c["joint_order"] == list(C.JOINTS) == [a["joint"] for a in c["actuators"]]
  assert all(a["kp"] == C.KP and a["kd"] == C.KD and a["forcerange"] == [-C.TORQUE_LIMIT, C.TORQUE_LIMIT]
             for a in c["actuators"])
  np.testing.assert_allclose(c["default_pose"], C.DEFAULT_POSE, atol=1e-6)
  assert c["action_scale"] == C.ACTION_SCALE
  no_lag = export.control_of(envs.make("solo12_locomotion", lag_steps=0))
  assert no_lag["lag_s"] == 0 and "sent 0 ms later" in no_lag["mapping"]


@pytest.fixture(scope="module")
def solo12_export(tmp_path_factory):
  from test_eval import _write_tiny_solo12_data
  root = tmp_path_factory.mktemp("export_solo12")
  data = _write_tiny_solo12_data(root / "data")
  run = root / "run"
  assert cli_main(["train", "--data", str(data), "--out", str(run), *TINY_TRAIN]) == 0
  out = root / "solo.npz"
  assert cli_main(["export", "--run", str(run), "--out", str(out)]) == 0
  return out


def test_export_of_a_solo12_run_says_what_the_robot_must_feed_and_do(solo12_export):
  """The observation names, the command the data was collected with, and the PD mapping travel with the policies."""
  pols = deploy.load(solo12_export)
  m = pols.meta
  assert m["env"] == "solo12_locomotion" and m["obs_dim"] == 48 and m["act_dim"] == 12
  names = m["observation"]["names"]
  assert len(names) == 48 and names[:3] == ["lin_vel_0", "lin_vel_1", "lin_vel_2"] and names[45:] == [
      "command_0", "command_1", "command_2"]
  assert "base frame" in m["observation"]["description"]
  assert m["env_settings"]["fixed_command"] == [1.0, 0.0, 0.0]
  assert m["control"]["dt"] == pytest.approx(0.02) and len(m["control"]["actuators"]) == 12
  assert m["check"]["rows"] == 60  # the dataset's own observations
  text = deploy.describe(pols)
  assert "every 0.02 s" in text and "kp 5.0" in text and "command_2" in text


def _with_random_policy(src: Path, dst: Path, lag_s: float) -> Path:
  """The file with π_E's weights replaced by random ones (the tiny run's policies barely move the joints) and the
  control entry's lag set to lag_s."""
  with np.load(src) as f:
    a = {k: f[k] for k in f.files}
  meta = json.loads(str(a["meta"]))
  rng = np.random.default_rng(0)
  for k in [k for k in a if k.startswith("p0_")]:
    a[k] = (0.5 * rng.standard_normal(a[k].shape)).astype(np.float32)
  meta["control"]["lag_s"] = lag_s
  np.savez(dst, **{**a, "meta": np.array(json.dumps(meta))})
  return dst


@pytest.mark.slow
def test_the_files_control_loop_in_plain_mujoco_follows_the_mjx_env(solo12_export, tmp_path):
  """experiments/sim2sim.py runs a policy in MuJoCo's C simulator by the file's observation and control entries
  alone. With the file as written, it follows doi eval's MJX env to ~1e-6 over 10 control steps of a policy that
  swings the joints; with the lag left out (a wrong control entry), the two part by centimetres."""
  from repo_scripts import load_script
  sim2sim = load_script("experiments/sim2sim.py")
  right = sim2sim.run(str(_with_random_policy(solo12_export, tmp_path / "right.npz", 0.015)), "expert", 1, 0.5, 0)
  wrong = sim2sim.run(str(_with_random_policy(solo12_export, tmp_path / "wrong.npz", 0.0)), "expert", 1, 0.5, 0)
  assert right["lag_physics_steps"] == 3 and wrong["lag_physics_steps"] == 0
  assert right["reset_obs_gap"] < 1e-5
  assert right["qpos_gap_within"]["10"] < 1e-4, right["qpos_gap_within"]  # later, contacts make them part
  assert wrong["qpos_gap_within"]["5"] > 1e-2, wrong["qpos_gap_within"]
  moved = right["episodes_detail"]["mujoco"][0]
  assert moved["steps"] == 25 and abs(moved["mean_vx"]) > 1e-2  # the random policy does move the robot


def _random_policy_file(env_name: str, path: Path, scale: float = 1.0, **control_changes) -> Path:
  """A policy file for env_name by the file format alone (a random 2-layer MLP), with the env's control entry."""
  import envs
  env = envs.make(env_name)
  control = export.control_of(env)
  control.pop("observation")
  control.update(control_changes)
  d, a = env.observation_size, env.action_size
  rng = np.random.default_rng(0)
  sizes = [d, 32, 2 * a]
  arrays = {"obs_mean": np.zeros(d, np.float32), "obs_std": np.ones(d, np.float32)}
  for i in range(2):
    arrays[f"p0_w{i}"] = (scale * rng.standard_normal(sizes[i:i + 2]) / np.sqrt(sizes[i])).astype(np.float32)
    arrays[f"p0_b{i}"] = (scale * rng.standard_normal(sizes[i + 1])).astype(np.float32)
  meta = {"format": deploy.FORMAT, "format_version": deploy.FORMAT_VERSION, "obs_dim": d, "act_dim": a,
          "policies": [{"name": "expert", "kind": "expert", "num_layers": 2}],
          "output": {"mean_clamp": 7.24, "log_std_range": [-5.0, 2.0]}, "env": env_name, "env_settings": {},
          "control": control}
  np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
  return path


@pytest.mark.slow
@pytest.mark.parametrize("env_name", ["walker2d", "halfcheetah", "ant"])
def test_d4rl_policy_files_in_plain_mujoco_follow_the_mjx_env(env_name, tmp_path):
  """The D4RL robots' observation descriptions (walker2d's world-z torso height and velocity clip, the ant's zero
  contact entries) and control entries (motor control held for dt / physics_dt steps) reproduce the MJX env."""
  from repo_scripts import load_script
  sim2sim = load_script("experiments/sim2sim.py")
  right = sim2sim.run(str(_random_policy_file(env_name, tmp_path / "right.npz")), "expert", 1, 1.0, 0)
  # within 5 control steps: ≤ 5e-5 on these three (the ant's contacts part the two simulators soonest)
  assert right["reset_obs_gap"] < 1e-5 and right["qpos_gap_within"]["5"] < 1e-3, right["qpos_gap_within"]
  assert right["mujoco"]["falls"] == right["mjx"]["falls"] and right["mujoco"]["steps"] == right["mjx"]["steps"]
  dt = export.control_of(__import__("envs").make(env_name))["dt"]
  wrong = sim2sim.run(str(_random_policy_file(env_name, tmp_path / "wrong.npz", dt=2 * dt)), "expert", 1, 1.0, 0)
  assert wrong["qpos_gap_within"]["1"] > 1e-2, wrong["qpos_gap_within"]  # the wrong control period


def test_policy_names_are_unique_and_accept_other_spellings():
  names = export.policy_names(np.array([1.0, 1.0, 0.5]), np.full(3, np.nan), 2)
  assert [n for n, _ in names] == ["expert", "eps=1#0/skill=0", "eps=1#0/skill=1", "eps=1#1/skill=0",
                                   "eps=1#1/skill=1", "eps=0.5/skill=0", "eps=0.5/skill=1"]
  assert export.resolve_names(["eps=0.50/skill=1"], names)[0][0] == "eps=0.5/skill=1"
  assert export.resolve_names(["eps=1#1/skill=0"], names)[0][1]["sweep_index"] == 1
  with pytest.raises(UserError, match="matches eps=1#0/skill=0, eps=1#1/skill=0"):
    export.resolve_names(["eps=1/skill=0"], names)
  with pytest.raises(UserError, match="twice"):
    export.resolve_names(["eps=0.5/skill=1", "eps=.5/skill=1"], names)
  sigma = export.policy_names(np.array([np.nan, 2.0]), np.array([0.5, 0.8]), 1)
  assert [n for n, _ in sigma] == ["expert", "sigma=0.5/skill=0", "sigma=0.8/skill=0"]
  assert export.resolve_names(["sigma=0.80/skill=0"], sigma)[0][0] == "sigma=0.8/skill=0"


def test_export_with_the_data_elsewhere_a_wrong_dataset_or_an_unfinished_run(tiny_run, tmp_path, capsys):
  import shutil
  root, data, run = tiny_run
  # --policies given twice adds up; names for the data's own entries (an env outside the registry)
  out = tmp_path / "a.npz"
  assert cli_main(["export", "--run", str(run), "--out", str(out), "--policies", "expert", "--policies",
                   "eps=1.0/skill=1"]) == 0
  assert "2 policies" in capsys.readouterr().out
  pols = deploy.load(out)
  assert pols.names == ("expert", "eps=1/skill=1")
  assert pols.meta["observation"]["names"] == ["x", "y", "vx", "vy"]
  assert pols.meta["check"]["observations"] == "dataset"
  # the data moved: a note, no env settings, the check on random observations (and the file says so)
  moved = tmp_path / "moved"
  shutil.copytree(run, moved)
  cfg = json.loads((moved / "config.json").read_text())
  cfg["data"] = str(tmp_path / "gone")
  (moved / "config.json").write_text(json.dumps(cfg))
  assert cli_main(["export", "--run", str(moved), "--out", str(tmp_path / "b.npz")]) == 0
  printed = capsys.readouterr().out
  assert "is not there any more (pass --data)" in printed and "on 512 random observations" in printed
  meta = deploy.load(tmp_path / "b.npz").meta
  assert meta["check"]["observations"].startswith("random") and meta["notes"]
  # the data given as a file, as `doi train --data FILE --expert FILE2` takes it
  assert cli_main(["export", "--run", str(moved), "--out", str(tmp_path / "c.npz"), "--data",
                   str(data / "offline.hdf5")]) == 0
  assert "on 200 dataset observations" in capsys.readouterr().out
  # another dataset of the same shape is refused by its fingerprint
  other = write_synthetic(tmp_path / "other", n_episodes=10, episode_length=20, seed=1)
  assert cli_main(["export", "--run", str(run), "--out", str(tmp_path / "d.npz"), "--data", str(other)]) == 2
  assert "not the dataset this run was trained on" in capsys.readouterr().err
  # a run that has not finished training (no ratios.npz) is refused, as by doi eval
  (moved / "ratios.npz").unlink()
  assert cli_main(["export", "--run", str(moved), "--out", str(tmp_path / "e.npz")]) == 2
  assert "has not finished training" in capsys.readouterr().err
  # --out a folder
  (tmp_path / "f.npz").mkdir()
  for target in (tmp_path, tmp_path / "f.npz"):
    assert cli_main(["export", "--run", str(run), "--out", str(target), "--force"]) == 2
  err = capsys.readouterr().err
  assert "must end in .npz" in err and "is a folder" in err
  assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temporary file left


def test_deployed_policy_refuses_bad_noise_and_non_finite_observations(tiny_run, tmp_path):
  root, data, run = tiny_run
  out = tmp_path / "p.npz"
  assert cli_main(["export", "--run", str(run), "--out", str(out), "--policies", "expert"]) == 0
  p = deploy.load(out)["expert"]
  obs = np.zeros((3, p.obs_dim), np.float32)
  assert p(obs, noise=np.zeros((3, p.act_dim))).shape == (3, p.act_dim)
  for noise in (np.zeros((4, 3, p.act_dim)), np.zeros(1), 0.0, np.zeros((3, p.act_dim + 1))):
    with pytest.raises(ValueError, match="noise has shape"):
      p(obs, noise=noise)
  for value in (np.nan, np.inf, -np.inf):   # NaN would become a NaN action, ±inf a saturated ±1 one
    noise = np.zeros((3, p.act_dim))
    noise[2, 1] = value
    with pytest.raises(ValueError, match=r"noise entries \[1\] are not finite"):
      p(obs, noise=noise)
  obs[1, 2] = np.nan
  with pytest.raises(ValueError, match=r"observation entries \[2\] are not finite"):
    p(obs)


def test_joint_target_controller_builds_the_envs_observation_and_targets(solo12_export, tmp_path):
  """The robot's side of a Solo12 file: from sensor readings (here the MJX env's state) the controller builds the
  env's own observation, previous action and command included, and returns the joint targets the env applies."""
  import jax
  import envs
  from repo_scripts import load_script
  sim2sim = load_script("experiments/sim2sim.py")
  path = _with_random_policy(solo12_export, tmp_path / "r.npz", 0.015)
  pols = deploy.load(path)
  ctrl = deploy.JointTargetController(pols, "expert")
  env = envs.make("solo12_locomotion", randomize=False, obs_noise=0.0, fixed_command=(1.0, 0.0, 0.0))
  state = env.reset(jax.random.PRNGKey(0))
  step = jax.jit(env.step)
  for _ in range(3):
    ps = state.pipeline_state
    readings = sim2sim.solo12_readings(np.asarray(ps.qpos, np.float64), np.asarray(ps.qvel, np.float64))
    np.testing.assert_allclose(ctrl.observation(**readings), np.asarray(state.obs), atol=1e-5)
    target = ctrl(**readings)
    action = pols["expert"](np.asarray(state.obs))
    np.testing.assert_allclose(ctrl.last_action, action, atol=1e-6)
    c = pols.meta["control"]
    lo = np.array([a["ctrlrange"][0] for a in c["actuators"]])
    hi = np.array([a["ctrlrange"][1] for a in c["actuators"]])
    np.testing.assert_allclose(target, np.clip(np.asarray(c["default_pose"]) + c["action_scale"] * action, lo, hi),
                               atol=1e-6)
    state = step(state, action)
  assert np.any(np.abs(ctrl.last_action) > 0.1)  # the previous action was carried, not zero
  ctrl.reset()
  assert not ctrl.last_action.any()
  with pytest.raises(TypeError, match="give exactly the readings"):
    ctrl(lin_vel=np.zeros(3))
  with pytest.raises(ValueError, match=r"joint_angles has shape \(11,\)"):
    ctrl(**{**readings, "joint_angles": np.zeros(11)})
  with pytest.raises(TypeError, match="unknown: joint_pos"):
    ctrl(**{**readings, "joint_pos": readings["joint_angles"]})
  with pytest.raises(ValueError, match="not m/s²"):
    ctrl(**{**readings, "gravity": 9.81 * np.asarray(readings["gravity"])})
  with pytest.raises(ValueError, match=r"joint_vel\[3\] is not finite"):
    ctrl(**{**readings, "joint_vel": np.where(np.arange(12) == 3, np.nan, 0.0)})
  # the data had one command: another is refused unless asked for
  with pytest.raises(ValueError, match="trained on data with the command"):
    ctrl.set_command([0.5, 0.0, 0.0])
  with pytest.raises(ValueError, match="must be 3 finite numbers"):
    deploy.JointTargetController(pols, "expert", command=[1.0, 0.0])
  with pytest.raises(TypeError, match="numpy Generator"):
    deploy.JointTargetController(pols, "expert", noise_rng=0)
  other = deploy.JointTargetController(pols, "expert", command=[0.5, 0.0, 0.0], allow_other_command=True)
  assert other.observation(**readings)[45:].tolist() == [0.5, 0.0, 0.0]
  walker = deploy.load(_random_policy_file("walker2d", tmp_path / "w.npz"))
  with pytest.raises(deploy.PolicyFileError, match="something other than joint targets"):
    deploy.JointTargetController(walker, "expert")
