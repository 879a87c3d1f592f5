"""Phase 2: the skill discriminator q(z|Π(s)) and its reward term, with the DISDAIN bonus.

Loss (Phase 2): max Σ_z E_{D_O}[η_z log q(z|Π(s))] / |Z|, for each of the M ensemble members
(independent initialisations, same data).

Reward term of eq. 19 (the part weighted by 1 − σ(μ_z); by (1 − σ)/σ under `skill_reward = expert-kl`):
    (log(|Z| q̄(z|Π(s))) + scale · (H[q̄(·|s)] − mean_i H[q_i(·|s)])) / |Z|,   q̄ = mean_i q_i.
The paper notes q collapses to uniform; DISDAIN's ensemble-disagreement bonus rewards states
where the members disagree (not yet discriminable), which keeps skills spreading apart.

Choice of M and scale (documented in the report): public DISDAIN code uses M = 40 *linear heads*
and a scale of 100–180 because its DIAYN per-step reward is small and summed over long
rollouts. Here the bonus enters a reward that is already O(log |Z|) per transition and the
members are full MLPs, so we use M = 8 members and scale = 1: the bonus (≤ log |Z|) is then
of the same order as log(|Z| q̄), never dominating the imitation term.
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp
import optax

from doi_jax.nets import Learner, gradient_step

# log q̄ is floored here so that (1 − σ)·reward stays finite when σ = 1 and q̄ underflows.
LOG_Q_FLOOR = -30.0


def disc_loss(params, apply: Callable, proj: jax.Array, weights: jax.Array):
  """−mean_{i,z,b} η_z(b) log q_i(z|x_b); proj [B, P], weights [Z, B], apply -> [M, B, Z]."""
  logits = apply(params, proj)
  chex.assert_shape(logits, (None, proj.shape[0], weights.shape[0]))
  logq = jax.nn.log_softmax(logits, axis=-1)
  w = jax.lax.stop_gradient(weights)
  loss = -jnp.mean(jnp.einsum("zb,mbz->m", w, logq)) / (proj.shape[0] * weights.shape[0])
  # η-weighted accuracy of the ensemble mean: chance level 1/|Z| when all skills weigh alike.
  hit = jnp.argmax(jnp.mean(jax.nn.softmax(logits, -1), 0), -1)[None, :] == jnp.arange(w.shape[0])[:, None]
  acc = jnp.sum(w * hit) / jnp.maximum(jnp.sum(w), 1e-12)
  return loss, {"weighted_accuracy": acc}


def ensemble_reward(logits: jax.Array, scale: float) -> tuple[jax.Array, jax.Array]:
  """logits [M, n, Z] -> (reward term [Z, n] of eq. 19 incl. DISDAIN, bonus [n])."""
  m, _, z = logits.shape
  logq = jax.nn.log_softmax(logits, axis=-1)                       # [M, n, Z]
  log_qbar = jax.nn.logsumexp(logq, axis=0) - jnp.log(m)           # [n, Z]
  h_bar = -jnp.sum(jnp.exp(log_qbar) * log_qbar, axis=-1)          # [n]
  h_members = -jnp.mean(jnp.sum(jnp.exp(logq) * logq, axis=-1), axis=0)
  bonus = jnp.maximum(h_bar - h_members, 0.0)                      # ≥ 0 by concavity; clip rounding
  term = jnp.log(z) + jnp.maximum(log_qbar, LOG_Q_FLOOR) + scale * bonus[:, None]
  return term.T / z, bonus


def make_step(apply: Callable, tx: optax.GradientTransformation):
  """step(learner, batch={"proj" [B, P], "weights" [Z, B]}, key) -> (learner, metrics)."""

  def step(learner: Learner, batch: dict, key: jax.Array):
    del key
    learner, loss, aux = gradient_step(learner, tx, disc_loss, apply, batch["proj"], batch["weights"])
    return learner, {"loss": loss, **aux}

  return step
