"""Phase 1: the KL dual value function and the occupancy ratios η (SMODICE with f = KL).

For a reward R, the problem max_d E_d[R] − KL(d ‖ d_O) under the Bellman flow constraints has
the dual (SMODICE eq. 9 with the KL's conjugate)
    min_V (1 − γ) E_{s0}[V(s0)] + log E_{D_O}[exp(e_V(s, a, s'))],
    e_V = R(s, a) + γ (1 − terminal) V(s') − V(s)       (a time-out bootstraps: not terminal),
whose solution gives d*/d_O = exp(e) / E_{D_O}[exp(e)]. The log-mean-exp is computed as
logsumexp − log B (the naive log(mean(exp)) overflows), and the ratios are normalised to mean 1:
the dual is shift-invariant in V, so un-normalised exp(e) carries an arbitrary scale.
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp
import optax

from doi_jax.nets import Learner, gradient_step


def log_mean_exp(x: jax.Array, mask: jax.Array | None = None) -> jax.Array:
  """log mean exp over the last axis (optionally over entries where mask), stably."""
  if mask is None:
    return jax.nn.logsumexp(x, axis=-1) - jnp.log(x.shape[-1])
  m = mask.astype(x.dtype)
  return jax.nn.logsumexp(x, axis=-1, b=m) - jnp.log(jnp.sum(m))


def residuals(reward: jax.Array, v: jax.Array, v_next: jax.Array, not_terminal: jax.Array,
              gamma: float) -> jax.Array:
  """e = R + γ (1 − terminal) V(s') − V(s); reward, v, v_next [Z, B], not_terminal [B] -> [Z, B]."""
  return reward + gamma * not_terminal * v_next - v


def log_ratios(e: jax.Array, clip: float, mask: jax.Array | None = None,
               log_norm: jax.Array | None = None) -> jax.Array:
  """log η = e − logmeanexp(e) over the last axis, clipped to ±clip (η > 0 and finite).

  `log_norm` [...]: a given log E_{D_O}[exp(e)] (estimated on other rows) instead of e's own."""
  if log_norm is None:
    log_norm = log_mean_exp(e, mask)
  return jnp.clip(e - log_norm[..., None], -clip, clip)


def effective_sample_share(log_w: jax.Array) -> jax.Array:
  """(Σw)² / (N Σw²) of weights w = exp(log_w) [N]: 1 for uniform weights, 1/N for all weight on one row (how much
  of the data a weighted fit really trains on)."""
  n = log_w.shape[-1]
  return jnp.exp(2.0 * jax.nn.logsumexp(log_w, axis=-1) - jax.nn.logsumexp(2.0 * log_w, axis=-1) - jnp.log(n))


def dual_loss(params, apply: Callable, batch: dict, gamma: float):
  """The KL dual summed over skills (each skill's gradient is its own dual's).

  batch: obs [B, D], next_obs [B, D], not_terminal [B], init_obs [B0, D], reward [Z, B].
  apply(params, obs [n, D]) -> [Z, n]. Returns (loss, (e [Z, B], per-skill dual [Z])).
  """
  b = batch["obs"].shape[0]
  both = apply(params, jnp.concatenate([batch["obs"], batch["next_obs"]], axis=0))
  v, v_next = both[:, :b], both[:, b:]
  chex.assert_equal_shape([v, batch["reward"]])
  v0 = apply(params, batch["init_obs"])
  e = residuals(batch["reward"], v, v_next, batch["not_terminal"], gamma)
  per_skill = (1.0 - gamma) * jnp.mean(v0, axis=-1) + log_mean_exp(e)
  return jnp.sum(per_skill), (e, per_skill)


def make_step(apply: Callable, tx: optax.GradientTransformation, gamma: float):
  """step(learner, batch (see dual_loss), key) -> (learner, metrics)."""

  def step(learner: Learner, batch: dict, key: jax.Array):
    del key  # deterministic given the batch
    learner, loss, (e, per_skill) = gradient_step(learner, tx, dual_loss, apply, batch, gamma)
    return learner, {"loss": loss, "dual": per_skill, "residual_max": jnp.max(e)}

  return step
