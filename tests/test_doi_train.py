"""`doi train` and the trainer: shapes, files, resume, bad input, the vmapped sweep, sharding."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import chex
import envs
import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from doi_jax.cli import main as cli_main
from doi_jax.dataset import load_pair, write_dataset
from doi_jax.doi.config import DEFAULT
from doi_jax.errors import UserError
from doi_jax.synthetic import write_synthetic
from doi_jax import train

TINY = ["--num-skills", "2", "--batch-size", "16", "--outer-steps", "4", "--grad-steps", "3",
        "--classifier-steps", "10", "--expert-value-steps", "10", "--expert-policy-steps", "10",
        "--value-hidden", "8", "--policy-hidden", "8", "--disc-hidden", "8", "--classifier-hidden", "8",
        "--disdain-members", "2", "--checkpoint-every", "2", "--epsilon", "0", "1"]
TINY_CFG = dataclasses.replace(
    DEFAULT, num_skills=2, batch_size=16, outer_steps=4, grad_steps=3, classifier_steps=10,
    expert_value_steps=10, expert_policy_steps=10, value_hidden=(8,), policy_hidden=(8,),
    disc_hidden=(8,), classifier_hidden=(8,), disdain_members=2, checkpoint_every=2, epsilon=(0.0, 1.0))


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
  return write_synthetic(tmp_path_factory.mktemp("syn"), n_episodes=10, episode_length=30, seed=0)


@pytest.fixture(scope="module")
def pair(data_dir):
  return load_pair(data_dir)


@pytest.fixture(scope="module")
def trained(data_dir, tmp_path_factory):
  """An uninterrupted `doi train` through the command line."""
  run = tmp_path_factory.mktemp("runs") / "full"
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run), *TINY]) == 0
  return run


def _records(run: Path) -> list[dict]:
  out = []
  for line in (run / "metrics.jsonl").read_text().splitlines():
    r = json.loads(line)
    r.pop("time_s")
    out.append(r)
  return out


# ------------------------------------------------------------------ shapes at phase boundaries
@pytest.fixture(scope="module")
def tiny_trainer(pair):
  from doi_jax.doi.trainer import Normalizer, get_trainer, make_mesh, put_data
  off, ex = pair
  mesh = make_mesh(1)
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
  tr = get_trainer(TINY_CFG, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  with jax.default_matmul_precision(TINY_CFG.matmul_precision):  # as `fit` does
    _, _, log_eta_e = tr.precompute_jit(jax.random.PRNGKey(0), data)
  return tr, data, log_eta_e


class TestShapes(chex.TestCase):
  @pytest.fixture(autouse=True)
  def _setup(self, tiny_trainer):
    self.tr, self.data, self.log_eta_e = tiny_trainer

  @chex.variants(with_jit=True)
  def test_outer_step_shapes(self):
    tr, data, n = self.tr, self.data, self.tr.num_rows
    z, d, a = TINY_CFG.num_skills, tr.obs_dim, tr.act_dim
    st = tr.init_doi(jax.random.PRNGKey(1))

    @self.variant
    def step(st, log_eta_e):
      return tr.outer_step(st, jnp.int32(0), jnp.float32(1.0), jnp.float32(jnp.nan), log_eta_e, data,
                           jax.random.PRNGKey(2))
    new, m = step(st, self.log_eta_e)
    chex.assert_trees_all_equal_shapes_and_dtypes(new, st)
    chex.assert_shape([m["sigma_mu"], m["phi_kl"], m["eta_max"]], (z,))
    chex.assert_shape([m["phase1/loss"], m["phase2/disc_loss"], m["phase3/mu_loss"]], ())
    chex.assert_shape(self.log_eta_e, (n,))
    chex.assert_shape(tr.value_net.apply(new.value.params, data.obs[:5]), (z, 5))
    mean, _ = tr.policy_net.apply(new.policy.params, data.obs[:5], jnp.eye(z)[jnp.zeros(5, int)])
    chex.assert_shape(mean, (5, a))
    chex.assert_shape(tr.disc_net.apply(new.disc.params, data.proj[:5]), (TINY_CFG.disdain_members, 5, z))
    chex.assert_tree_all_finite((new, m))

  def test_skill_policy_starts_as_the_expert(self):
    """skill_policy_init "expert": every skill's π(a|s,z) equals π_E(a|s) before training (a fresh Adam state),
    and the first outer step trains it from there; a fresh init gives other outputs."""
    tr, data = self.tr, self.data
    z = TINY_CFG.num_skills
    es = tr.init_expert(jax.random.PRNGKey(5))
    es = es.replace(policy=es.policy.replace(params=jax.tree.map(lambda x: x + 0.1, es.policy.params)))
    st = tr.init_doi(jax.random.PRNGKey(1))
    warm = tr.policy_from_expert(st.policy, es.policy)
    chex.assert_trees_all_equal_shapes_and_dtypes(warm, st.policy)
    obs = data.obs[:7]
    e_mean, e_std = tr.policy_net.apply(es.policy.params, obs, jnp.ones((7, 1)))
    for k in range(z):
      m, s = tr.policy_net.apply(warm.params, obs, jnp.eye(z)[jnp.full(7, k)])
      np.testing.assert_allclose(np.asarray(m), np.asarray(e_mean), rtol=1e-5, atol=1e-5)
      np.testing.assert_allclose(np.asarray(s), np.asarray(e_std), rtol=1e-5, atol=1e-5)
    chex.assert_trees_all_equal(warm.opt_state, tr.tx["policy"].init(warm.params))
    m_fresh, _ = tr.policy_net.apply(st.policy.params, obs, jnp.eye(z)[jnp.zeros(7, int)])
    assert not np.allclose(np.asarray(m_fresh), np.asarray(e_mean), atol=1e-3)

  def test_zero_skill_values_start_at_the_expert_ratios(self):
    """skill_value_init "zero": V_z ≡ 0 before training, so at σ = 1 (no discriminator term) every skill's η_z is
    η_E on every row; flax's initialisation gives other ratios."""
    from doi_jax.doi.trainer import get_trainer
    tr, data, log_eta_e = self.tr, self.data, self.log_eta_e
    tz = get_trainer(dataclasses.replace(TINY_CFG, skill_value_init="zero"), tr.obs_dim, tr.act_dim,
                     tr.proj_dim, tr.num_rows, tr.mesh)
    st = tz.init_doi(jax.random.PRNGKey(1))
    np.testing.assert_array_equal(np.asarray(tz.value_net.apply(st.value.params, data.obs[:9])), 0.0)
    chex.assert_trees_all_equal(st.value.opt_state, tz.tx["value"].init(st.value.params))
    one = jnp.float32(1.0)
    expected = np.broadcast_to(np.asarray(log_eta_e), (TINY_CFG.num_skills, tr.num_rows))
    np.testing.assert_allclose(np.asarray(tz.skill_log_ratios(st, one, log_eta_e, data)), expected,
                               rtol=1e-4, atol=1e-4)
    fresh = np.asarray(tr.skill_log_ratios(tr.init_doi(jax.random.PRNGKey(1)), one, log_eta_e, data))
    assert np.abs(fresh - expected).max() > 1e-2

  def test_paper_config_starts_every_skill_at_the_expert_ratios(self):
    """The `paper` config (only its sizes made tiny) starts V_z at zero: every skill's η_z starts at η_E, the ε = 0
    optimum. With a random V_z the paper-scale ε = 0 skills stayed below π_E (experiments/results/paper_run_ve20k/)."""
    from doi_jax.doi.config import NAMED
    from doi_jax.doi.trainer import get_trainer
    tr, data, log_eta_e = self.tr, self.data, self.log_eta_e
    sizes = {f: getattr(TINY_CFG, f) for f in ("num_skills", "batch_size", "value_hidden", "policy_hidden",
                                               "disc_hidden", "classifier_hidden", "disdain_members")}
    tp = get_trainer(dataclasses.replace(NAMED["paper"], **sizes), tr.obs_dim, tr.act_dim, tr.proj_dim,
                     tr.num_rows, tr.mesh)
    got = np.asarray(tp.skill_log_ratios(tp.init_doi(jax.random.PRNGKey(1)), jnp.float32(1.0), log_eta_e, data))
    np.testing.assert_allclose(got, np.broadcast_to(np.asarray(log_eta_e), got.shape), rtol=1e-4, atol=1e-4)

  def test_bc_weight_clip_caps_only_the_policies_weights(self):
    """bc_weight_clip C: the policies' BC weighs rows by min(η, C) — the same step as feeding clipped weights — while
    the discriminator in the same Phase-2 step still sees η; 0 leaves η as it is."""
    from doi_jax.doi.trainer import get_trainer
    tr, data = self.tr, self.data
    eta = jnp.asarray([[0.1, 1.0, 5.0, 40.0]])
    np.testing.assert_array_equal(np.asarray(tr.bc_weights(eta)), np.asarray(eta))
    tc = get_trainer(dataclasses.replace(TINY_CFG, bc_weight_clip=2.0), tr.obs_dim, tr.act_dim, tr.proj_dim,
                     tr.num_rows, tr.mesh)
    np.testing.assert_allclose(np.asarray(tc.bc_weights(eta)), [[0.1, 1.0, 2.0, 2.0]], rtol=1e-6)
    st = tc.init_doi(jax.random.PRNGKey(1))
    key, t = jax.random.PRNGKey(2), jnp.int32(0)
    new, _ = tc.outer_step(st, t, jnp.float32(1.0), jnp.float32(jnp.nan), self.log_eta_e * 3.0, data, key)
    ref, _ = tr.outer_step(st, t, jnp.float32(1.0), jnp.float32(jnp.nan), self.log_eta_e * 3.0, data, key)
    chex.assert_trees_all_close(new.disc.params, ref.disc.params)   # the discriminator is trained on η
    chex.assert_trees_all_close(new.value.params, ref.value.params)
    diff = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), new.policy.params, ref.policy.params)
    assert max(jax.tree.leaves(diff)) > 1e-6                            # the policy on min(η, 2)

  def test_resampled_bc_draws_rows_in_proportion_to_the_weights(self):
    """bc_sampling "resample": rows are drawn ∝ w (a zero-weight row never), and a per-skill batch [Z, B, ·] gives
    each skill the log-likelihood of its own rows; an outer step and the pre-compute run with it under jit."""
    from doi_jax.doi import policy
    from doi_jax.doi.trainer import draw_rows, get_trainer
    tr, data = self.tr, self.data
    w = jnp.asarray([0.0, 1.0, 0.0, 3.0, 0.5])
    i = np.asarray(draw_rows(jax.random.PRNGKey(0), jnp.cumsum(w), (200000,)))
    freq = np.bincount(i, minlength=5) / i.size
    np.testing.assert_allclose(freq, np.asarray(w) / 4.5, atol=5e-3)
    assert freq[0] == freq[2] == 0.0
    z = TINY_CFG.num_skills
    st = tr.init_doi(jax.random.PRNGKey(1))
    obs = jnp.stack([data.obs[:6], data.obs[6:12]])
    act = jnp.stack([data.actions[:6], data.actions[6:12]])
    per_skill = policy.skill_log_probs(st.policy.params, tr.policy_net.apply, obs, act, z)
    for k in range(z):
      shared = policy.skill_log_probs(st.policy.params, tr.policy_net.apply, obs[k], act[k], z)
      np.testing.assert_allclose(np.asarray(per_skill[k]), np.asarray(shared[k]), rtol=1e-5, atol=1e-5)
    cfg = dataclasses.replace(TINY_CFG, bc_sampling="resample")
    rs = get_trainer(cfg, tr.obs_dim, tr.act_dim, tr.proj_dim, tr.num_rows, tr.mesh)
    es, _, log_eta_e = rs.precompute_jit(jax.random.PRNGKey(0), data)
    new, m = jax.jit(lambda s: rs.outer_step(s, jnp.int32(0), jnp.float32(1.0), jnp.float32(jnp.nan), log_eta_e,
                                             data, jax.random.PRNGKey(2)))(st)
    chex.assert_trees_all_equal_shapes_and_dtypes(new, st)
    chex.assert_tree_all_finite((es.policy.params, new, m))
    ref, _ = tr.outer_step(st, jnp.int32(0), jnp.float32(1.0), jnp.float32(jnp.nan), log_eta_e, data,
                           jax.random.PRNGKey(2))
    chex.assert_trees_all_close(new.value.params, ref.value.params)  # only the policies' batches differ
    diff = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), new.policy.params, ref.policy.params)
    assert max(jax.tree.leaves(diff)) > 1e-6
    # expert_bc_sampling "weighted": π_E as without resampling, the skills' batches still resampled
    es_w, _, _ = tr.precompute_jit(jax.random.PRNGKey(0), data)
    split = get_trainer(dataclasses.replace(cfg, expert_bc_sampling="weighted"), tr.obs_dim, tr.act_dim,
                        tr.proj_dim, tr.num_rows, tr.mesh)
    es_s, _, _ = split.precompute_jit(jax.random.PRNGKey(0), data)
    chex.assert_trees_all_close(es_s.policy.params, es_w.policy.params)
    diff = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), es.policy.params, es_w.policy.params)
    assert max(jax.tree.leaves(diff)) > 1e-6
    new_s, _ = split.outer_step(st, jnp.int32(0), jnp.float32(1.0), jnp.float32(jnp.nan), log_eta_e, data,
                                jax.random.PRNGKey(2))
    chex.assert_trees_all_close(new_s.policy.params, new.policy.params)

  def test_phase_step_without_jit(self):
    """A phase step also runs op by op (jax.disable_jit), with the same shapes."""
    tr, data = self.tr, self.data
    st = tr.init_doi(jax.random.PRNGKey(1))
    with jax.disable_jit():
      batch = tr.value_batch(data, jax.random.PRNGKey(3), lambda i: jnp.zeros((2, i.shape[0])))
      chex.assert_shape(batch["reward"], (2, TINY_CFG.batch_size))
      chex.assert_shape(batch["init_obs"], (TINY_CFG.batch_size, tr.obs_dim))
      v, m = tr.steps["value"](st.value, batch, None)
    chex.assert_trees_all_equal_shapes(v, st.value)
    chex.assert_shape(m["dual"], (2,))
    chex.assert_tree_all_finite(m)


# ------------------------------------------------------------------ the command line
# One test walks a run's life (each step a claim), so the run is built once even under xdist.
def test_doi_train_end_to_end(trained, data_dir, pair, tmp_path):
  _writes_every_file(trained)
  _load_run_gives_pure_policies(trained, pair)
  _same_command_again_resumes_and_changes_nothing(trained, data_dir)
  _run_folder_of_another_run_is_refused_untouched(trained, data_dir)
  _killed_and_resumed_run_equals_uninterrupted(trained, pair, tmp_path)


def _writes_every_file(trained):
  for name in ("config.json", "precompute.json", "metrics.jsonl", "ratios.npz"):
    assert (trained / name).is_file(), name
  assert any((trained / "tb").iterdir())
  assert sorted(p.name for p in (trained / "checkpoints").iterdir() if p.name.isdigit()) == ["2", "4"]
  recs = _records(trained)
  assert [r["outer_step"] for r in recs] == [1, 2, 3, 4]
  assert recs[0]["epsilon"] == [0.0, 1.0]
  assert np.asarray(recs[-1]["sigma_mu"]).shape == (2, 2)
  assert np.asarray(recs[-1]["phi_kl"]).shape == (2, 2)
  r = np.load(trained / "ratios.npz")
  n = json.loads((trained / "config.json").read_text())["dataset"]["num_rows"]
  assert r["eta"].shape == (2, 2, n) and r["eta_expert"].shape == (n,)
  np.testing.assert_allclose(r["eta"].mean(-1), 1.0, rtol=1e-4)
  assert np.all(r["eta"] > 0)


def _load_run_gives_pure_policies(trained, pair):
  run = train.load_run(trained)
  off, _ = pair
  assert run.num_skills == 2 and run.obs_dim == off.obs_dim and run.act_dim == off.act_dim
  assert run.env_name == off.env_name
  np.testing.assert_array_equal(run.epsilons, [0.0, 1.0])
  obs = jnp.asarray(off.observations[:7])
  act = jax.jit(run.policy_apply)(obs, 1, 0)
  chex.assert_shape(act, (7, off.act_dim))
  many = jax.vmap(lambda z: run.policy_apply(obs, 0, z, jax.random.PRNGKey(0)))(jnp.arange(2))
  chex.assert_shape(many, (2, 7, off.act_dim))
  assert np.all(np.abs(many) < 1)
  chex.assert_shape(run.expert_apply(obs), (7, off.act_dim))


@pytest.mark.parametrize("init", ["expert", "random"])
def test_skill_policies_start_from_the_expert_in_doi_train(init, data_dir, pair, tmp_path):
  """`doi train` starts every skill policy as π_E (the default: no option given) or afresh (`--skill-policy-init
  random`): with a learning rate too small to move them, the trained run's skills act as its π_E only in the first
  case."""
  run_dir = tmp_path / init
  flag = [] if init == "expert" else ["--skill-policy-init", init]
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run_dir), *TINY, "--policy-lr", "1e-9",
                   *flag]) == 0
  run = train.load_run(run_dir)
  obs = jnp.asarray(pair[0].observations[:9])
  expert = np.asarray(run.expert_apply(obs))
  gaps = [float(np.abs(np.asarray(run.policy_apply(obs, e, z)) - expert).max()) for e in range(2) for z in range(2)]
  if init == "expert":
    assert max(gaps) < 1e-4, gaps
  else:
    assert min(gaps) > 1e-3, gaps


def _same_command_again_resumes_and_changes_nothing(trained, data_dir):
  before = {p: p.stat().st_mtime_ns for p in (trained / "checkpoints").iterdir()}
  assert cli_main(["train", "--data", str(data_dir), "--out", str(trained), *TINY]) == 0
  assert {p: p.stat().st_mtime_ns for p in (trained / "checkpoints").iterdir()} == before
  assert [r["outer_step"] for r in _records(trained)] == [1, 2, 3, 4]


def test_run_recorded_before_skill_policy_init_still_resumes(trained, data_dir, tmp_path):
  """A run whose config.json predates `skill_policy_init` (it started its skills afresh) resumes under today's
  options: the field acts only before the first checkpoint. A recorded value must still match."""
  import shutil
  old = tmp_path / "old"
  shutil.copytree(trained, old)
  rec = json.loads((old / "config.json").read_text())
  del rec["config"]["skill_policy_init"]
  (old / "config.json").write_text(json.dumps(rec))
  before = {p.name: p.stat().st_mtime_ns for p in (old / "checkpoints").iterdir()}
  assert cli_main(["train", "--data", str(data_dir), "--out", str(old), *TINY]) == 0
  assert {p.name: p.stat().st_mtime_ns for p in (old / "checkpoints").iterdir()} == before
  with pytest.raises(UserError, match="another run.*skill_policy_init"):
    train.main(["--data", str(data_dir), "--out", str(trained), *TINY, "--skill-policy-init", "random"])


def test_run_recorded_before_skill_reward_resumes_as_eq19(trained, data_dir, tmp_path):
  """A config.json without `skill_reward` was trained under eq. 19 (the default then): it resumes, and loads, as
  eq19, and today's default (expert-kl) is refused for it by name."""
  import shutil
  old = tmp_path / "old"
  shutil.copytree(trained, old)
  rec = json.loads((old / "config.json").read_text())
  assert rec["config"].pop("skill_reward") == "expert-kl"
  (old / "config.json").write_text(json.dumps(rec))
  before = {p.name: p.stat().st_mtime_ns for p in (old / "checkpoints").iterdir()}
  with pytest.raises(UserError, match="another run.*skill_reward.*to resume it, pass --skill-reward eq19"):
    train.main(["--data", str(data_dir), "--out", str(old), *TINY])
  assert cli_main(["train", "--data", str(data_dir), "--out", str(old), *TINY, "--skill-reward", "eq19"]) == 0
  assert {p.name: p.stat().st_mtime_ns for p in (old / "checkpoints").iterdir()} == before
  assert train.load_run(old).config.skill_reward == "eq19"


def test_reproduce_command_of_an_old_record_names_what_it_ran_under(tmp_path):
  """`doi eval`'s reproduce command for a config.json that predates skill_reward and skill_policy_init."""
  from doi_jax import configs
  from doi_jax.evaluation.inputs import train_command
  cfg = configs.to_dict(DEFAULT)
  for k in ("skill_reward", "skill_policy_init"):
    del cfg[k]
  cmd = train_command(tmp_path / "run", {"config": cfg, "config_name": "default", "data": "data/default"})
  assert "--skill-reward eq19" in cmd and "--skill-policy-init random" in cmd
  cfg_now = configs.to_dict(DEFAULT)
  cmd = train_command(tmp_path / "run", {"config": cfg_now, "config_name": "default", "data": "data/default"})
  assert "--skill-reward" not in cmd and "--skill-policy-init" not in cmd


def test_projection_option_replaces_the_datasets_pi(data_dir, tmp_path):
  """`--projection` sets the columns the classifier and discriminator see; recorded, compared on resume, named in
  the reproduce command; bad indices are refused by name before anything is written."""
  from doi_jax.evaluation.inputs import train_command
  run = tmp_path / "proj"
  for bad, msg in (("0,9", "out of range"), ("1,1", "repeats"), ("a,b", "comma-separated")):
    with pytest.raises(UserError, match=f"--projection.*{msg}"):
      train.main(["--data", str(data_dir), "--out", str(run), *TINY, "--projection", bad])
  assert not run.exists()
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--projection", "0,2,3"]) == 0
  rec = json.loads((run / "config.json").read_text())
  assert rec["dataset"]["projection"] == [0, 2, 3] and rec["projection_option"] == [0, 2, 3]
  assert train.load_run(run).projection.tolist() == [0, 2, 3]
  assert "--projection 0,2,3" in train_command(run, rec)
  with pytest.raises(UserError, match="another run.*dataset.projection"):
    train.main(["--data", str(data_dir), "--out", str(run), *TINY])  # the file's Π is [2, 3]


def test_disc_projection_option_gives_the_discriminator_its_own_columns(data_dir, tmp_path):
  """`--disc-projection` sets what the discriminator sees while Π(s) (the classifier's) stays the file's: the
  discriminator's input layer has that many columns (a run that fed it Π(s) instead would fail on the shapes),
  recorded under dataset, compared on resume, named in the reproduce command; bad indices are refused by name
  before anything is written."""
  from doi_jax.evaluation.inputs import train_command
  run = tmp_path / "disc"
  for bad, msg in (("0,9", "out of range"), ("1,1", "repeats"), ("x", "comma-separated")):
    with pytest.raises(UserError, match=f"--disc-projection.*{msg}"):
      train.main(["--data", str(data_dir), "--out", str(run), *TINY, "--disc-projection", bad])
  assert not run.exists()
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--disc-projection", "0,1,3"]) == 0
  rec = json.loads((run / "config.json").read_text())
  assert rec["dataset"]["projection"] == [2, 3] and rec["dataset"]["disc_projection"] == [0, 1, 3]
  loaded = train.load_run(run)
  assert loaded.projection.tolist() == [2, 3]
  kernels = [x for path, x in jax.tree_util.tree_leaves_with_path(loaded.params["doi"].disc.params)
             if "kernel" in jax.tree_util.keystr(path)]
  assert kernels[0].shape[-2] == 3  # [E, members, 3, hidden] (or without the members axis): the 3 columns
  assert "--disc-projection 0,1,3" in train_command(run, rec)
  with pytest.raises(UserError, match="another run.*disc_projection.*it ran with --disc-projection 0,1,3"):
    train.main(["--data", str(data_dir), "--out", str(run), *TINY])
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--disc-projection", "0,1,3"]) == 0
  plain = tmp_path / "plain"  # a run without the option is not resumed with it either
  assert cli_main(["train", "--data", str(data_dir), "--out", str(plain), *TINY]) == 0
  with pytest.raises(UserError, match="another run.*disc_projection.*it ran without --disc-projection"):
    train.main(["--data", str(data_dir), "--out", str(plain), *TINY, "--disc-projection", "0,1,3"])
  with pytest.raises(UserError, match="--disc-projection: --variant smodice-dagger has no discriminator"):
    train.main(["--data", str(data_dir), "--out", str(tmp_path / "sd"), *TINY, "--variant", "smodice-dagger",
                "--disc-projection", "0,1,3"])


def test_disc_observations_pick_the_discriminators_columns_by_name(data_dir, tmp_path, capsys):
  """DOIConfig.disc_observations: the discriminator sees the columns the dataset's obs_names give those names (a
  name or its `_`-suffixed family), recorded as --disc-projection would be; --disc-projection wins; data naming no
  such column keep Π(s) with a note. `paper` names Solo12's twelve joint angles; `default` and `d4rl` name none."""
  import types
  from doi_jax.doi.config import NAMED
  from doi_jax.evaluation.inputs import train_command
  run = tmp_path / "named"
  capsys.readouterr()
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--disc-observations", "x", "y",
                   "nosuch"]) == 0
  err = capsys.readouterr().err
  assert "no observation is named nosuch" in err and "observation columns 0-1 (x … y)" in err
  rec = json.loads((run / "config.json").read_text())
  assert rec["dataset"]["projection"] == [2, 3] and rec["dataset"]["disc_projection"] == [0, 1]
  assert rec["config"]["disc_observations"] == ["x", "y", "nosuch"]
  assert rec["disc_projection_source"] == "disc_observations"
  cmd = train_command(run, rec)  # the names come back, not the indices they gave on this data
  assert "--disc-projection" not in cmd and "--disc-observations x y nosuch" in cmd
  with pytest.raises(UserError, match="another run.*it ran with --disc-observations x y nosuch"):
    train.main(["--data", str(data_dir), "--out", str(run), *TINY, "--disc-observations", "x"])
  over = tmp_path / "over"
  assert cli_main(["train", "--data", str(data_dir), "--out", str(over), *TINY, "--disc-observations", "x",
                   "--disc-projection", "0,1,3"]) == 0
  rec = json.loads((over / "config.json").read_text())
  assert rec["dataset"]["disc_projection"] == [0, 1, 3] and rec["disc_projection_source"] == "option"
  assert "--disc-projection 0,1,3" in train_command(over, rec)
  capsys.readouterr()
  none = tmp_path / "none"  # "v" names no column ("vx" is not "v_…")
  assert cli_main(["train", "--data", str(data_dir), "--out", str(none), *TINY, "--disc-observations", "v"]) == 0
  assert "no observation is named v" in capsys.readouterr().err
  assert "disc_projection" not in json.loads((none / "config.json").read_text())["dataset"]
  for bad in (" x", "x,y"):
    with pytest.raises(UserError, match=f"--disc-observations '{bad}'"):
      train.main(["--data", str(data_dir), "--out", str(tmp_path / "bad"), *TINY, "--disc-observations", bad])
  solo = types.SimpleNamespace(attrs={"obs_names": envs.observation_names("solo12_locomotion")}, obs_dim=48)
  assert train.named_disc_columns(solo, NAMED["paper"].disc_observations) == list(range(9, 21))
  assert NAMED["default"].disc_observations == NAMED["d4rl"].disc_observations == ()
  assert (NAMED["paper"].bc_sampling, NAMED["paper"].expert_bc_sampling) == ("resample", "weighted")


def _two_gaits(out: Path, seed: int = 0, episodes: int = 40, length: int = 25):
  """Two behaviours alike in Π(s) (the velocity, same random walk) that differ in an observed `gait_0` column (±1)
  and in the action that goes with it: which one a row belongs to, by infos/skill."""
  rng = np.random.default_rng(seed)
  cols = {k: [] for k in ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts")}
  for e in range(episodes):
    g = 1.0 if e % 2 == 0 else -1.0
    v, gv = rng.normal(0, 0.3, 2), g + 0.05 * rng.normal()
    for t in range(length):
      nv, ngv = 0.7 * v + 0.3 * rng.normal(0, 0.3, 2), g + 0.05 * rng.normal()
      cols["observations"].append(np.r_[v, gv])
      cols["next_observations"].append(np.r_[nv, ngv])
      cols["actions"].append([rng.uniform(-1, 1), 0.8 * g])
      cols["rewards"].append(0.0)
      cols["terminals"].append(False)
      cols["timeouts"].append(t == length - 1)
      v, gv = nv, ngv
  d = {k: np.asarray(x, bool if k in ("terminals", "timeouts") else np.float32) for k, x in cols.items()}
  d["infos/skill"] = np.repeat(np.arange(episodes) % 2 == 0, length).astype(np.int32)
  out.mkdir(parents=True, exist_ok=True)
  attrs = {"env": "two_gaits", "projection": [0, 1]}
  write_dataset(out / "offline.hdf5", d, {**attrs, "obs_names": ["vx", "vy", "gait_0"]})
  write_dataset(out / "expert.hdf5", {"observations": d["observations"][::3]}, attrs)
  return d["infos/skill"]


def test_a_discriminator_on_named_columns_splits_gaits_that_pi_cannot(tmp_path):
  """The reason `paper` names the joint angles (disc_observations): where the data's behaviours are alike in Π(s),
  a discriminator on Π(s) leaves every skill's ratios on both of them, and one on the column that tells them apart
  gives each skill its own (ε = 4, two skills). Fails if disc_observations stops reaching the discriminator."""
  gait = _two_gaits(tmp_path / "data")
  small = dict(num_skills=2, batch_size=64, outer_steps=10, grad_steps=20, classifier_steps=50, expert_value_steps=50,
               expert_policy_steps=10, value_hidden=(16,), policy_hidden=(8,), disc_hidden=(16,),
               classifier_hidden=(8,), disdain_members=2, checkpoint_every=100, epsilon=(4.0,))
  shares = {}
  for names in (("gait",), ()):
    r = train.fit_dataset(tmp_path / "data", tmp_path / f"run{len(names)}", "default", progress=False,
                          disc_observations=names, **small)
    eta = np.exp(np.asarray(r["log_eta"]))[0]               # [Z, N]
    shares[names] = eta[:, gait == 1].sum(1) / eta.sum(1)  # each skill's ratio mass on the gait +1 rows
  assert abs(shares[("gait",)][0] - shares[("gait",)][1]) > 0.9, shares
  assert abs(shares[()][0] - shares[()][1]) < 0.3, shares


def test_datasets_disc_projection_attribute_is_the_discriminators_default(data_dir, tmp_path):
  """A dataset whose files carry `disc_projection` (the D4RL envs' collections do) trains a discriminator on those
  columns without any option, the classifier on Π(s); recorded as --disc-projection would be; the option still
  overrides it."""
  import shutil
  data = tmp_path / "data"
  shutil.copytree(data_dir, data)
  for name in ("offline.hdf5", "expert.hdf5"):
    with h5py.File(data / name, "a") as f:
      f.attrs["disc_projection"] = np.array([0, 1, 3], np.int64)
  run = tmp_path / "run"
  assert cli_main(["train", "--data", str(data), "--out", str(run), *TINY]) == 0
  rec = json.loads((run / "config.json").read_text())
  assert rec["dataset"]["projection"] == [2, 3] and rec["dataset"]["disc_projection"] == [0, 1, 3]
  kernels = [x for path, x in jax.tree_util.tree_leaves_with_path(train.load_run(run).params["doi"].disc.params)
             if "kernel" in jax.tree_util.keystr(path)]
  assert kernels[0].shape[-2] == 3
  assert cli_main(["train", "--data", str(data), "--out", str(run), *TINY]) == 0  # resumes (done)
  over = tmp_path / "over"
  assert cli_main(["train", "--data", str(data), "--out", str(over), *TINY, "--disc-projection", "1"]) == 0
  assert json.loads((over / "config.json").read_text())["dataset"]["disc_projection"] == [1]


def test_fixed_sigma_below_the_learned_range_is_refused_under_expert_kl():
  cfg = dataclasses.replace(TINY_CFG, fixed_sigma=(1e-50, 0.5))
  with pytest.raises(UserError, match=r"--fixed-sigma 1e-50.*--skill-reward eq19"):
    cfg.validate()
  dataclasses.replace(cfg, skill_reward="eq19").validate()  # the paper's sweep allows any σ in [0, 1]
  dataclasses.replace(cfg, variant="smodice-dagger").validate()  # no discriminator term to weigh
  dataclasses.replace(TINY_CFG, fixed_sigma=(1e-4, 1.0)).validate()


def _run_folder_of_another_run_is_refused_untouched(trained, data_dir):
  cfg_before = (trained / "config.json").read_bytes()
  metrics_before = (trained / "metrics.jsonl").read_bytes()
  with pytest.raises(UserError, match="another run.*grad_steps"):
    train.main(["--data", str(data_dir), "--out", str(trained), *TINY, "--grad-steps", "5"])
  assert (trained / "config.json").read_bytes() == cfg_before
  assert (trained / "metrics.jsonl").read_bytes() == metrics_before


def _killed_and_resumed_run_equals_uninterrupted(trained, pair, tmp_path):
  off, ex = pair
  run = tmp_path / "resumed"
  out = train.fit(TINY_CFG, off, ex, run, stop_after=2, progress=False)
  assert out["stopped"] and out["outer_step"] == 2
  # A kill between writing metrics and saving a checkpoint leaves a record beyond it.
  with open(run / "metrics.jsonl", "a") as f:
    f.write(json.dumps({"outer_step": 3, "bogus": True, "time_s": 0}) + "\n")
  train.fit(TINY_CFG, off, ex, run, progress=False)
  assert _records(run) == _records(trained)
  a, b = np.load(run / "ratios.npz"), np.load(trained / "ratios.npz")
  np.testing.assert_array_equal(a["eta"], b["eta"])
  np.testing.assert_array_equal(a["eta_expert"], b["eta_expert"])


def test_smodice_dagger_variant_gives_one_eta_for_all_skills(pair, tmp_path):
  off, ex = pair
  run = tmp_path / "dagger"
  train.fit(dataclasses.replace(TINY_CFG, variant="smodice-dagger"), off, ex, run, progress=False)
  r = np.load(run / "ratios.npz")
  assert r["eta"].shape[:2] == (1, 2)
  np.testing.assert_array_equal(r["eta"][0, 0], r["eta"][0, 1])
  np.testing.assert_array_equal(r["fixed_sigma"], [1.0])
  assert all(np.all(np.asarray(rec["sigma_mu"]) == 1.0) for rec in _records(run))
  assert "phase2/disc_loss" not in _records(run)[0]


# ------------------------------------------------------------------ bad input
def test_bad_options_are_user_errors(data_dir, tmp_path, capsys):
  run = tmp_path / "bad"
  with pytest.raises(UserError, match="epsilon"):
    train.main(["--data", str(data_dir), "--out", str(run), *TINY, "--epsilon", "-1"])
  with pytest.raises(UserError, match="2 skills"):
    train.main(["--data", str(data_dir), "--out", str(run), *TINY, "--num-skills", "1"])
  with pytest.raises(UserError, match="fixed-sigma"):
    train.main(["--data", str(data_dir), "--out", str(run), *TINY, "--fixed-sigma", "1.5"])
  with pytest.raises(UserError, match="expert-reward-scale"):
    train.main(["--data", str(data_dir), "--out", str(run), *TINY, "--expert-reward-scale", "0"])
  with pytest.raises(UserError, match="--data"):
    train.main(["--out", str(run)])
  with pytest.raises(UserError, match="unknown config"):
    train.main(["--data", str(data_dir), "--out", str(run), "--config", "nope"])
  assert not run.exists()
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run), "--epsilon", "-1"]) == 2
  assert train.main(["--help"]) == 0
  assert capsys.readouterr().out.count("--fixed-sigma") >= 1


def test_dataset_violations_are_user_errors_before_any_output(data_dir, tmp_path):
  broken = tmp_path / "broken"
  broken.mkdir()
  for name in ("offline.hdf5", "expert.hdf5"):
    (broken / name).write_bytes((data_dir / name).read_bytes())
  with h5py.File(broken / "offline.hdf5", "a") as f:
    obs = f["observations"][:]
    obs[3, 0] = np.nan
    f["observations"][...] = obs
  run = tmp_path / "run"
  with pytest.raises(UserError, match="observations"):
    train.main(["--data", str(broken), "--out", str(run), *TINY])
  with pytest.raises(UserError, match="does not exist"):
    train.main(["--data", str(tmp_path / "nowhere"), "--out", str(run), *TINY])
  assert not run.exists()


def test_non_finite_loss_stops_naming_phase_and_step(pair, tmp_path):
  off, ex = pair
  run = tmp_path / "diverge"
  cfg = dataclasses.replace(TINY_CFG, disc_lr=1e30, epsilon=(1.0,))
  with pytest.raises(UserError, match=r"non-finite phase2/\w+ \(Phase 2\) at outer step 1"):
    train.fit(cfg, off, ex, run, progress=False)
  import orbax.checkpoint as ocp
  assert ocp.CheckpointManager((run / "checkpoints").resolve()).latest_step() == 0


# ------------------------------------------------------------------ the vmapped sweep
def test_epsilon_vmapped_run_equals_separate_runs(tiny_trainer):
  """One vmapped program over ε gives each ε's separate run (to float rounding).

  Compared: every metric, the final ratios log η and the policy, discriminator and μ. Not the
  value nets' raw parameters: the dual is invariant to V + c, so the output bias has a zero
  gradient and Adam turns its rounding noise into lr-sized steps (a gauge, invisible in η).
  """
  from doi_jax.doi.trainer import stack
  tr, data, log_eta_e = tiny_trainer
  st = tr.init_doi(jax.random.PRNGKey(1))

  def run(eps):
    e = jnp.asarray(eps, jnp.float32)
    fs = jnp.full(e.shape, jnp.nan)
    s, m = tr.chunk_jit(2)(stack(st, len(eps)), e, fs, log_eta_e, data, jnp.int32(0), jax.random.PRNGKey(5))
    log_eta = tr.final_log_ratios_jit(s, e, fs, log_eta_e, data)
    return (s.policy.params, s.disc.params, s.mu.params, log_eta), m
  both = run([0.0, 3.0])
  for i, eps in enumerate([0.0, 3.0]):
    one = run([eps])
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], both), jax.tree.map(lambda x: x[0], one),
                                rtol=1e-5, atol=1e-5)


# ------------------------------------------------------------------ a large D_O: per-batch rows
def _outer_once(pair, cfg, tabulate=None):
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data, stack
  off, ex = pair
  mesh = make_mesh(1)
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
  tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  if tabulate is not None:
    tr.tabulate = tabulate
  log_eta_e = jax.random.normal(jax.random.PRNGKey(7), (off.num_rows,)) * 0.5
  eps, fs = jnp.array([0.0, 1.0]), jnp.full(2, jnp.nan)
  st = stack(tr.init_doi(jax.random.PRNGKey(1)), 2)
  st, m = jax.jit(lambda s: tr.run_chunk(s, eps, fs, log_eta_e, data, jnp.int32(0), jax.random.PRNGKey(5), 2))(st)
  return tr, m, jax.jit(tr.final_log_ratios)(st, eps, fs, log_eta_e, data)


def test_per_batch_rewards_and_ratios_equal_the_tables(pair):
  """Rewards and η computed on each batch's rows (the large-D_O path) give the numbers of the
  whole-dataset tables (the small-D_O path) when the statistics rows are all of D_O."""
  tr_t, m_t, le_t = _outer_once(pair, TINY_CFG)
  tr_b, m_b, le_b = _outer_once(pair, TINY_CFG, tabulate=False)
  assert tr_t.tabulate and not tr_b.tabulate
  chex.assert_trees_all_close(m_t, m_b, rtol=1e-5, atol=1e-5)
  chex.assert_trees_all_close(le_t, le_b, rtol=1e-5, atol=1e-5)


def test_statistics_on_a_subsample_of_rows(pair):
  """ratio_rows < |D_O|: η's normaliser and φ_z come from rows drawn each outer step. Phase 1
  is unchanged (same batches) and φ_z stays near the whole-dataset value (a third of the rows)."""
  n = pair[0].num_rows
  _, m_all, _ = _outer_once(pair, TINY_CFG)
  tr_s, m_sub, le_sub = _outer_once(pair, dataclasses.replace(TINY_CFG, ratio_rows=n // 3))
  assert not tr_s.tabulate
  np.testing.assert_allclose(m_sub["phase1/loss"][:, 0], m_all["phase1/loss"][:, 0], rtol=1e-5)
  phi_all, phi_sub = np.asarray(m_all["phi_kl"][:, 0]), np.asarray(m_sub["phi_kl"][:, 0])
  assert np.all(phi_sub != phi_all), "the subsample is not used"
  np.testing.assert_allclose(phi_sub, phi_all, rtol=0.25, atol=0.02)
  chex.assert_tree_all_finite((m_sub, le_sub))


def test_subsample_run_in_two_chunks_equals_one_chunk(pair):
  """With statistics rows drawn per outer step, a run split in chunks (what resume does) draws
  the same rows and ends bit-identical to one uninterrupted chunk."""
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data, stack
  off, ex = pair
  mesh = make_mesh(1)
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
  cfg = dataclasses.replace(TINY_CFG, ratio_rows=off.num_rows // 3)
  tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  le = jnp.zeros(off.num_rows)
  eps, fs, key = jnp.array([0.0, 1.0]), jnp.full(2, jnp.nan), jax.random.PRNGKey(5)
  st0 = stack(tr.init_doi(jax.random.PRNGKey(1)), 2)
  run = lambda s, start, n: jax.jit(lambda s: tr.run_chunk(s, eps, fs, le, data, jnp.int32(start), key, n))(s)
  one, m_one = run(st0, 0, 4)
  half, m_a = run(st0, 0, 2)
  two, m_b = run(half, 2, 2)
  chex.assert_trees_all_equal(one, two)
  chex.assert_trees_all_equal(m_one["phi_kl"], jnp.concatenate([m_a["phi_kl"], m_b["phi_kl"]], axis=1))


def test_expert_reward_scale_multiplies_the_classifier_logit(tiny_trainer, pair):
  from doi_jax.doi.trainer import Trainer
  tr, data, _ = tiny_trainer
  off = pair[0]
  tr4 = Trainer(dataclasses.replace(TINY_CFG, expert_reward_scale=4.0), off.obs_dim, off.act_dim,
                len(off.projection), off.num_rows, tr.mesh)
  es = tr.init_expert(jax.random.PRNGKey(3))
  r1, r4 = tr.expert_reward(es, data), tr4.expert_reward(es, data)
  assert float(jnp.std(r1)) > 0
  np.testing.assert_allclose(r4, 4.0 * r1, rtol=1e-6, atol=1e-6)


def test_expert_kl_skill_reward_is_eq19_over_sigma(tiny_trainer, pair):
  """The trainer's rewards under `--skill-reward expert-kl` are eq. 19's divided by σ(μ_z)."""
  from doi_jax.doi.trainer import Trainer
  tr, data, log_eta_e = tiny_trainer
  off = pair[0]
  forms = {f: Trainer(dataclasses.replace(TINY_CFG, skill_reward=f), off.obs_dim, off.act_dim,
                      len(off.projection), off.num_rows, tr.mesh) for f in ("eq19", "expert-kl")}
  st = tr.init_doi(jax.random.PRNGKey(4))
  st = st.replace(mu=st.mu.replace(params=jnp.array([-1.5, 0.7])))
  rows = jnp.arange(off.num_rows)
  r = {f: t.skill_reward_rows(st, jnp.float32(jnp.nan), log_eta_e, data)(rows)[0] for f, t in forms.items()}
  sig = jax.nn.sigmoid(st.mu.params)
  np.testing.assert_allclose(r["expert-kl"], r["eq19"] / sig[:, None], rtol=1e-5, atol=1e-5)
  assert float(jnp.max(jnp.abs(r["expert-kl"] - r["eq19"]))) > 0.1
  with pytest.raises(UserError, match="--fixed-sigma 0"):
    dataclasses.replace(TINY_CFG, skill_reward="expert-kl", fixed_sigma=(0.0, 0.5)).validate()


# ------------------------------------------------------------------ sharding
SHARD_SCRIPT = textwrap.dedent("""
    import dataclasses, json, sys
    import jax, jax.numpy as jnp, numpy as np
    from doi_jax.dataset import load_pair
    from doi_jax.doi.config import DEFAULT
    from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data, stack
    assert len(jax.devices()) == 4, jax.devices()
    off, ex = load_pair(sys.argv[1])
    cfg = dataclasses.replace(DEFAULT, **json.loads(sys.argv[2]))
    out = {}
    for ndev in (1, 4):
      mesh = make_mesh(ndev)
      data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
      tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
      es, _, le = jax.jit(tr.precompute)(jax.random.PRNGKey(0), data)
      st = stack(tr.init_doi(jax.random.PRNGKey(1)), 2)
      eps, fs = jnp.array([0.0, 1.0]), jnp.full(2, jnp.nan)
      chunk = jax.jit(lambda s: tr.run_chunk(s, eps, fs, le, data, jnp.int32(0), jax.random.PRNGKey(2), 2))
      if ndev == 4:  # the batch really is split over the devices
        hlo = chunk.lower(st).compile().as_text()
        assert "all-reduce" in hlo, "no cross-device reduction: the batch is not sharded"
      st, m = chunk(st)
      out[ndev] = dict(log_eta_e=np.asarray(le), sigma=np.asarray(m["sigma_mu"]), phi=np.asarray(m["phi_kl"]),
                       log_eta=np.asarray(jax.jit(tr.final_log_ratios)(st, eps, fs, le, data)))
    for k in out[1]:
      err = float(np.max(np.abs(out[1][k] - out[4][k])))
      print(k, err)
      assert err < 1e-4, (k, err)
    print("OK")
""")


def test_four_devices_match_one_device(data_dir):
  """Same numbers on a 4-device mesh as on 1 (tolerance 1e-4 absolute on log η, φ, σ; measured ≤ 6e-7: only the
  order of floating-point reductions differs)."""
  fields = {k: getattr(TINY_CFG, k) for k in ("num_skills", "grad_steps", "classifier_steps",
                                              "expert_value_steps", "expert_policy_steps",
                                              "value_hidden", "policy_hidden", "disc_hidden",
                                              "classifier_hidden", "disdain_members")}
  fields["batch_size"] = 32
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
  res = subprocess.run([sys.executable, "-c", SHARD_SCRIPT, str(data_dir), json.dumps(fields)],
                       env=env, capture_output=True, text=True, timeout=300)
  assert res.returncode == 0, res.stdout + res.stderr
  assert "OK" in res.stdout
