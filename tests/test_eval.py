"""`doi eval` and its helpers: the successor representation, the diversity distances, the CIs, videos, and the
whole command on tiny runs trained with the real `doi train` (synthetic point mass: offline only; Solo12: the MJX
Monte Carlo path)."""

from __future__ import annotations

# MUJOCO_GL: tests/conftest.py picks a working backend (or disabled) before anything imports mujoco.
import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from doi_jax import evaluate, metrics, video
from doi_jax.cli import main as cli_main
from doi_jax.dataset import DatasetWriter
from doi_jax.errors import UserError
from doi_jax.synthetic import write_synthetic

# The smallest `doi train` that runs every phase (2 skills, 2 ε, a few steps, 8-unit nets): one compile each.
TINY_TRAIN = ["--num-skills", "2", "--batch-size", "16", "--outer-steps", "2", "--grad-steps", "2",
              "--classifier-steps", "5", "--expert-value-steps", "5", "--expert-policy-steps", "5",
              "--value-hidden", "8", "--policy-hidden", "8", "--disc-hidden", "8", "--classifier-hidden", "8",
              "--disdain-members", "2", "--checkpoint-every", "2", "--epsilon", "0", "1"]


# ------------------------------------------------------------------ successor representation
@pytest.mark.parametrize("gamma", [0.99, 0.9])
def test_sr_of_constant_features_is_the_geometric_sum(gamma):
  """ψ = Σ_t γ^t φ = (1 − γ^T)/(1 − γ)·φ for a constant φ and an episode that runs all T steps."""
  t_len, b, f = 50, 3, 7
  phi_const = np.linspace(-1.0, 2.0, f)
  phi = np.broadcast_to(phi_const, (t_len, b, f))
  psi = np.asarray(metrics.successor_representation(phi, np.zeros((t_len, b)), gamma))
  expected = (1 - gamma ** t_len) / (1 - gamma) * phi_const
  np.testing.assert_allclose(psi, np.broadcast_to(expected, (b, f)), rtol=1e-5)


def test_sr_masks_everything_after_done():
  """An episode that ends on transition k counts φ(s_0) … φ(s_k): (1 − γ^{k+1})/(1 − γ)·φ, whatever comes after."""
  gamma, t_len = 0.95, 40
  done = np.zeros((t_len, 3))
  done[9:, 0] = 1.0     # ends at k = 9 and stays done (a frozen episode)
  done[24, 1] = 1.0     # ends at k = 24; later steps are not done but must still be masked
  phi = np.ones((t_len, 3, 2))
  phi[30:, 1] = 1e6     # garbage after the end must not leak in
  psi = np.asarray(metrics.successor_representation(phi, done, gamma))
  geo = lambda n: (1 - gamma ** n) / (1 - gamma)
  np.testing.assert_allclose(psi[:, 0], [geo(10), geo(25), geo(t_len)], rtol=1e-5)
  alive = np.asarray(metrics.alive_mask(done))
  assert alive[:10, 0].all() and not alive[10:, 0].any()
  assert alive[:25, 1].all() and not alive[25:, 1].any()
  np.testing.assert_allclose(np.asarray(metrics.masked_time_mean(phi[..., 0], alive))[:2], [1.0, 1.0])


def test_sr_is_jittable():
  import jax
  f = jax.jit(lambda p, d: metrics.successor_representation(p, d, 0.99))
  out = f(jnp.ones((5, 2, 3)), jnp.zeros((5, 2)))
  np.testing.assert_allclose(np.asarray(out), (1 - 0.99 ** 5) / 0.01, rtol=1e-5)


# ------------------------------------------------------------------ distances and statistics
def test_mean_pairwise_l2_on_a_3_4_5_triangle():
  psi = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 4.0]])  # pair distances 5, 3, 4
  assert metrics.mean_pairwise_l2(psi) == pytest.approx(4.0)
  assert metrics.mean_pairwise_l2(psi[:1]) == 0.0


def test_mean_pairwise_l1_by_hand_and_chunked():
  eta = np.array([[1.0, 1.0, 1.0, 1.0],
                  [0.0, 2.0, 0.0, 2.0],
                  [1.0, 1.0, 3.0, 3.0]])
  # E|η0 − η1| = 1, E|η0 − η2| = 1, E|η1 − η2| = (1 + 1 + 3 + 1)/4 = 1.5
  assert metrics.mean_pairwise_l1(eta) == pytest.approx(3.5 / 3)
  assert metrics.mean_pairwise_l1(eta, chunk=3) == pytest.approx(3.5 / 3)
  per_eps = metrics.pairwise_l1_per_epsilon(np.stack([eta, np.ones_like(eta)]))
  np.testing.assert_allclose(per_eps, [3.5 / 3, 0.0])
  with pytest.raises(ValueError):
    metrics.mean_pairwise_l1(eta[0])


def test_confidence_intervals():
  m = metrics.mean_ci95(np.full(10, 3.0))
  assert m["mean"] == 3.0 and m["ci95"] == [3.0, 3.0] and m["n"] == 10
  x = np.random.default_rng(0).normal(size=400)
  m = metrics.mean_ci95(x)
  assert m["ci95"][0] < x.mean() < m["ci95"][1] and m["ci95"][1] - m["ci95"][0] == pytest.approx(0.2, abs=0.03)
  for k in (0, 3, 10):
    r = metrics.rate_ci95(np.arange(10) < k)
    assert 0.0 <= r["ci95"][0] <= r["mean"] <= r["ci95"][1] <= 1.0 and r["mean"] == k / 10
  b = metrics.bootstrap_ci95(metrics.mean_pairwise_l2, np.random.default_rng(1).normal(size=(3, 20, 4)), 50)
  assert b["ci95"][0] <= b["value"] <= b["ci95"][1] and b["n"] == 20


def test_wilson_interval_matches_its_closed_form():
  """rate_ci95 (scipy's Wilson score interval) against the formula, including the all-or-nothing ends."""
  z = 1.959963984540054
  for n in (1, 2, 7, 64):
    for k in range(n + 1):
      p = k / n
      centre, half = (p + z * z / (2 * n)) / (1 + z * z / n), z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (
          1 + z * z / n)
      r = metrics.rate_ci95(k, n)
      assert r["mean"] == p and r["n"] == n
      np.testing.assert_allclose(r["ci95"], [max(0.0, centre - half), min(1.0, centre + half)], rtol=0, atol=1e-12)
  assert metrics.rate_ci95(0, 5)["ci95"][0] == 0.0 and metrics.rate_ci95(5, 5)["ci95"][1] == 1.0
  with pytest.raises(ValueError, match="0/1 samples"):
    metrics.rate_ci95(np.array([0.5, 1.0]))


def test_episode_returns_and_seed_aggregation():
  rewards = np.array([1.0, 1.0, 2.0, 5.0, 0.5, 0.5])
  starts = np.array([True, False, True, True, False, False])
  np.testing.assert_allclose(metrics.episode_returns(rewards, starts), [2.0, 2.0, 6.0])
  agg = metrics.aggregate_seeds([[1.0, 2.0], [3.0, 2.0]])
  assert agg["mean"] == [2.0, 2.0] and agg["std"][1] == 0.0 and agg["n"] == 2


def test_obstacle_summary_and_table(tmp_path):
  """Success rates per policy from the rollout's per-episode flags; robust skills; the table figure."""
  e_count, z_count, b = 2, 2, 4
  succ = np.zeros((e_count * z_count + 1, b))
  succ[1] = 1.0          # ε index 0, skill 1 always passes
  succ[3, :2] = 1.0      # ε index 1, skill 1 passes half the time
  s = evaluate.summarise_obstacle({"success": succ}, e_count, z_count, 0.5)
  assert s["expert"]["mean"] == 0.0 and s["robust"] == [[0, 1], [1, 1]]
  summary = {"obstacle": {"results": {"0.6": s}}, "num_skills": z_count,
             "sweep": {"labels": ["ε=0", "ε=1"]}}
  header, rows = evaluate.obstacle_rows(summary)
  assert header == ["policy", "box 0.6 m"] and len(rows) == 1 + e_count * z_count
  from doi_jax import figures
  assert figures.table(tmp_path / "t.png", header, rows, "obstacle").stat().st_size > 0
  summary["obstacle"].update(height=0.1, widths=[0.6])
  assert evaluate.obstacle_rows(summary)[0] == ["policy", "box 0.6 m wide"]


def test_episodes_too_short_to_reach_the_box_are_noted():
  """An obstacle test whose episodes end before the box can be reached at the commanded speed says so."""
  from doi_jax.evaluation.run import note_short_episodes
  settings = {"fixed_command": [1.0, 0.0, 0.0]}
  env = evaluate.make_env("solo12_locomotion", settings, 0)
  short, full = {"notes": []}, {"notes": []}
  note_short_episodes(short, env, 20, settings, 0.02)
  note_short_episodes(full, env, 250, settings, 0.02)
  assert full["notes"] == []
  assert len(short["notes"]) == 1
  assert "far edge at 1.2 m" in short["notes"][0] and "--episode-length" in short["notes"][0]


def test_obstacle_boxes_are_low_and_of_each_width():
  """The obstacle test's boxes: `--obstacle-height` high (0.05 m, a step: at 0.1 m × 0.6 m nothing in the paper
  data passes), each of `--obstacle-widths` wide (0.3 and 0.6 m), built into the obstacle env as asked (the env's
  own default the same box); bad sizes are refused by name."""
  cfg = evaluate.parse(["--run", "r"])
  assert cfg.obstacle_height == 0.05 and cfg.obstacle_widths == (0.3, 0.6)
  env = evaluate.make_env("solo12_obstacle", {}, 0, obstacle_height=cfg.obstacle_height, obstacle_width=0.6)
  assert (env.config.obstacle_height, env.config.obstacle_width) == (0.05, 0.6)
  box = env.mj_model.geom("obstacle")
  np.testing.assert_allclose(box.size, [env.config.obstacle_depth / 2, 0.3, 0.025])
  assert evaluate.make_env("solo12_obstacle", {}, 0).config.obstacle_height == cfg.obstacle_height
  for bad, match in ((["--obstacle-height", "0"], "--obstacle-height must be a finite number > 0"),
                     (["--obstacle-height", "inf"], "--obstacle-height must be a finite number > 0 m, got inf"),
                     (["--obstacle-widths", "0.6", "-0.3"], "--obstacle-widths must all be finite .* got -0.3"),
                     (["--obstacle-widths"], "at least one width .*--no-obstacle"),
                     (["--obstacle-widths", "0.3", "0.3"], "each width once"),
                     (["--obstacle-episodes", "-1"], "--obstacle-episodes must be ≥ 0")):
    with pytest.raises(UserError, match=match):
      evaluate.parse(["--run", "r", *bad])


# ------------------------------------------------------------------ videos
@pytest.mark.parametrize("ext", ["mp4", "gif"])
def test_video_decodes_to_the_right_number_of_frames(tmp_path, ext):
  frames = (np.random.default_rng(0).random((7, 60, 80, 3)) * 255).astype(np.uint8)
  strip = video.tile([video.label(frames, "ε=1 skill 0"), frames])
  assert strip.shape == (7, 60, 164, 3)
  path = video.write_video(tmp_path / f"v.{ext}", strip)
  assert video.count_frames(path) == 7
  assert [p.name for p in tmp_path.iterdir()] == [f"v.{ext}"]  # no temporary left behind


# ------------------------------------------------------------------ `doi eval` on real runs
@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory):
  """A real `doi train` run on the synthetic point mass (no simulator), plus a copy as a second seed."""
  root = tmp_path_factory.mktemp("eval_syn")
  data = write_synthetic(root / "data", n_episodes=10, episode_length=20, seed=0)
  run = root / "run"
  assert cli_main(["train", "--data", str(data), "--out", str(run), *TINY_TRAIN]) == 0
  shutil.copytree(run, root / "run-seed1")
  return run


def test_eval_without_simulator_writes_offline_metrics_and_figures(synthetic_run):
  assert cli_main(["eval", "--run", str(synthetic_run), "--seeds", "2"]) == 0
  ev = json.loads((synthetic_run / "eval.json").read_text())  # strict JSON (no NaN)
  assert ev["online"] is None and ev["obstacle"] is None and ev["videos"] == []
  assert ev["env"] == "point_mass_synthetic"
  assert len(ev["offline"]["l1_pairwise"]) == 2 and all(v >= 0 for v in ev["offline"]["l1_pairwise"])
  assert [b["by"] for b in ev["offline"]["behaviour_share"]] == ["infos/skill", "infos/is_expert"]
  is_exp = ev["offline"]["behaviour_share"][1]
  np.testing.assert_allclose(sum(is_exp["expert_share"]), 1.0, rtol=1e-4)  # η_E has mean 1 over D_O
  np.testing.assert_allclose(is_exp["row_share"], [0.9, 0.1])  # 1 of the 10 episodes is the expert's
  c = ev["offline"]["expert_pi_ceiling"]  # the synthetic expert drives to its own velocity: above its row share
  assert c["k"] == evaluate.PI_CEILING_K and 0.1 < c["share"] <= 1.0
  np.testing.assert_allclose(c["expert_rows_eta_share"], is_exp["expert_share"][1], rtol=1e-6)
  ratios = np.load(synthetic_run / "ratios.npz")
  w = ratios["eta"][1, 0]
  assert ev["offline"]["ess_share"][1][0] == pytest.approx(w.sum() ** 2 / (w * w).sum() / w.size, rel=1e-6)
  assert 0 < ev["offline"]["eta_expert_ess_share"] <= 1
  pre = json.loads((synthetic_run / "precompute.json").read_text())
  assert ev["precompute"]["expert_reward/kappa"] == pre["expert_reward/kappa"]["last"] == 1.0
  assert ev["precompute"]["expert_ratio/ess_share"] == pytest.approx(ev["offline"]["eta_expert_ess_share"], rel=1e-4)
  assert ev["seeds"]["aggregate"]["l1_pairwise"]["n"] == 2
  for key in ("fig2a", "fig2b", "fig4a", "fig4b"):
    assert (synthetic_run / "figures" / ev["figures"][key]).stat().st_size > 1000
  report = (synthetic_run / "report.md").read_text()
  assert "a perfect state classifier on Π(s) would put" in report
  assert "Pre-compute: R_E = κ · logit with κ = 1;" in report and "Effective sample size (Σw)²/Σw²" in report
  assert "No simulation" in report and "doi train --data" in report and "doi eval --run" in report
  for f in ev["figures"].values():
    assert f"figures/{f}" in report

  # Interrupted once its new figures are drawn, an evaluation leaves the earlier one whole: the figures that
  # eval.json and report.md name, not new ones beside them; the run resumes (is redone) by the same command.
  from doi_jax.evaluation import command
  before = {p.relative_to(synthetic_run): p.read_bytes() for p in synthetic_run.rglob("*")
            if p.is_file() and p.parts[-2] in ("figures", synthetic_run.name) and p.suffix in (".png", ".json", ".md")}

  def draw_then_interrupt(*a, **k):
    command_make_figures(*a, **k)
    raise KeyboardInterrupt
  command_make_figures = command.make_figures
  with pytest.MonkeyPatch.context() as mp:
    mp.setattr(command, "make_figures", draw_then_interrupt)
    assert cli_main(["eval", "--run", str(synthetic_run), "--bootstrap", "50"]) == 130
  after = {p.relative_to(synthetic_run): p.read_bytes() for p in synthetic_run.rglob("*")
           if p.is_file() and p.parts[-2] in ("figures", synthetic_run.name) and p.suffix in (".png", ".json", ".md")}
  assert after == before


def test_eval_refuses_other_data_of_the_same_size(synthetic_run, tmp_path, capsys):
  """Other data with as many rows as the run's (another seed of the synthetic set) would give wrong η shares:
  refused by the fingerprint `doi train` recorded, before anything is written."""
  other = write_synthetic(tmp_path / "other", n_episodes=10, episode_length=20, seed=1)
  out = tmp_path / "ev"
  capsys.readouterr()
  assert cli_main(["eval", "--run", str(synthetic_run), "--data", str(other), "--out", str(out)]) == 2
  err = capsys.readouterr().err
  assert "is not the dataset this run was trained on (fingerprint" in err and "as many rows, but other" in err, err
  assert not out.exists()

  # With the run's own data it evaluates; the videos an earlier evaluation left in --out show other rollouts than
  # the new eval.json (here: none, no simulator) and go, while the folder's other files stay.
  (out / "videos").mkdir(parents=True)
  (out / "videos" / "expert.mp4").write_bytes(b"old")
  (out / "mine.txt").write_text("keep")
  assert cli_main(["eval", "--run", str(synthetic_run), "--out", str(out), "--bootstrap", "20"]) == 0
  assert not (out / "videos").exists() and (out / "mine.txt").read_text() == "keep"
  assert json.loads((out / "eval.json").read_text())["videos"] == []


def test_doi_eval_chooses_the_opengl_backend_before_mujoco_is_imported(synthetic_run, tmp_path):
  """MuJoCo reads MUJOCO_GL once, at import: `doi eval` from a shell without it must choose one before anything
  (the command line's own imports included) imports mujoco, or videos fail for want of a display."""
  probe = (
      "import sys\n"
      "from doi_jax.evaluation import command\n"
      "choose = command._set_gl_backend\n"
      "def checked():\n"
      "  assert 'mujoco' not in sys.modules, 'mujoco was imported before MUJOCO_GL was chosen'\n"
      "  choose()\n"
      "command._set_gl_backend = checked\n"
      "from doi_jax.cli import main\n"
      f"sys.exit(main(['eval', '--run', {str(synthetic_run)!r}, '--out', {str(tmp_path / 'ev')!r}, "
      "'--bootstrap', '20']))\n")
  env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
  r = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=600)
  assert r.returncode == 0, r.stderr[-3000:]
  assert (tmp_path / "ev" / "eval.json").is_file()


def test_eval_bad_input_is_a_user_error(tmp_path, capsys):
  """Every refusal names the file or option. (A hand-made run folder: the checks come before any training output
  is read, and a separate fixture keeps this test off the training's CPU budget under pytest-xdist.)"""
  run = tmp_path / "run"
  run.mkdir()
  (run / "config.json").write_text(json.dumps({"config": {"fixed_sigma": []}, "dataset": {"env": None}}))
  with pytest.raises(UserError, match="does not exist"):
    evaluate.main(["--run", str(tmp_path / "nope")])
  with pytest.raises(UserError, match="ratios.npz"):
    evaluate.main(["--run", str(run)])
  assert cli_main(["eval", "--run", str(run)]) == 2
  assert "ratios.npz" in capsys.readouterr().err
  np.savez(run / "ratios.npz", epsilon=np.array([0.0, 1.0]), eta=np.ones((2, 2, 5)), eta_expert=np.ones(4))
  with pytest.raises(UserError, match="shapes disagree"):
    evaluate.main(["--run", str(run)])
  np.savez(run / "ratios.npz", epsilon=np.array([0.0, 1.0]), eta=np.ones((2, 2, 5)), eta_expert=np.ones(5),
           fixed_sigma=np.full(2, np.nan))
  with pytest.raises(UserError, match="--video-epsilons: 3 is not in this run's sweep"):  # before any simulation
    evaluate.main(["--run", str(run), "--video-epsilons", "3"])
  with pytest.raises(UserError, match="no run folder for seed 1"):
    evaluate.main(["--run", str(run), "--seeds", "3"])
  with pytest.raises(UserError, match="offline.hdf5"):
    evaluate.main(["--run", str(run), "--data", str(tmp_path)])
  with pytest.raises(UserError, match="--run is required"):
    evaluate.main([])
  with pytest.raises(UserError, match="not a fixed σ"):
    evaluate.main(["--run", str(run), "--fixed-sigma-run", str(run)])
  with pytest.raises(UserError, match="--video-format"):
    evaluate.main(["--run", str(run), "--video-format", "avi"])
  with pytest.raises(UserError, match="--camera must be track or fixed"):
    evaluate.main(["--run", str(run), "--camera", "side"])
  with pytest.raises(UserError, match="--video-epsilons 'foo': expected max, all or comma-separated numbers"):
    evaluate.main(["--run", str(run), "--video-epsilons", "foo"])
  for opt, value, message in [("--bootstrap", "-1", "--bootstrap must be at least 1"),
                              ("--gamma", "1.5", "--gamma must lie in (0, 1)"),
                              ("--robust-threshold", "2", "--robust-threshold must lie in [0, 1]"),
                              ("--video-steps", "0", "--video-steps must be at least 1"),
                              ("--render-height", "0", "--render-height must be 16–4096 px"),
                              ("--episode-length", "-5", "--episode-length must be ≥ 0")]:
    with pytest.raises(UserError, match=re.escape(message)):
      evaluate.main(["--run", str(run), opt, value])
  # Another command's folder is named as what it is, with the command that takes it.
  dads = tmp_path / "dads"
  dads.mkdir()
  (dads / "config.json").write_text(json.dumps({"command": "doi dads train", "config": {"alpha": 0.1}}))
  (dads / "done.json").write_text("{}")
  data = tmp_path / "data"
  data.mkdir()
  (data / "collect.json").write_text("{}")
  from doi_jax.train import load_run
  for folder, message in [(dads, "but a `doi dads train` run: evaluate it with `doi dads eval --run"),
                          (data, "but a data folder (of `doi collect`): pass it as --data")]:
    with pytest.raises(UserError, match=re.escape(message)):
      evaluate.main(["--run", str(folder)])
    with pytest.raises(UserError, match=re.escape(message)):
      load_run(folder)
  # A seed run of another sweep (aggregated entry by entry) is refused before any rollout.
  other = tmp_path / "other"
  shutil.copytree(run, other)
  np.savez(other / "ratios.npz", epsilon=np.array([0.0, 1.0, 2.0, 4.0]), eta=np.ones((4, 2, 5)),
           eta_expert=np.ones(5), fixed_sigma=np.full(4, np.nan))
  with pytest.raises(UserError, match=re.escape(f"--seeds {other}: another sweep (KL bound ε [0.0, 1.0, 2.0, 4.0], 2 skills)")):
    evaluate.main(["--run", str(run), "--seeds", str(other)])


def test_eval_options_read_naturally_and_help_lists_each_with_its_default(capsys):
  """--video/--no-video and --obstacle/--no-obstacle (the README's --no-video keeps working); --help names every
  option and its default."""
  cfg = evaluate.parse(["--run", "r"])
  assert cfg.video and cfg.obstacle
  cfg = evaluate.parse(["--run", "r", "--no-video", "--no-obstacle"])
  assert not cfg.video and not cfg.obstacle
  assert evaluate.parse(["--run", "r", "--no-video", "--video"]).video
  assert evaluate.main(["--help"]) == 0
  out = capsys.readouterr().out
  fields = dataclasses.fields(evaluate.EvalConfig)
  for f in fields:
    assert f"--{f.name.replace('_', '-')}" in out, f.name
  assert "--video, --no-video" in out and "--obstacle, --no-obstacle" in out and "--no-no-" not in out
  assert out.count("(default:") == len(fields) - 1 and "--run RUN" in out and "(required)" in out  # --run: none
  # Each help text is one paragraph, wrapped to the terminal: the docstring's source line breaks are gone (before,
  # "a box 0.3 m high,\n  taller than ..." showed "taller" alone on a line).
  import re
  flat = re.sub(r"[\s│]+", " ", out)
  assert "passes a box 0.3 m high, taller than Solo12's 0.25 m base" in flat, flat[:3000]
  assert not re.search(r"│ +taller +│", out)


def test_help_paragraphs_join_wrapped_lines_and_keep_lists():
  from doi_jax.configs import _paragraphs
  text = "A b\n  c (d)\n  - e\n  - f g\n    h\n\n  New heavy-\n  tailed.\n  1. one"
  assert _paragraphs(text) == "A b c (d)\n- e\n- f g h\n\nNew heavy-tailed.\n1. one"
  assert _paragraphs("one line") == "one line"


def _write_tiny_solo12_data(d: Path, n_ep: int = 6, t_len: int = 10) -> Path:
  """A hand-made Solo12-shaped dataset (48-D observations, 12-D actions, env attr solo12_locomotion).

  Random rows suffice: the test checks the evaluation pipeline in MJX, not what the policies learned.
  """
  d.mkdir(parents=True, exist_ok=True)
  rng = np.random.default_rng(0)
  n = n_ep * t_len
  obs = rng.normal(size=(n + 1, 48)).astype(np.float32)
  timeouts = np.zeros(n, bool)
  timeouts[t_len - 1::t_len] = True
  attrs = {"env": "solo12_locomotion", "projection": [0, 1, 5], "command": json.dumps([1.0, 0.0, 0.0]),
           "episode_length": t_len}
  with DatasetWriter(d / "offline.hdf5", attrs) as w:
    w.append({"observations": obs[:-1], "actions": rng.uniform(-1, 1, (n, 12)).astype(np.float32),
              "next_observations": obs[1:], "terminals": np.zeros(n, bool), "timeouts": timeouts,
              "rewards": rng.random(n).astype(np.float32),
              "infos/is_expert": np.repeat(np.arange(n_ep) < 2, t_len)})
  with DatasetWriter(d / "expert.hdf5", attrs) as w:
    w.append({"observations": rng.normal(size=(20, 48)).astype(np.float32)})
  return d


@pytest.mark.slow
@pytest.mark.render  # asserts the videos: skipped without an OpenGL backend
def test_eval_solo12_runs_the_mjx_rollout_and_writes_everything(tmp_path):
  """The online path end to end: real `doi train` on a tiny Solo12 dataset, then the jitted MJX Monte Carlo over
  ε × skills × episodes (+ the SMODICE expert), figures 2–4, per-skill videos and the tiled strip."""
  data = _write_tiny_solo12_data(tmp_path / "data")
  run = tmp_path / "run"
  assert cli_main(["train", "--data", str(data), "--out", str(run), *TINY_TRAIN]) == 0
  steps = 6
  assert cli_main(["eval", "--run", str(run), "--episodes", "2", "--episode-length", str(steps), "--no-obstacle",
                   "--video-steps", "4", "--render-height", "64", "--render-width", "96"]) == 0
  ev = json.loads((run / "eval.json").read_text())
  on = ev["online"]
  assert ev["env"] == "solo12_locomotion" and ev["episode_length"] == steps and on["episodes"] == 2
  # Same command, episode length and domain randomisation as the data (the CLI's --episode-length wins).
  assert ev["env_settings"] == {"fixed_command": [1.0, 0.0, 0.0], "episode_length": 10, "randomize": True}
  assert len(on["skills"]) == 2 and len(on["skills"][0]) == 2
  for row in on["skills"]:
    for s in row:
      assert s["return"]["n"] == 2 and s["return"]["ci95"][0] <= s["return"]["mean"] <= s["return"]["ci95"][1]
      assert 1 <= s["episode_length"]["mean"] <= steps and len(s["psi"]) == 7
      assert 0.0 <= s["fall_rate"]["mean"] <= 1.0 and s["base_height"]["mean"] > 0.0
      assert s["return_pct_expert"] is not None and s["return_pct_data_expert"] is not None
  assert on["data_expert_return"]["n"] == 2
  assert len(on["sr_distance"]) == 2 and all(x["value"] >= 0 for x in on["sr_distance"])
  for key in ("fig2a", "fig2b", "fig3a", "fig3b", "fig4a", "fig4b"):
    assert (run / "figures" / ev["figures"][key]).is_file()
  assert sorted(ev["videos"]) == ["eps1_all_skills.mp4", "eps1_skill0.mp4", "eps1_skill1.mp4", "expert.mp4"]
  for v in ev["videos"]:
    assert video.count_frames(run / "videos" / v) == 4
  report = (run / "report.md").read_text()
  assert "Monte Carlo in MJX" in report and "videos/eps1_all_skills.mp4" in report
  # a still camera over the strip: the same clips, one view for the expert and the skills
  assert cli_main(["eval", "--run", str(run), "--episodes", "2", "--episode-length", str(steps), "--no-obstacle",
                   "--video-steps", "4", "--render-height", "64", "--render-width", "96", "--camera", "fixed",
                   "--out", str(tmp_path / "fixed")]) == 0
  fixed = json.loads((tmp_path / "fixed" / "eval.json").read_text())
  assert sorted(fixed["videos"]) == sorted(ev["videos"]) and fixed["eval_config"]["camera"] == "fixed"
  assert video.count_frames(tmp_path / "fixed" / "videos" / "eps1_all_skills.mp4") == 4


def test_a_mujoco_gl_that_does_not_render_is_replaced_by_one_that_does():
  """MUJOCO_GL=bogus (or glfw without a display): the chooser falls back to what renders here and says so, instead
  of turning rendering off and telling the user to install a library they have."""
  from doi_jax import video
  works = video.choose_gl_backend(("osmesa", "egl"))
  probe = "from doi_jax import video; print('CHOSE', video.set_gl_backend(lambda m: print('LOG', m)))"
  env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
  r = subprocess.run([sys.executable, "-c", probe], env={**env, "MUJOCO_GL": "bogus", "JAX_PLATFORMS": "cpu"},
                     capture_output=True, text=True, timeout=600)
  assert r.returncode == 0, r.stderr[-2000:]
  assert f"CHOSE {works}" in r.stdout, r.stdout
  if works != "disabled":
    assert "MUJOCO_GL=bogus does not render here" in r.stdout and f"using MUJOCO_GL={works}, which does" in r.stdout
  else:
    assert video.GL_HINT in r.stdout
