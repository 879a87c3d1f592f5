"""Why a SMODICE expert can stand still: the KL optimum at a start state that every behaviour shares.

Two states: rest R (where every episode starts) and walking W. At R a behaviour either stays
(R → R) or goes (R → W); W continues (W → W). D_O: 250-step episodes, 13 % of them walk (go at
t = 0, then walk), the rest stay at R throughout — so "go" is 1 row in ~1900 of the rows at R.
The reward is −g/2 at R and +g/2 at W (g = the rest → walk gap of R_E, in nats).

The KL-regularised occupancy d* = argmax E_d[R] − KL(d ‖ d_O) (what Phase 1 solves) puts most of
its mass on W already for small g, but its policy at R, π*(go | R) = d*(R, go) / d*(R), stays
tiny until g is large: a deterministic (mean) policy fitted by η-weighted BC stands at the start
unless the reward separates rest from walking by ≳ 8 nats. The SMODICE classifier with
λ_gp = 10 gives ≈ 2 nats on the Solo12 data (docs/why_policies_walk.md).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from doi_jax.doi.diagnostics import start_state_credit
from tabular import phase1_log_ratios

GAMMA, T, EPISODES, WALK_SHARE = 0.99, 250, 400, 0.13
# Row kinds: (state, next state): stay (R, R), go (R, W), walk (W, W).
KINDS = ((0, 0), (0, 1), (1, 1))


def counts() -> np.ndarray:
  return np.asarray(start_state_credit(0.0, WALK_SHARE, T, EPISODES, GAMMA)["row_counts"])


def exact_go_share(gap: float) -> tuple[float, np.ndarray]:
  """π*(go | R) of the primal optimum, and d*/d_O per row kind."""
  out = start_state_credit(gap, WALK_SHARE, T, EPISODES, GAMMA)
  return out["go_share"], np.asarray(out["ratios"])


def phase1_go_share(gap: float, steps: int = 6000) -> tuple[float, np.ndarray]:
  """The same problem through the project's Phase 1 (the KL dual, tabular V on one-hot states)."""
  c = counts().astype(int)
  eye = np.eye(2, dtype=np.float32)
  s = np.concatenate([np.full(n, k[0]) for n, k in zip(c, KINDS)])
  s2 = np.concatenate([np.full(n, k[1]) for n, k in zip(c, KINDS)])
  reward = np.where(s == 0, -gap / 2, gap / 2).astype(np.float32)
  eta = np.exp(phase1_log_ratios(eye, s, s2, np.array([0]), reward[None], gamma=GAMMA, clip=30.0, steps=steps)[0])
  w = np.array([eta[:c[0]].mean(), eta[c[0]:c[0] + c[1]].mean(), eta[c[0] + c[1]:].mean()])
  at_rest = eta[:c[0] + c[1]]
  return float(at_rest[c[0]:].sum() / at_rest.sum()), w


@pytest.mark.parametrize("gap", [2.0, 10.0])
def test_phase1_gives_the_exact_policy_at_the_shared_start(gap):
  exact, w_exact = exact_go_share(gap)
  ours, w = phase1_go_share(gap)
  np.testing.assert_allclose(w, w_exact, rtol=0.05)
  assert ours == pytest.approx(exact, rel=0.1, abs=2e-3)


def test_the_start_is_left_only_for_a_wide_reward_gap():
  shares = {g: exact_go_share(g)[0] for g in (1.0, 2.0, 4.0, 8.0, 10.0)}
  mass_on_walk = start_state_credit(2.0, WALK_SHARE, T, EPISODES, GAMMA)["walk_mass"]
  # measured: π*(go | R) = 0.4 / 1.1 / 7 / 80 / 97 % while W holds half of d* already at 2 nats.
  assert shares[2.0] < 0.02 and mass_on_walk > 0.4
  assert shares[8.0] > 0.5 and shares[10.0] > 0.9
  assert all(shares[a] < shares[b] for a, b in zip((1.0, 2.0, 4.0, 8.0), (2.0, 4.0, 8.0, 10.0)))


def test_expert_reward_gap_sets_the_scale_of_the_expert_reward(tmp_path):
  # With --expert-reward-gap g, R_E on D_E's states exceeds R_E on the episode starts by g nats.
  from doi_jax.dataset import load_pair
  from doi_jax.doi.config import DEFAULT
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data
  from doi_jax.synthetic import write_synthetic
  off, ex = load_pair(write_synthetic(tmp_path / "d", n_episodes=20, episode_length=20, seed=0))
  cfg = dataclasses.replace(DEFAULT, classifier_steps=200, expert_value_steps=5, expert_policy_steps=5,
                            expert_reward_gap=6.0, batch_size=64)
  mesh = make_mesh(1)
  norm = Normalizer.fit(off.observations)
  data = put_data(off, ex, off.projection, norm, mesh)
  tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  es, metrics, _ = jax.jit(tr.precompute)(jax.random.PRNGKey(0), data)
  r_e = np.asarray(tr.expert_reward(es, data))
  r_expert = float(np.mean(np.asarray(tr.classifier_net.apply(es.classifier.params, data.expert_proj))))
  kappa = float(np.asarray(metrics["expert_reward/kappa"])[-1])
  starts = np.asarray(data.init_idx)
  assert kappa * r_expert - r_e[starts].mean() == pytest.approx(6.0, rel=1e-4)
  assert float(np.asarray(metrics["expert_reward/start_gap"])[-1]) == pytest.approx(6.0, rel=1e-4)
  off_cfg = dataclasses.replace(cfg, expert_reward_gap=0.0)
  tr0 = Trainer(off_cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  logit = np.asarray(tr0.expert_reward(es, data))
  np.testing.assert_allclose(r_e, kappa * logit, rtol=1e-5)
  # A cap below the κ the gap asks for binds, and the start gap reached shrinks with it.
  cap = kappa / 3
  capped = Trainer(dataclasses.replace(cfg, expert_reward_scale_max=cap), off.obs_dim, off.act_dim,
                   len(off.projection), off.num_rows, mesh)
  r_c, k_c, gap_c = capped.expert_reward_kappa_gap(es, data)
  assert float(k_c) == pytest.approx(cap, rel=1e-5)
  assert float(gap_c) == pytest.approx(2.0, rel=1e-3)
  np.testing.assert_allclose(np.asarray(r_c), cap * logit, rtol=1e-5)


def _sticky_expert(tmp_path, **precompute):
  """π_E of the `default` pre-compute (3000 BC steps) on the sticky-start toy: (mean |vx − 1| over the second half of
  32 episodes from rest, η_E's share on the expert's rows)."""
  from doi_jax.dataset import load_pair
  from doi_jax.doi.config import DEFAULT
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data
  from doi_jax.synthetic import STICKY_LENGTH, sticky_expert_error, write_sticky_start
  off, ex = load_pair(write_sticky_start(tmp_path / "toy", seed=0))
  cfg = dataclasses.replace(DEFAULT, seed=0, expert_policy_steps=3000, **precompute)
  mesh = make_mesh(1)
  norm = Normalizer.fit(off.observations)
  data = put_data(off, ex, off.projection, norm, mesh)
  tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  es, _, log_eta = jax.jit(tr.precompute)(jax.random.PRNGKey(0), data)
  w = np.exp(np.asarray(log_eta, np.float64))
  expert_share = w[np.asarray(off.infos["is_expert"])].sum() / w.sum()
  return float(sticky_expert_error(tr, es, norm)[STICKY_LENGTH // 2:].mean()), float(expert_share)


def test_the_default_classifier_makes_the_smodice_expert_leave_the_shared_start(tmp_path):
  # The toy (doi_jax.synthetic.write_sticky_start): every episode starts at a sticky rest state shared by all
  # behaviours; 5 % of D_O is the expert. SMODICE's recipe (λ_gp 10, R_E = logit) gives a deterministic π_E that
  # never leaves the start. The default (no gradient penalty) walks to the target, and so does SMODICE's λ_gp with
  # R_E scaled so that the expert's states beat the starts by 8 nats. Fails if the default goes back to λ_gp 10.
  from doi_jax.doi.config import DEFAULT
  assert DEFAULT.gp_weight == 0.0
  stands, share_smodice = _sticky_expert(tmp_path / "smodice", gp_weight=10.0)
  walks_default, _ = _sticky_expert(tmp_path / "default")
  walks_gap, share_gap = _sticky_expert(tmp_path / "gap8", gp_weight=10.0, expert_reward_gap=8.0)
  print(f"|vx - 1|: SMODICE {stands:.3f}, default {walks_default:.3f}, gap 8 {walks_gap:.3f}")
  assert stands > 0.8, stands
  assert walks_default < 0.35, walks_default
  assert walks_gap < 0.35, walks_gap
  assert share_gap > share_smodice
