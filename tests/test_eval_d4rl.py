"""`doi eval` on a D4RL env: a real `doi train` run on a tiny hand-made walker2d dataset, then the MJX Monte Carlo
in walker2d — normalised scores when the data records reference returns (and none when it does not), ψ_z from the
env's φ, the env's behaviour statistic (torso height) — plus the parts that need no simulation: the reference-return
reader, the summaries of an env without a command, height or φ, and the ant's direction-of-travel statistic.

CPU budget: one training and two evaluations of 6-step episodes. Building the MJX rollout and loading the run (its
networks' initialisation, eager) are the expensive parts on a CPU, so here each is done once (`fast_eval`): the
rollout is compiled with XLA's CPU optimisations off (as tests/test_d4rl_envs.py builds its programs: the episodes
are 6 steps, building them is what costs), and the second evaluation (same run, env and sizes) reuses both."""

from __future__ import annotations

# MUJOCO_GL: tests/conftest.py picks a working backend (or disabled) before anything imports mujoco.
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import envs
from doi_jax import evaluate, video
from doi_jax.cli import main as cli_main
from doi_jax.dataset import DatasetWriter, load_offline
from doi_jax.evaluation import behaviour as B
from doi_jax.evaluation.inputs import reference_returns
from test_eval import TINY_TRAIN

REFERENCE = {"random": -2.0, "expert": 8.0}
STEPS = 6  # --episode-length of the evaluations (the data's episodes have 10)


def _write_tiny_walker2d_data(d: Path, n_ep: int = 6, t_len: int = 10, reference: dict | None = None) -> Path:
  """A hand-made walker2d-shaped dataset (17-D observations, 6-D actions, env attr walker2d) and a collect.json
  as the D4RL collection writes it (config at the top, `results.reference_returns` once done).

  Random rows suffice: the test checks the evaluation pipeline in MJX, not what the policies learned."""
  d.mkdir(parents=True, exist_ok=True)
  rng = np.random.default_rng(0)
  n = n_ep * t_len
  obs = rng.normal(scale=0.3, size=(n + 1, 17)).astype(np.float32)
  obs[:, 0] += 1.25  # torso height
  timeouts = np.zeros(n, bool)
  timeouts[t_len - 1::t_len] = True
  attrs = {"env": "walker2d", **envs.projection_attrs("walker2d"),
           "obs_names": envs.observation_names("walker2d"), "episode_length": t_len}
  with DatasetWriter(d / "offline.hdf5", attrs) as w:
    w.append({"observations": obs[:-1], "actions": rng.uniform(-1, 1, (n, 6)).astype(np.float32),
              "next_observations": obs[1:], "terminals": np.zeros(n, bool), "timeouts": timeouts,
              "rewards": rng.random(n).astype(np.float32),
              "infos/is_expert": np.repeat(np.arange(n_ep) < 2, t_len)})
  with DatasetWriter(d / "expert.hdf5", attrs) as w:
    w.append({"observations": obs[:20]})
  record = {"env": "walker2d", "recipe": "mixture", "episode_length": t_len}
  if reference is not None:
    record["results"] = {"reference_returns": reference}
  (d / "collect.json").write_text(json.dumps(record))
  return d


FAST_XLA = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}


@pytest.fixture(scope="module")
def fast_eval():
  """`doi eval`'s make_rollout, compiled with FAST_XLA and kept per (env, settings, sizes), and load_run, kept per
  run folder, for this module."""
  from doi_jax import train
  from doi_jax.evaluation import rollouts, run
  real, built = rollouts.make_rollout, {}
  real_load, loaded = train.load_run, {}

  def load_run(path):
    key = str(Path(path).resolve())
    if key not in loaded:
      loaded[key] = real_load(path)
    return loaded[key]

  def make_rollout(env, act_fn, num_policies, episodes, num_steps, gamma, behaviour=None, trace_info=None):
    key = (type(env.unwrapped).__name__, repr(getattr(env, "config", None)), num_policies, episodes, num_steps, gamma,
           behaviour)
    if key not in built:
      traced: dict = {}
      fn = real(env, act_fn, num_policies, episodes, num_steps, gamma, behaviour=behaviour, trace_info=traced)
      compiled = {}

      def call(k, info):
        if "exe" not in compiled:
          compiled["exe"] = fn.lower(k).compile(FAST_XLA)
        if info is not None:
          info.update(traced)
        return compiled["exe"](k)
      built[key] = call
    return lambda k: built[key](k, trace_info)

  with pytest.MonkeyPatch.context() as mp:
    mp.setattr(run, "make_rollout", make_rollout)
    mp.setattr(train, "load_run", load_run)  # evaluate_run imports it from doi_jax.train when called
    yield built


@pytest.fixture(scope="module")
def walker_run(tmp_path_factory, fast_eval):
  root = tmp_path_factory.mktemp("eval_walker2d")
  data = _write_tiny_walker2d_data(root / "data", reference=REFERENCE)
  run = root / "run"
  assert cli_main(["train", "--data", str(data), "--out", str(run), "--config", "d4rl_cpu", *TINY_TRAIN]) == 0
  return root, data, run


def _eval(run: Path, data: Path, out: Path) -> dict:
  assert cli_main(["eval", "--run", str(run), "--data", str(data), "--out", str(out), "--episodes", "2",
                   "--episode-length", str(STEPS), "--no-video", "--bootstrap", "20"]) == 0
  return json.loads((out / "eval.json").read_text())  # strict JSON (no NaN)


def test_eval_walker2d_normalised_score_psi_and_torso_height(walker_run, monkeypatch):
  from doi_jax import figures
  root, data, run = walker_run
  drawn, draw = {}, figures.return_and_height_std
  monkeypatch.setattr(figures, "return_and_height_std", lambda *a, **k: drawn.update(k) or draw(*a, **k))
  ev = _eval(run, data, root / "eval_ref")
  # Fig. 3b's right panel names walker2d's statistic, not Solo12's base height
  assert drawn["diversity_label"] == "std over skills of the mean torso height (m)"
  assert drawn["diversity_title"] == "Behavioural diversity (torso height)"
  on = ev["online"]
  assert ev["env"] == "walker2d" and ev["episode_length"] == STEPS and on["episodes"] == 2
  # the D4RL config and the files' two projections: the classifier on all 17 columns, the discriminator on three
  # (the files give both, so the reproduce command does not repeat them)
  assert "--config d4rl_cpu" in ev["train_command"] and "--disc-projection" not in ev["train_command"]
  rec = json.loads((run / "config.json").read_text())
  assert rec["dataset"]["projection"] == list(range(17)) and rec["dataset"]["disc_projection"] == [8, 0, 1]
  assert rec["disc_projection_source"] == "attribute"
  # walker2d takes an episode length, not Solo12's command or domain randomisation
  assert ev["env_settings"] == {"episode_length": 10}
  assert ev["obstacle"] is None and any("no obstacle variant" in n for n in ev["notes"])
  assert on["reference_returns"] == {**REFERENCE, "source": "collect.json results"}
  # ψ from the env's φ: walker2d's 9 (clipped) generalised velocities
  assert on["psi_features"] == {"from": "info['phi']", "names": list(envs.d4rl.LAYOUTS["walker2d"]["phi_names"])}
  assert all(np.isfinite(x["value"]) and x["value"] >= 0 for x in on["sr_distance"]) and len(on["sr_distance"]) == 2
  # the behaviour statistic: std over skills of the mean torso height
  assert on["behaviour"]["quantity"] == "torso height" and on["behaviour"]["across_skills"] == "base_height_std"
  assert len(on["base_height_std"]) == 2 and all(np.isfinite(x["value"]) for x in on["base_height_std"])
  span = REFERENCE["expert"] - REFERENCE["random"]
  for policy in [on["expert"]] + [s for row in on["skills"] for s in row]:
    assert "vel_err" not in policy  # no command in walker2d
    assert len(policy["psi"]) == 9 and np.all(np.isfinite(policy["psi"]))
    assert 0.8 < policy["base_height"]["mean"] < 2.0  # a walker, upright at the start of its episodes
    assert 1 <= policy["episode_length"]["mean"] <= STEPS
    ns = policy["normalized_score"]
    np.testing.assert_allclose(ns["mean"], 100 * (policy["return"]["mean"] - REFERENCE["random"]) / span, rtol=1e-9)
    assert ns["ci95"][0] <= ns["mean"] <= ns["ci95"][1] and ns["n"] == 2
  np.testing.assert_allclose(on["normalized_score_mean"],
                             [np.mean([s["normalized_score"]["mean"] for s in row]) for row in on["skills"]])
  for key in ("fig2a", "fig2b", "fig3a", "fig3b", "fig4a", "fig4b"):
    assert (root / "eval_ref" / "figures" / ev["figures"][key]).is_file()
  report = (root / "eval_ref" / "report.md").read_text()
  assert "normalised score" in report and "R_random = -2.0, R_expert = 8.0" in report
  assert "std over skills of mean torso height (m)" in report and "vx − cmd" not in report
  assert "rootx_vel" in report  # the names of φ

  # The same data without reference returns: everything else, and no normalised score
  plain = root / "data_plain"
  shutil.copytree(data, plain)
  rec = json.loads((plain / "collect.json").read_text())
  rec.pop("results")
  (plain / "collect.json").write_text(json.dumps(rec))
  with pytest.MonkeyPatch.context() as mp:  # the figures were checked above: not drawn again
    mp.setattr("doi_jax.evaluation.command.make_figures", lambda *a, **k: {})
    ev2 = _eval(run, plain, root / "eval_plain")
  on2 = ev2["online"]
  assert on2["reference_returns"] is None and on2["normalized_score_mean"] is None
  assert all(s["normalized_score"] is None for row in on2["skills"] for s in row)
  assert on2["expert"]["normalized_score"] is None and any("no reference returns" in n for n in ev2["notes"])
  assert on2["skills"][1][0]["return"] == on["skills"][1][0]["return"] and on2["sr_distance"] == on["sr_distance"]
  assert "No normalised score" in (root / "eval_plain" / "report.md").read_text()


def test_reference_returns_reader(tmp_path):
  """collect.json at the top or under results; the dataset attr overrides; anything unusable counts as none."""
  d = _write_tiny_walker2d_data(tmp_path / "d", n_ep=2, t_len=3)
  off = load_offline(d / "offline.hdf5")
  assert reference_returns(off, d) is None and reference_returns(None, None) is None
  (d / "collect.json").write_text(json.dumps({"reference_returns": {"random": 1, "expert": {"mean": 5.0}}}))
  assert reference_returns(off, d) == {"random": 1.0, "expert": 5.0, "source": "collect.json"}
  for bad in ({"random": 1.0}, {"random": 1.0, "expert": 1.0}, {"random": None, "expert": 2.0},
              {"random": "x", "expert": 2.0}, [1.0, 2.0]):
    (d / "collect.json").write_text(json.dumps({"reference_returns": bad}))
    assert reference_returns(off, d) is None, bad
  (d / "collect.json").write_text("{not json")
  assert reference_returns(off, d) is None
  d2 = tmp_path / "d2"
  d2.mkdir()
  with DatasetWriter(d2 / "offline.hdf5", {"env": "walker2d", "reference_returns": json.dumps(REFERENCE)}) as w:
    w.append({"observations": np.zeros((3, 17), np.float32), "actions": np.zeros((3, 6), np.float32),
              "next_observations": np.zeros((3, 17), np.float32), "terminals": np.zeros(3, bool),
              "timeouts": np.array([0, 0, 1], bool)})
  (d2 / "collect.json").write_text(json.dumps({"results": {"reference_returns": {"random": 0.0, "expert": 1.0}}}))
  assert reference_returns(load_offline(d2 / "offline.hdf5"), d2) == {
      **REFERENCE, "source": "offline.hdf5 attr reference_returns"}


def test_env_settings_take_only_the_fields_of_the_env(tmp_path):
  d = _write_tiny_walker2d_data(tmp_path / "d", n_ep=2, t_len=3)
  off = load_offline(d / "offline.hdf5")
  assert evaluate.env_settings(off, d, "walker2d") == {"episode_length": 3}
  assert evaluate.env_settings(off, d, "solo12_locomotion") == {"randomize": True, "episode_length": 3,
                                                                "fixed_command": (1.0, 0.0, 0.0)}
  assert evaluate.env_settings(off, d) == evaluate.env_settings(off, d, "solo12_locomotion")
  # An ant collected for another heading (`doi collect --heading-deg`) is evaluated with that heading's reward.
  off.attrs["heading_deg"] = 90.0
  assert evaluate.env_settings(off, d, "ant") == {"episode_length": 3, "heading_deg": 90.0}
  assert evaluate.env_settings(off, d, "walker2d") == {"episode_length": 3}


def test_every_registered_env_is_simulated_and_builtins_have_a_behaviour_statistic():
  assert set(evaluate.SIMULATED_ENVS) == set(envs.names())
  for name in envs.names():
    beh = B.of(name)
    assert beh is not None and beh.kind in ("std", "direction"), name
    assert beh.describe == (not name.startswith("solo12")), name
  for name in ("walker2d", "halfcheetah", "ant"):
    assert len(B.phi_names(name)) == {"walker2d": 9, "halfcheetah": 9, "ant": 14}[name]
  assert B.phi_names("solo12_locomotion") is None


def _fake_rollout(e_count: int, z_count: int, b: int, rng) -> dict:
  p = e_count * z_count + 1
  return {"return": rng.normal(size=(p, b)), "length": np.full((p, b), 5.0), "fell": np.zeros((p, b))}


def test_online_summary_of_a_bare_env_has_no_psi_height_or_command():
  """An env whose info has none of φ, projection, command or base_height (a user's): return, length, fall rate."""
  rng = np.random.default_rng(0)
  on = evaluate.summarise_online(_fake_rollout(2, 3, 4, rng), 2, 3, None, 10, 0)
  assert on["sr_distance"] is None and on["base_height_std"] is None
  assert set(on["skills"][0][0]) == {"return", "episode_length", "fall_rate", "return_pct_expert",
                                     "return_pct_data_expert", "psi"}
  assert on["skills"][0][0]["psi"] is None and "normalized_score_mean" not in on and "behaviour" not in on
  assert "sr_distance" not in evaluate.aggregate([evaluate.RunResult(
      path=Path("r"), summary={"offline": {"l1_pairwise": [0.1, 0.2]}, "online": on, "env": "mine",
                               "sweep": {"axis": "epsilon", "values": [0.0, 1.0]}, "num_skills": 3},
      ratios={}, log=[])])


def test_ant_direction_of_travel():
  """Skills that walk along +x, +y and −x: headings 0, 90, 180 degrees and a mean pairwise angle of 120."""
  rng = np.random.default_rng(0)
  e_count, z_count, b = 1, 3, 8
  res = _fake_rollout(e_count, z_count, b, rng)
  v = np.array([[1.0, 0.0], [0.0, 0.5], [-2.0, 0.0], [0.3, 0.3]])  # 3 skills, then the expert
  res["behaviour"] = np.repeat(v[:, None], b, axis=1) + rng.normal(scale=1e-3, size=(4, b, 2))
  on = evaluate.summarise_online(res, e_count, z_count, None, 20, 0, reference=REFERENCE, behaviour=B.of("ant"))
  heads = [s["direction_of_travel"]["heading_deg"] for s in on["skills"][0]]
  np.testing.assert_allclose(np.abs(heads), [0.0, 90.0, 180.0], atol=0.5)
  np.testing.assert_allclose([s["direction_of_travel"]["speed"] for s in on["skills"][0]], [1.0, 0.5, 2.0], atol=1e-2)
  np.testing.assert_allclose(on["expert"]["direction_of_travel"]["heading_deg"], 45.0, atol=0.5)
  spread = on["heading_spread_deg"][0]
  np.testing.assert_allclose(spread["value"], 120.0, atol=0.5)
  assert spread["ci95"][0] <= spread["value"] <= spread["ci95"][1]
  assert on["behaviour"]["across_skills"] == "heading_spread_deg"
  assert on["reference_returns"] == REFERENCE and len(on["normalized_score_mean"]) == 1
  # report.md's online tables (no height, no φ in this fake rollout)
  from doi_jax.evaluation.report import report_sections
  s = {"sweep": {"labels": ["ε=1"]}, "num_skills": z_count, "env": "ant", "online": on, "obstacle": None,
       "offline": {"eta_per_skill": [[{"q50": 1.0}] * z_count], "eta_expert": {"q50": 1.0, "q05": 0.5, "q95": 2.0,
                                                                               "max": 3.0}}}
  text = "\n".join(report_sections(s, {"l1_pairwise": {"mean": [0.1], "std": [0.0], "n": 1}}, {}))
  assert "mean pairwise angle between skills' directions of travel (deg)" in text and "| 90 (0.50) |" in text
  assert "mean over skills of normalised score" in text


def test_an_env_without_renderer_gets_a_clear_error():
  envs.register("no_render_env", lambda: None)
  try:
    with pytest.raises(RuntimeError, match="no renderer"):
      video.render_clips(np.zeros((1, 2, 3)), env_name="no_render_env")
  finally:
    envs.unregister("no_render_env")


@pytest.mark.render
def test_render_clips_of_a_d4rl_env():
  """video.render_clips draws with the env's own renderer (envs.render_fn), here walker2d's."""
  from envs.d4rl.walker2d import build_mj_model
  qpos = np.tile(build_mj_model().qpos0, (3, 1))
  (clip,) = video.render_clips(qpos[None], 32, 48, env_name="walker2d")
  assert clip.shape == (3, 32, 48, 3) and clip.dtype == np.uint8 and clip.std() > 0


def test_ratio_shares_per_data_source():
  """A mixture with extra experts (`doi collect --extra-experts`) labels rows by infos/source: eval.json gives each
  skill's η mass per source, so one sees which expert each skill imitates."""
  import types
  from doi_jax.evaluation.summaries import offline_metrics
  source = np.repeat([0, 0, 1, 2], 5)                      # 20 rows: 10 of source 0, 5 of each extra expert
  eta = np.ones((1, 2, 20))
  eta[0, 0] = np.where(source == 1, 4.0, 0.0)              # skill 0 on extra expert 1's rows only
  eta[0, 1] = np.where(source == 0, 2.0, 0.0)              # skill 1 on source 0's rows only
  ratios = {"eta": eta, "epsilon": np.array([4.0]), "eta_expert": np.where(source == 0, 2.0, 0.0)}
  offline = types.SimpleNamespace(num_rows=20, infos={"source": source, "is_expert": source == 0})
  out = offline_metrics(ratios, offline)
  by = {b["by"]: b for b in out["behaviour_share"]}
  s = by["infos/source"]
  assert s["labels"] == [0, 1, 2] and s["row_share"] == [0.5, 0.25, 0.25]
  np.testing.assert_allclose(s["share"][0], [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
  np.testing.assert_allclose(s["expert_share"], [1.0, 0.0, 0.0])
