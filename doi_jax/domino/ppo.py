"""PPO pieces as pure functions: GAE, the clipped losses, advantage normalisation, the adaptive
step size, and observation normalisation (Brax's running statistics).

Shapes: rollouts are time-major, `[T, E]` (T steps, E envs); minibatches are flat `[B]`.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.training.acme import running_statistics

from doi_jax import nets
from doi_jax.domino import networks


# --- observation normalisation -------------------------------------------------------------------

def init_normalizer(obs_size: int) -> running_statistics.RunningStatisticsState:
  return running_statistics.init_state(jnp.zeros((obs_size,), jnp.float32))


def update_normalizer(state, obs):
  """Welford update with a batch `obs [..., D]` (any leading dims)."""
  return running_statistics.update(state, obs)


def normalize(state, obs, clip: float):
  return running_statistics.normalize(obs, state, max_abs_value=clip)


# --- GAE -----------------------------------------------------------------------------------------

def gae(rewards, values, next_values, dones, truncations, gamma: float, lam: float):
  """Generalised advantage estimation over a rollout with auto-reset.

  Args:
    rewards, values, dones, truncations: `[T, E]`. `values[t] = V(s_t)`.
    next_values: `[T, E]`, `V(s'_t)` of the true successor (the pre-reset final state when the
      episode ended at t), so a time-out bootstraps from its own final state.
    dones: 1 where the episode ended at t (termination or time-out); truncations: 1 on time-out.
  Returns:
    (advantages, returns) `[T, E]`; returns = advantages + values (the value targets).

  δ_t = r_t + γ(1 − term_t)V(s'_t) − V(s_t) with term = done ∧ ¬truncation (a time-out is not
  terminal); A_t = δ_t + γλ(1 − done_t)A_{t+1} (no credit across an episode boundary).
  """
  chex.assert_equal_shape([rewards, values, next_values, dones, truncations])
  term = dones * (1.0 - truncations)
  deltas = rewards + gamma * (1.0 - term) * next_values - values
  cont = gamma * lam * (1.0 - dones)

  def body(acc, x):
    delta, c = x
    acc = delta + c * acc
    return acc, acc

  _, adv = jax.lax.scan(body, jnp.zeros_like(rewards[0]), (deltas, cont), reverse=True)
  return adv, adv + values


def standardize(x, eps: float = 1e-8):
  return (x - jnp.mean(x)) / (jnp.std(x) + eps)


# --- losses --------------------------------------------------------------------------------------

class Batch(NamedTuple):
  """One minibatch, flat `[B, ...]`."""
  obs: jax.Array          # [B, D] raw env observation
  skill: jax.Array        # [B] int
  u: jax.Array            # [B, A] pre-squash action sample
  log_prob: jax.Array     # [B] behaviour log-density of u
  mean: jax.Array         # [B, A] behaviour mean (for the KL)
  log_std: jax.Array      # [B, A] behaviour log-std
  advantage: jax.Array    # [B] mixed, normalised advantage
  returns: jax.Array      # [B, 2] value targets (extrinsic, intrinsic)
  values: jax.Array       # [B, 2] rollout values (value clipping)


def ppo_loss(params, normalizer, batch: Batch, actor, critic, num_skills: int, clip_eps: float,
             value_clip: float, entropy_coef: float, value_coef: float, obs_clip: float,
             action_dist: str = "tanh"):
  """Clipped surrogate + (clipped) value loss − entropy bonus. Returns (loss, metrics)."""
  x = networks.policy_input(normalize(normalizer, batch.obs, obs_clip), batch.skill, num_skills)
  mean, log_std = actor.apply(params["actor"], x)
  log_std = jnp.broadcast_to(log_std, mean.shape)
  log_prob = nets.gaussian_log_prob(batch.u, mean, log_std)
  ratio = jnp.exp(log_prob - batch.log_prob)
  adv = batch.advantage
  policy_loss = -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - clip_eps, 1 + clip_eps) * adv))

  values = critic.apply(params["critic"], x)
  v_loss = (values - batch.returns) ** 2
  if value_clip > 0:
    v_clipped = batch.values + jnp.clip(values - batch.values, -value_clip, value_clip)
    v_loss = jnp.maximum(v_loss, (v_clipped - batch.returns) ** 2)
  value_loss = 0.5 * jnp.mean(jnp.sum(v_loss, axis=-1))
  # The behaviour noise of each sample, reused as the reparameterised sample of the entropy.
  noise = jax.lax.stop_gradient((batch.u - batch.mean) * jnp.exp(-batch.log_std))
  entropy = jnp.mean(networks.entropy(mean, log_std, noise, action_dist))
  kl = jnp.mean(networks.gaussian_kl(batch.mean, batch.log_std, mean, log_std))
  loss = policy_loss + value_coef * value_loss - entropy_coef * entropy
  metrics = dict(policy_loss=policy_loss, value_loss=value_loss, entropy=entropy, kl=kl,
                 clip_frac=jnp.mean((jnp.abs(ratio - 1) > clip_eps).astype(jnp.float32)))
  return loss, metrics


def adapt_lr(lr, kl, desired_kl: float, lo: float, hi: float):
  """rsl_rl's KL-adaptive step size: ÷1.5 when KL > 2·target, ×1.5 when KL < target/2.

  Not brax's `ppo.optimizer.adaptive_kl_learning_rate`: that one skips the increase when KL ≤ 0,
  which the first minibatch of every iteration measures (the policy has not moved yet), so it
  trains differently from rsl_rl, whose lab config DOMINO's hyper-parameters come from."""
  lr = jnp.where(kl > 2.0 * desired_kl, lr / 1.5, jnp.where(kl < 0.5 * desired_kl, lr * 1.5, lr))
  return jnp.clip(lr, lo, hi)
