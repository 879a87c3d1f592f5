"""The expert-vs-offline state classifier c(Π(s)) and the expert reward R_E = its logit.

At the Bayes optimum of the balanced cross-entropy, logit(x) = log d_E(x) / d_O(x), so
R_E(s) = log c − log(1 − c) is SMODICE's expert reward. A WGAN-GP penalty
λ_gp · mean((‖∇ₓ̂ logit(x̂)‖₂ − 1)²) on interpolates x̂ = α x_E + (1 − α) x_O, α ~ U(0, 1) per
sample, keeps the logit smooth where the two samples do not overlap. The optimiser covers
every parameter (SMODICE's code updates only part of the network).

The penalty weight ramps up linearly from 0 over the first `gp_warmup` share of the steps: in a
1-D projection the two-sided penalty is a barrier at ∇ = 0, so a classifier initialised with the
wrong slope sign would stay wrong (BCE gain < λ_gp); a short warm-up lets BCE pick the sign
first (tests/test_doi_exact.py shows the failure without it).
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp
import optax

from doi_jax.nets import Learner, gradient_step


def classifier_loss(params, apply: Callable, expert_x: jax.Array, offline_x: jax.Array,
                    key: jax.Array, gp_weight: float):
  """Balanced BCE (expert = 1, offline = 0) + WGAN-GP. expert_x, offline_x: [B, P]."""
  chex.assert_equal_shape([expert_x, offline_x])
  chex.assert_rank(expert_x, 2)
  logit_e = apply(params, expert_x)
  logit_o = apply(params, offline_x)
  # −log σ(l) = softplus(−l), −log(1 − σ(l)) = softplus(l): no log of a rounded 0.
  bce = jnp.mean(jax.nn.softplus(-logit_e)) + jnp.mean(jax.nn.softplus(logit_o))
  alpha = jax.random.uniform(key, (expert_x.shape[0], 1), expert_x.dtype)
  x_hat = alpha * expert_x + (1.0 - alpha) * offline_x
  grads = jax.vmap(jax.grad(lambda x: apply(params, x)))(x_hat)
  # The tiny constant keeps the norm differentiable at a zero gradient.
  norms = jnp.sqrt(jnp.sum(grads * grads, axis=-1) + 1e-12)
  gp = jnp.mean((norms - 1.0) ** 2)
  acc = 0.5 * (jnp.mean(logit_e > 0) + jnp.mean(logit_o < 0))
  return bce + gp_weight * gp, {"bce": bce, "gp": gp, "accuracy": acc}


def gp_schedule(gp_weight: float, warmup_steps: int, step: jax.Array) -> jax.Array:
  """λ_gp at `step`: linear from 0 to gp_weight over warmup_steps, then constant."""
  return gp_weight * jnp.minimum(1.0, step / max(1, warmup_steps))


def make_step(apply: Callable, tx: optax.GradientTransformation, gp_weight: float):
  """step(learner, batch={"expert": [B, P], "offline": [B, P], "gp_scale"? []}, key).

  `gp_scale` (optional, in [0, 1]) multiplies gp_weight (the warm-up). -> (learner, metrics).
  """

  def step(learner: Learner, batch: dict, key: jax.Array):
    w = gp_weight * batch.get("gp_scale", 1.0)
    learner, loss, aux = gradient_step(learner, tx, classifier_loss, apply, batch["expert"],
                                       batch["offline"], key, w)
    return learner, {"loss": loss, **aux}

  return step
