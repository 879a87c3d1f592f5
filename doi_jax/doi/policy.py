"""η-weighted behaviour cloning of a tanh-Gaussian policy: max Σ_z E_{D_O}[η_z log π(a|s,z)].

With η_z = d_z/d_O, the weighted log-likelihood under D_O equals the log-likelihood under the
skill's occupancy d_z (Lemma B.3), so this fits π_z to the actions d_z takes. SMODICE's clamps
(mean ±7.24, log-std [−5, 2]) are in doi/networks.py; atanh's (1 − 1e-6) and the tanh Jacobian
in nets.py.
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp
import optax

from doi_jax.nets import Learner, gradient_step, tanh_gaussian_log_prob


def skill_log_probs(params, apply: Callable, obs: jax.Array, actions: jax.Array,
                    num_skills: int) -> jax.Array:
  """log π(a_b | s_b, z) for every skill -> [Z, B]: obs [B, D], actions [B, A] (one batch that every skill is
  evaluated on), or obs [Z, B, D], actions [Z, B, A] (a batch per skill, e.g. rows drawn ∝ η_z)."""
  z = num_skills
  if obs.ndim == 2:
    obs, actions = jnp.broadcast_to(obs[None], (z,) + obs.shape), actions[None]
  chex.assert_axis_dimension(obs, 0, z)
  b = obs.shape[1]
  onehot = jnp.broadcast_to(jnp.eye(z, dtype=obs.dtype)[:, None, :], (z, b, z))
  mean, log_std = apply(params, obs, onehot)
  return tanh_gaussian_log_prob(mean, log_std, actions)


def weighted_bc_loss(params, apply: Callable, obs: jax.Array, actions: jax.Array,
                     weights: jax.Array):
  """−mean_{z,b} η_z(b) log π(a_b|s_b,z); weights [Z, B] (fixed: no gradient to η); obs and actions as
  `skill_log_probs` takes them (rows drawn ∝ η_z come with weights 1)."""
  chex.assert_rank(weights, 2)
  logp = skill_log_probs(params, apply, obs, actions, weights.shape[0])
  chex.assert_equal_shape([logp, weights])
  loss = -jnp.mean(jax.lax.stop_gradient(weights) * logp)
  return loss, {"log_prob": jnp.mean(logp)}


def make_step(apply: Callable, tx: optax.GradientTransformation):
  """step(learner, batch={"obs", "actions" ([B, ·] or [Z, B, ·]), "weights" [Z, B]}, key) -> (learner, metrics)."""

  def step(learner: Learner, batch: dict, key: jax.Array):
    del key
    learner, loss, aux = gradient_step(learner, tx, weighted_bc_loss, apply, batch["obs"],
                                       batch["actions"], batch["weights"])
    return learner, {"loss": loss, **aux}

  return step
