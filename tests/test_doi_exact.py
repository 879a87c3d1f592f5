"""DOI's building blocks against exact answers (the paper's claims, on problems we can solve).

A small random MDP with one-hot states gives an offline dataset whose empirical distribution
d_O over (s, a, s') triples is known exactly. The KL-regularised occupancy problem
    max_d E_d[R] − KL(d ‖ d_O)  s.t.  Σ_{a,s'} d(s,a,s') = (1−γ) μ0(s) + γ Σ_{s'',a} d(s'',a,s)
is solved independently in its *primal* form with scipy; Phase 1 (the dual, with a tabular value
function = a linear layer on one-hot states) must reproduce its ratios d*/d_O.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.optimize import minimize
from tabular import phase1_log_ratios

from doi_jax.doi import classifier, lagrange
from doi_jax.doi.config import DEFAULT
from doi_jax.doi.networks import Classifier
from doi_jax.nets import init_learner

S, A, GAMMA = 5, 2, 0.9


@pytest.fixture(scope="module")
def mdp():
  """Rows (s, a, s') of a random MDP under a random behaviour policy; time-outs only."""
  rng = np.random.default_rng(0)
  p = rng.dirichlet(np.full(S, 0.7), size=(S, A))
  mu0 = rng.dirichlet(np.ones(S))
  pi_b = rng.dirichlet(np.ones(A), size=S)
  s_rows, a_rows, s2_rows, init = [], [], [], []
  for _ in range(60):
    s = rng.choice(S, p=mu0)
    for t in range(15):
      a = rng.choice(A, p=pi_b[s])
      s2 = rng.choice(S, p=p[s, a])
      s_rows.append(s); a_rows.append(a); s2_rows.append(s2); init.append(t == 0)
      s = s2
  s_rows, a_rows, s2_rows, init = map(np.asarray, (s_rows, a_rows, s2_rows, init))
  assert set(s2_rows) <= set(s_rows)  # every next state has outflow: the problem is feasible
  codes = (s_rows * A + a_rows) * S + s2_rows
  uniq, row_to_t, counts = np.unique(codes, return_inverse=True, return_counts=True)
  trip = np.stack([uniq // (A * S), (uniq // S) % A, uniq % S], axis=1)  # [T, 3]
  d_o = counts / len(codes)
  mu0_emp = np.bincount(s_rows[init], minlength=S) / init.sum()
  rewards = rng.uniform(-1.0, 1.0, size=(3, S, A))  # skill 0, skill 1, "expert"
  return dict(s=s_rows, a=a_rows, s2=s2_rows, init=init, row_to_t=row_to_t, trip=trip, d_o=d_o,
              mu0=mu0_emp, rewards=rewards, eye=np.eye(S, dtype=np.float32))


def exact_occupancy(mdp, reward_sa: np.ndarray, ref: np.ndarray | None = None) -> np.ndarray:
  """The primal optimum d*(triple) of max E_d[R] − KL(d ‖ ref) by SLSQP (independent of the dual code).

  `reward_sa` is R per (s, a) [S, A] or per triple [T]; `ref` is a distribution over the triples (default d_O)."""
  trip, d_o = mdp["trip"], mdp["d_o"]
  r = reward_sa[trip[:, 0], trip[:, 1]] if reward_sa.ndim == 2 else reward_sa
  ref = d_o if ref is None else ref
  # Flow constraints as A_eq d = b: outflow(s) − γ inflow(s) = (1 − γ) μ0(s).
  a_eq = np.zeros((S, len(d_o)))
  a_eq[trip[:, 0], np.arange(len(d_o))] += 1.0
  a_eq[trip[:, 2], np.arange(len(d_o))] -= GAMMA
  b_eq = (1 - GAMMA) * mdp["mu0"]

  def f(d):
    return -(d @ r - np.sum(d * np.log(d / ref))), -(r - np.log(d / ref) - 1.0)
  res = minimize(f, np.full(len(d_o), 1.0 / len(d_o)), jac=True, method="SLSQP",
                 bounds=[(1e-12, 1.0)] * len(d_o),
                 constraints=[{"type": "eq", "fun": lambda d: a_eq @ d - b_eq, "jac": lambda d: a_eq}],
                 options={"ftol": 1e-15, "maxiter": 2000})
  assert res.success, res.message
  np.testing.assert_allclose(a_eq @ res.x, b_eq, atol=1e-9)
  return res.x


def phase1_tabular(mdp, rewards_sa: np.ndarray, seed: int = 0, steps: int = 4000) -> np.ndarray:
  """Phase 1 on the full dataset with tabular V_z (a linear layer on one-hot states). -> log η [Z, N]."""
  return phase1_log_ratios(mdp["eye"], mdp["s"], mdp["s2"], mdp["s"][mdp["init"]], rewards_sa[:, mdp["s"], mdp["a"]],
                           gamma=GAMMA, clip=20.0, steps=steps, seed=seed)


@pytest.fixture(scope="module")
def solved(mdp):
  exact = np.stack([exact_occupancy(mdp, r) for r in mdp["rewards"]])  # [3, T]
  log_eta = phase1_tabular(mdp, mdp["rewards"])                       # [3, N]
  return exact, log_eta


def test_phase1_matches_exact_kl_occupancy_ratios(mdp, solved):
  exact, log_eta = solved
  exact_ratio_rows = (exact / mdp["d_o"])[:, mdp["row_to_t"]]
  np.testing.assert_allclose(np.exp(log_eta), exact_ratio_rows, rtol=1e-3, atol=1e-3)
  np.testing.assert_allclose(np.exp(log_eta).mean(axis=1), 1.0, atol=1e-5)  # normalised to mean 1


def test_phi_equals_exact_kl_between_implied_occupancies(solved):
  exact, log_eta = solved
  phi = np.asarray(lagrange.kl_estimate(jnp.asarray(log_eta[:2]), jnp.asarray(log_eta[2])))
  kl = np.sum(exact[:2] * np.log(exact[:2] / exact[2]), axis=1)
  np.testing.assert_allclose(phi, kl, rtol=1e-3, atol=1e-4)
  assert np.all(kl > 0.01)  # a non-trivial check


def test_lemma_b3_importance_sampling_identity(mdp, solved):
  """E_{d_O}[η f] = E_d[f] for any f of the transition."""
  exact, log_eta = solved
  f_t = np.random.default_rng(1).normal(size=len(mdp["d_o"]))
  lhs = np.mean(np.exp(log_eta) * f_t[mdp["row_to_t"]], axis=1)
  rhs = exact @ f_t
  np.testing.assert_allclose(lhs, rhs, atol=2e-3)


def test_smodice_dagger_gives_the_same_eta_for_all_skills(mdp, solved):
  """σ ≡ 1 makes every skill's reward log η_E; Phase 1 from different inits then agrees."""
  _, log_eta = solved
  log_eta_e = jnp.asarray(log_eta[2], jnp.float32)
  term = jnp.asarray(np.random.default_rng(2).normal(size=(3, log_eta.shape[1])), jnp.float32)
  sig = lagrange.sigma(jnp.array([-3.0, 0.0, 2.0]), jnp.float32(1.0))
  reward_rows = (1 - sig)[:, None] * term + sig[:, None] * log_eta_e[None]
  np.testing.assert_array_equal(reward_rows[0], reward_rows[1])
  # The same reward as a function of (s, a) (log η_E depends on s' too; average it per (s, a)
  # is not needed: use R_E itself as the shared reward of all skills).
  shared = np.broadcast_to(mdp["rewards"][2], (3, S, A))
  etas = np.exp(phase1_tabular(mdp, shared, seed=7))
  np.testing.assert_allclose(etas[1:], np.broadcast_to(etas[0], etas[1:].shape), atol=1e-3)


@pytest.mark.parametrize("sig", [0.5, 0.2])
def test_expert_kl_reward_solves_the_lagrangian_of_the_kl_to_the_expert(mdp, solved, sig):
  """`expert-kl`'s reward makes Phase 1 solve max (1 − σ)/σ·E_d[disc] − KL(d ‖ d_E), the Lagrangian of
  "max diversity s.t. KL(d_z ‖ d_E) ≤ ε"; eq. 19's reward, at the same σ, solves a problem that also pulls d
  toward d_O, so its ratios are another answer."""
  exact, _ = solved
  trip, d_o, rows = mdp["trip"], mdp["d_o"], mdp["row_to_t"]
  d_e = exact[2]                                   # an expert occupancy (it satisfies the flow constraints)
  disc = mdp["rewards"][0][trip[:, 0], trip[:, 1]]  # a stand-in for the discriminator term, per triple
  log_eta_e = np.log(d_e / d_o)
  target = exact_occupancy(mdp, (1 - sig) / sig * disc, ref=d_e) / d_o
  etas = {}
  for form in ("expert-kl", "eq19"):
    reward = lagrange.skill_reward(jnp.asarray(disc[rows][None], jnp.float32),
                                   jnp.asarray(log_eta_e[rows], jnp.float32), jnp.array([sig]), form)
    etas[form] = np.exp(phase1_log_ratios(mdp["eye"], mdp["s"], mdp["s2"], mdp["s"][mdp["init"]],
                                          np.asarray(reward), gamma=GAMMA, clip=20.0, steps=4000)[0])
  np.testing.assert_allclose(etas["expert-kl"], target[rows], rtol=2e-3, atol=2e-3)
  assert np.max(np.abs(etas["eq19"] - target[rows])) > 0.05
  # eq. 19's extra (1 − σ)·KL(d ‖ d_O) term: its occupancy lies closer to D_O's
  kl_o = {f: np.mean(e * np.log(e)) for f, e in etas.items()}  # KL(d ‖ d_O) from the ratios
  assert kl_o["eq19"] < kl_o["expert-kl"]


@pytest.fixture(scope="module")
def gaussian_classifier():
  """Trains c on d_O = N(0, 1), d_E = N(1, 1); returns run(warmup_steps) -> (xs, logits)."""
  net = Classifier((32, 32))
  tx = optax.adam(3e-3)
  step = classifier.make_step(net.apply, tx, gp_weight=10.0)
  steps = 3000

  @jax.jit
  def run(warmup):
    k0, k1 = jax.random.split(jax.random.PRNGKey(0))
    learner = init_learner(net.init(k0, jnp.zeros((1, 1))), tx)

    def body(l, ki):
      k, i = ki
      ke, ko, ks = jax.random.split(k, 3)
      batch = {"expert": 1.0 + jax.random.normal(ke, (512, 1)), "offline": jax.random.normal(ko, (512, 1)),
               "gp_scale": jnp.minimum(1.0, i / warmup)}
      return step(l, batch, ks)[0], None
    learner, _ = jax.lax.scan(body, learner, (jax.random.split(k1, steps), jnp.arange(steps)))
    xs = jnp.linspace(-0.5, 1.5, 21)[:, None]
    return xs[:, 0], net.apply(learner.params, xs)
  return run


def test_classifier_logit_approaches_log_density_ratio(gaussian_classifier):
  """log d_E/d_O = x − 1/2 (its gradient norm is 1, so the WGAN-GP penalty agrees with it)."""
  xs, logits = map(np.asarray, gaussian_classifier(300.0))
  np.testing.assert_allclose(logits, xs - 0.5, atol=0.15)


def test_gradient_penalty_without_warmup_can_lock_the_wrong_sign(gaussian_classifier):
  """Why the warm-up exists: from this init, λ_gp = 10 from step 0 keeps the slope negative."""
  xs, logits = map(np.asarray, gaussian_classifier(1e-9))
  assert np.polyfit(xs, logits, 1)[0] < 0


# ------------------------------------------------------------------ the Lagrange multipliers
@pytest.fixture(scope="module")
def sigma_runs(tmp_path_factory):
  """A tiny DOI run on the synthetic point mass with ε ∈ {0, 100} (one vmapped program)."""
  from doi_jax.dataset import load_pair
  from doi_jax.synthetic import write_synthetic
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data, stack
  d = write_synthetic(tmp_path_factory.mktemp("syn"), n_episodes=10, episode_length=30, seed=3)
  off, ex = load_pair(d)
  cfg = dataclasses.replace(
      DEFAULT, num_skills=2, batch_size=32, grad_steps=10, mu_lr=0.5, disdain_members=2,
      value_hidden=(16,), policy_hidden=(16,), disc_hidden=(16,), classifier_hidden=(16,),
      classifier_steps=20, expert_value_steps=20, expert_policy_steps=10)
  mesh = make_mesh(1)
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
  tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  _, _, log_eta_e = jax.jit(tr.precompute)(jax.random.PRNGKey(0), data)
  st = stack(tr.init_doi(jax.random.PRNGKey(1)), 3)
  eps = jnp.array([0.0, 100.0, jnp.nan])  # a fixed-σ entry has no ε (as `--fixed-sigma` gives)
  fixed = jnp.array([jnp.nan, jnp.nan, 0.3])
  _, m = jax.jit(lambda s: tr.run_chunk(s, eps, fixed, log_eta_e, data, jnp.int32(0),
                                        jax.random.PRNGKey(2), 4))(st)
  return jax.tree.map(np.asarray, m)


def test_lagrange_multipliers(sigma_runs):
  """ε = 0 pins σ(μ) to 1; a loose ε lets σ(μ) fall; a fixed σ stays put (one vmapped run)."""
  s0 = sigma_runs["sigma_mu"][0]  # [steps, Z], ε = 0: φ > 0 = ε always
  assert np.all(np.diff(s0, axis=0) >= 0) and np.all(s0[-1] > 0.999)
  s1 = sigma_runs["sigma_mu"][1]  # ε = 100: the constraint is slack
  assert np.all(sigma_runs["phi_kl"][1] < 100.0)
  assert np.all(np.diff(s1, axis=0) <= 0) and np.all(s1[-1] < 0.01)
  np.testing.assert_allclose(sigma_runs["sigma_mu"][2], 0.3, atol=1e-7)
  for k, v in sigma_runs.items():
    assert np.all(np.isfinite(v)), k
