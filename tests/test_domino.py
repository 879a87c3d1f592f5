"""DOMINO trainer: GAE, the repulsive intrinsic reward, the Lagrange constraint, one short
training run on the fake env (fast CPU stand-in for Solo12 with the same interface)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from doi_jax.domino import diversity, ppo, trainer
from doi_jax.domino.config import NAMED


def test_gae_matches_hand_computation_with_termination_and_truncation():
  # One env, 4 steps: a termination at t=1 (no bootstrap), a time-out at t=2 (bootstraps from its
  # own final state s'_2, not from the reset state s_3), nothing at t=3 (bootstraps from s'_3).
  g, lam = 0.9, 0.5
  r = np.array([1.0, 2.0, 3.0, 4.0])
  v = np.array([0.5, 1.0, 1.5, 2.0])
  v_next = np.array([1.0, 7.0, 3.0, 2.5])        # V(s'_t); 7.0 at the terminal must be ignored
  done = np.array([0.0, 1.0, 1.0, 0.0])
  trunc = np.array([0.0, 0.0, 1.0, 0.0])
  d0 = 1.0 + g * 1.0 - 0.5          # 1.4
  d1 = 2.0 + 0.0 - 1.0              # 1.0   (terminal)
  d2 = 3.0 + g * 3.0 - 1.5          # 4.2   (time-out: bootstrap V(s'_2) = 3)
  d3 = 4.0 + g * 2.5 - 2.0          # 4.25
  a3 = d3
  a2 = d2                           # episode ended at t=2: no credit from t=3
  a1 = d1
  a0 = d0 + g * lam * a1            # 1.4 + 0.45
  expected = np.array([a0, a1, a2, a3])
  col = lambda x: jnp.asarray(x, jnp.float32)[:, None]
  adv, ret = ppo.gae(col(r), col(v), col(v_next), col(done), col(trunc), g, lam)
  np.testing.assert_allclose(adv[:, 0], expected, rtol=1e-6)
  np.testing.assert_allclose(ret[:, 0], expected + v, rtol=1e-6)


def test_intrinsic_reward_points_away_from_the_nearest_skill():
  psi = jnp.array([[0.0, 0.0], [1.0, 0.0], [5.0, 5.0]])
  j, dist = diversity.nearest_other(psi)
  assert j.tolist() == [1, 0, 1]
  np.testing.assert_allclose(dist[:2], [1.0, 1.0])
  skill = jnp.array([1, 1, 1, 0])
  phi = jnp.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 3.0], [1.0, 0.0]])
  r = diversity.intrinsic_reward(psi, phi, skill)
  # Skill 1 is rewarded for features that move it away from skill 0 (+x), penalised towards it,
  # indifferent orthogonally; skill 0 is pushed away from skill 1 (−x).
  np.testing.assert_allclose(r, [1.0, -1.0, 0.0, -1.0], atol=1e-5)


def test_successor_features_are_a_per_skill_ema():
  sf = diversity.init_sf(2, 3)
  skill = jnp.array([0, 1, 0, 1])
  phi = jnp.broadcast_to(jnp.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0], [0, 1.0, 0]]), (5, 4, 3))
  sf1 = diversity.update_sf(sf, phi, skill, 0.99)
  hat = diversity.standardize_features(sf1, phi)
  np.testing.assert_allclose(sf1.psi, [np.asarray(hat[0, 0]), np.asarray(hat[0, 1])], atol=1e-5)
  sf2 = diversity.update_sf(sf1, phi, skill, 0.99)
  assert int(sf2.count) == 2
  assert float(jnp.linalg.norm(sf2.psi[0] - sf2.psi[1])) > 0.5


@pytest.mark.parametrize("v0", [1.0, -1.0])
def test_lagrange_raises_sigma_when_violated_and_lowers_it_otherwise(v0):
  alpha = 0.9
  # Skill 1 far below α·v̄_0 (violated), skill 2 at v̄_0 (satisfied); also with negative returns.
  returns = jnp.array([v0, v0 - 2.0, v0])
  st = diversity.init_lagrange(3, lr=1e-2)
  s0 = diversity.extrinsic_weight(st)
  for _ in range(5):
    st = diversity.update_lagrange(st, returns, alpha, 0.9, 1e-2, clip=5.0)
  s1 = diversity.extrinsic_weight(st)
  assert float(s1[0]) == 1.0          # the target skill is extrinsic only
  assert float(s1[1]) > float(s0[1])
  assert float(s1[2]) < float(s0[2])


def test_lagrange_logits_stay_clipped():
  st = diversity.init_lagrange(2, lr=1.0)
  for _ in range(20):
    st = diversity.update_lagrange(st, jnp.array([1.0, -5.0]), 0.9, 0.9, 1.0, clip=2.0)
  assert float(st.logits[1]) == pytest.approx(2.0)


@pytest.fixture(scope="module")
def short_training(tmp_path_factory):
  cfg = NAMED["smoke"].domino
  env = trainer.make_env("fake", (1.0, 0.0, 0.0), 20)
  out = tmp_path_factory.mktemp("domino")
  tr = trainer.train(env, cfg, out, progress=False)
  return cfg, tr, out


def test_training_logs_every_skill_and_saves_all_checkpoints(short_training):
  import json
  cfg, tr, out = short_training
  recs = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
  assert recs[-1]["iteration"] == cfg.num_iterations
  for key in ("reward_ext", "tracking_error", "base_height", "sigma_lambda", "sf_nearest_distance"):
    assert len(recs[-1][key]) == cfg.num_skills and all(np.isfinite(recs[-1][key]))
  assert recs[-1]["steps_per_s"] > 0
  assert (out / "done.json").exists() and any((out / "tb").iterdir())
  pols = trainer.load_policies(tr, out, cfg.checkpoint_iters)
  assert len(pols) == len(cfg.checkpoint_iters)
  # Training changed the policy between the first and the last checkpoint.
  first, last = jax.tree.leaves(pols[0]["actor"]), jax.tree.leaves(pols[-1]["actor"])
  assert any(not np.allclose(a, b) for a, b in zip(first, last))


def test_policy_actions_lie_in_the_unit_box(short_training):
  cfg, tr, out = short_training
  pol = trainer.load_policies(tr, out, [cfg.checkpoint_iters[-1]])[0]
  obs = 10.0 * jax.random.normal(jax.random.PRNGKey(0), (64, 48))
  skill = jnp.arange(64) % cfg.num_skills
  a = tr.policy.act(pol["actor"], pol["normalizer"], obs, skill, jax.random.PRNGKey(1))
  a_det = tr.policy.act(pol["actor"], pol["normalizer"], obs, skill)
  assert a.shape == (64, 12) and float(jnp.max(jnp.abs(a))) <= 1.0 and float(jnp.max(jnp.abs(a_det))) <= 1.0


def test_resume_from_the_portable_checkpoint_alone(short_training, tmp_path):
  # A run stopped at iteration 2 whose full resume state (with the env) stayed on another
  # machine: the learners-only checkpoint continues it; the learners at the restart are the
  # saved ones, and the run finishes with every mixture checkpoint.
  import shutil
  cfg, _, _ = short_training
  env = trainer.make_env("fake", (1.0, 0.0, 0.0), 20)
  out = tmp_path / "t"
  with pytest.raises(KeyboardInterrupt):
    trainer.train(env, cfg, out, progress=False, stop_after=2)
  saved = trainer.Checkpoints(out)
  step = saved.portable.latest_step()
  saved.close()
  assert step == 2
  shutil.rmtree(out / "resume")
  tr = trainer.Trainer(env, cfg)
  abstract = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
  ck = trainer.Checkpoints(out)
  restored = ck.restore_portable(tr, abstract, tr.shardings(abstract))
  ck.close()
  assert int(restored.iteration) == 2
  at2 = trainer.load_policies(tr, out, [2])[0]
  for a, b in zip(jax.tree.leaves(restored.params["actor"]), jax.tree.leaves(at2["actor"])):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  tr = trainer.train(env, cfg, out, progress=False)
  assert (out / "done.json").exists()
  assert len(trainer.load_policies(tr, out, cfg.checkpoint_iters)) == len(cfg.checkpoint_iters)


def test_feature_count_comes_from_the_env_and_parameter_paths_stay():
  # The successor features take their size from the env's info["phi"] (7 for Solo12 and the
  # fake env); the actor's parameter paths are those of the saved checkpoints.
  from doi_jax.domino.testing import FakeLocomotion

  class FewFeatures(FakeLocomotion):
    def _info(self, *args):
      info = super()._info(*args)
      return {**info, "phi": info["phi"][:3]}

  cfg = NAMED["smoke"].domino
  for env, f in [(trainer.make_env("fake", (1.0, 0.0, 0.0), 20), 7), (FewFeatures(episode_length=20), 3)]:
    tr = trainer.Trainer(env, cfg)
    state = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    assert state.sf.psi.shape == (cfg.num_skills, f)
    jax.eval_shape(tr.iteration, state)
  actor = state.params["actor"]["params"]
  assert sorted(actor) == ["MLP_0", "log_std"]
  # init_policy (what loading a policy checkpoint needs, no env) makes exactly init's actor and normaliser.
  key = jax.random.PRNGKey(3)
  chex.assert_trees_all_equal(tr.init_policy(key), trainer.policy_tree(jax.jit(tr.init)(key)))
  assert sorted(actor["MLP_0"]) == [f"Dense_{i}" for i in range(len(cfg.hidden_sizes) + 1)]
