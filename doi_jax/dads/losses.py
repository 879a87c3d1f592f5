"""The losses of off-DADS, pure and documented: the skill dynamics, its intrinsic reward, the importance weights of
replayed transitions, and SAC's critic, actor and entropy-weight losses.

Skill dynamics (DADS §3): q(Δs | s, z) over the skill space s (a few generalised coordinates, e.g. the x-y position),
a mixture of C unit-variance Gaussians on the normalised Δs = (s' − s − μ_Δ) / σ_Δ; its input s is normalised with
running statistics too. The intrinsic reward (DADS eq. 6) is how much better z predicts the transition than skills
drawn from the prior:

    r(s, z, s') = log q(Δs | s, z) − log( (q(Δs | s, z) + Σ_{i=1..L} q(Δs | s, z_i)) / (L + 1) ),   z_i ~ p(z)

(the denominator includes z itself, as the authors' code does: r ≤ log(L + 1), reached when no other skill explains
the transition; r = 0 when every skill predicts the same). Off-DADS trains q on replayed transitions weighted by
w = π(a | s, z) / β(a | s, z), the current policy over the one that acted, clipped to [1/c, c] and normalised to
mean 1 over the batch, so that q follows the current policy's transitions rather than the buffer's history.

Shapes: B batch, S skill-space size, Z skill size, L prior samples, C components.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.training.acme import running_statistics
from flax import struct

from doi_jax.dads import networks


class DynamicsNorm(struct.PyTreeNode):
  """Running statistics of the skill-space state s and of its change Δs (the skill dynamics' input and target)."""
  s: Any
  delta: Any


def init_dynamics_norm(size: int) -> DynamicsNorm:
  zero = jnp.zeros((size,), jnp.float32)
  return DynamicsNorm(s=running_statistics.init_state(zero), delta=running_statistics.init_state(zero))


def update_dynamics_norm(norm: DynamicsNorm, s, s_next) -> DynamicsNorm:
  """Welford updates with a batch of skill-space transitions `s, s_next [..., S]`."""
  return DynamicsNorm(s=running_statistics.update(norm.s, s),
                      delta=running_statistics.update(norm.delta, s_next - s))


def dynamics_log_prob(model: networks.SkillDynamics, params, norm: DynamicsNorm, s, skill, s_next):
  """log q(s' − s | s, z) [B] in the skill space's own units (the normaliser's Jacobian included)."""
  chex.assert_equal_shape([s, s_next])
  x = running_statistics.normalize(s, norm.s)
  y = running_statistics.normalize(s_next - s, norm.delta)
  logits, means = model.apply(params, x, skill)                                    # [B, C], [B, C, S]
  size = s.shape[-1]
  log_comp = -0.5 * jnp.sum((y[..., None, :] - means) ** 2, -1) - 0.5 * size * jnp.log(2 * jnp.pi)
  log_q = jax.nn.logsumexp(jax.nn.log_softmax(logits, -1) + log_comp, axis=-1)
  return log_q - jnp.sum(jnp.log(norm.delta.std))


def predict_next(model: networks.SkillDynamics, params, norm: DynamicsNorm, s, skill):
  """The mixture's mean successor s + E[Δs | s, z] [B, S] (what the planner chains)."""
  logits, means = model.apply(params, running_statistics.normalize(s, norm.s), skill)
  mean = jnp.sum(jax.nn.softmax(logits, -1)[..., None] * means, axis=-2)
  return s + mean * norm.delta.std + norm.delta.mean


def dynamics_loss(params, model, norm: DynamicsNorm, s, skill, s_next, weights):
  """Weighted negative log-likelihood −Σ w log q / Σ w; returns (loss, metrics)."""
  log_q = dynamics_log_prob(model, params, norm, s, skill, s_next)
  loss = -jnp.sum(weights * log_q) / jnp.maximum(jnp.sum(weights), 1e-8)
  return loss, {"dynamics_log_prob": jnp.mean(log_q)}


def intrinsic_reward(model, params, norm: DynamicsNorm, s, skill, s_next, prior_skills):
  """DADS eq. 6 with the true skill in the denominator: [B] in (−∞, log(L + 1)].

  prior_skills [L, Z]: the same L draws from p(z) for every row."""
  L = prior_skills.shape[0]
  B = s.shape[0]
  log_q = dynamics_log_prob(model, params, norm, s, skill, s_next)                                # [B]
  tile = lambda x: jnp.broadcast_to(x[None], (L,) + x.shape).reshape((L * B,) + x.shape[1:])
  alt_skills = jnp.broadcast_to(prior_skills[:, None], (L, B, prior_skills.shape[-1])).reshape(L * B, -1)
  log_alt = dynamics_log_prob(model, params, norm, tile(s), alt_skills, tile(s_next)).reshape(L, B)  # [L, B]
  # log(L+1) − log(1 + Σ_i exp(log q_i − log q)), clipped as the authors' code (exp of ±50 at most)
  diff = jnp.clip(log_alt - log_q[None], -50.0, 50.0)
  return jnp.log(L + 1.0) - jnp.log1p(jnp.sum(jnp.exp(diff), axis=0))


def importance_weights(log_prob_now, log_prob_behaviour, clip: float):
  """π/β clipped to [1/clip, clip] and normalised to mean 1 [B]; all ones when clip <= 1 (no correction)."""
  if clip <= 1.0:
    return jnp.ones_like(log_prob_now)
  w = jnp.exp(jnp.clip(log_prob_now - log_prob_behaviour, -jnp.log(clip), jnp.log(clip)))
  return w / jnp.mean(w)


def effective_sample_size(w):
  """(Σw)² / Σw² / B: 1 for equal weights, 1/B when one row carries all the weight."""
  return jnp.sum(w) ** 2 / jnp.maximum(jnp.sum(w * w), 1e-12) / w.shape[0]


# --- SAC -------------------------------------------------------------------------------------------------------------
def critic_loss(critic_params, target_params, actor_params, actor, critic, batch: dict, alpha, gamma: float, key):
  """Twin soft-Q regression on r + γ (1 − terminal)(min Q̄(s', z, a') − α log π(a' | s', z)), a' ~ π."""
  a_next, logp_next = networks.sample_action(actor, actor_params, batch["next_obs"], batch["skill"], key)
  q_next = jnp.min(critic.apply(target_params, batch["next_obs"], batch["skill"], a_next), axis=0)
  target = batch["reward"] + gamma * (1.0 - batch["terminal"]) * (q_next - alpha * logp_next)
  q = critic.apply(critic_params, batch["obs"], batch["skill"], batch["action"])                 # [2, B]
  loss = 0.5 * jnp.mean(jnp.sum((q - jax.lax.stop_gradient(target)[None]) ** 2, axis=0))
  return loss, {"q": jnp.mean(q), "critic_loss": loss}


def actor_loss(actor_params, critic_params, actor, critic, batch: dict, alpha, key):
  """E[α log π(a | s, z) − min Q(s, z, a)], a ~ π (reparameterised)."""
  a, logp = networks.sample_action(actor, actor_params, batch["obs"], batch["skill"], key)
  q = jnp.min(critic.apply(critic_params, batch["obs"], batch["skill"], a), axis=0)
  loss = jnp.mean(alpha * logp - q)
  return loss, {"actor_loss": loss, "entropy": -jnp.mean(logp)}


def alpha_loss(log_alpha, entropy, target_entropy: float):
  """SAC v2's temperature loss: α rises while the policy's entropy is below the target."""
  return jnp.exp(log_alpha) * jax.lax.stop_gradient(entropy - target_entropy), {}
