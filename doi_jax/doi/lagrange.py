"""Phase 3: the KL estimator φ_z (eq. 18) and the bounded Lagrange multipliers λ_z = σ(μ_z).

φ_z = E_{D_O}[η_z log(η_z / η_E)] = KL(d_z ‖ d_Ẽ) when the η are exact ratios. μ minimises
Σ_z σ(μ_z)(ε − φ_z): where φ_z > ε (constraint violated) the gradient raises σ(μ_z), moving the
skill's reward towards imitation; where φ_z < ε it lowers σ(μ_z), freeing it for diversity.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from doi_jax.nets import Learner, gradient_step


def sigma(mu: jax.Array, fixed_sigma: jax.Array) -> jax.Array:
  """σ(μ_z) [Z], or the fixed value where `fixed_sigma` (scalar) is not NaN (fixed-μ variant)."""
  return jnp.where(jnp.isnan(fixed_sigma), jax.nn.sigmoid(mu), fixed_sigma)


def skill_reward(disc_term: jax.Array, log_eta_expert: jax.Array, sig: jax.Array, form: str) -> jax.Array:
  """R_z [Z, B] from the (scaled) discriminator term [Z, B], log η_E [B] and σ(μ_z) [Z].

  `eq19`: (1 − σ)·disc + σ·log η_E. Phase 1 then maximises σ·(−KL(d_z‖d_E)) + (1 − σ)·(E[disc] − KL(d_z‖d_O)):
  the diversity half carries its own pull toward D_O. `expert-kl`: log η_E + (1 − σ)/σ·disc, i.e. eq. 19 / σ, for
  which Phase 1 maximises (1 − σ)/σ·E[disc] − KL(d_z‖d_E): the Lagrangian of the constrained problem itself."""
  if form == "expert-kl":
    return ((1.0 - sig) / sig)[:, None] * disc_term + log_eta_expert[None]
  if form == "eq19":
    return (1.0 - sig)[:, None] * disc_term + sig[:, None] * log_eta_expert[None]
  raise ValueError(f"unknown skill reward form {form!r}")


def kl_estimate(log_eta: jax.Array, log_eta_expert: jax.Array,
                mask: jax.Array | None = None) -> jax.Array:
  """φ_z = mean_{D_O}[η_z (log η_z − log η_E)]: log_eta [Z, N], log_eta_expert [N] -> [Z]."""
  terms = jnp.exp(log_eta) * (log_eta - log_eta_expert[None])
  return jnp.mean(terms, axis=-1, where=None if mask is None else mask[None])


def mu_loss(mu: jax.Array, phi: jax.Array, epsilon: jax.Array):
  """Σ_z σ(μ_z)(ε − φ_z), φ fixed."""
  return jnp.sum(jax.nn.sigmoid(mu) * (epsilon - jax.lax.stop_gradient(phi))), {}


def make_phase3(tx: optax.GradientTransformation, num_steps: int, mu_clip: float):
  """phase3(learner(μ [Z]), batch={"phi" [Z], "epsilon", "fixed_sigma"}, key) -> (learner, metrics).

  K optimiser steps on μ with φ fixed (η is fixed in Phase 3); a fixed-σ entry keeps its μ.
  """

  def step(learner: Learner, batch: dict):
    new, loss, _ = gradient_step(learner, tx, mu_loss, batch["phi"], batch["epsilon"])
    new = new.replace(params=jnp.clip(new.params, -mu_clip, mu_clip))
    return new, loss

  def phase3(learner: Learner, batch: dict, key: jax.Array):
    del key
    # A fixed-σ entry may carry ε = NaN (no budget): its μ is discarded below; keep its loss finite.
    batch = {**batch, "epsilon": jnp.nan_to_num(batch["epsilon"])}
    new, losses = jax.lax.scan(lambda c, _: step(c, batch), learner, None, length=num_steps)
    fixed = ~jnp.isnan(batch["fixed_sigma"])
    new = jax.tree.map(lambda a, b: jnp.where(fixed, a, b), learner, new)
    return new, {"loss": jnp.mean(losses)}

  return phase3
