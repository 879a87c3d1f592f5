"""The networks of off-DADS: a skill-conditioned SAC actor and twin critics, and the skill dynamics q(Δs | s, z).

Shapes: B = batch, D = observation size, A = action size, Z = skill size, S = skill-space size (len(skill_space)),
C = mixture components.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from doi_jax import nets

LOG_STD_RANGE = (-5.0, 2.0)
"""The actor's log-std is squashed into this range (SAC's usual bounds)."""


class Actor(nn.Module):
  """(obs [B, D], skill [B, Z]) -> (mean [B, A], log_std [B, A]) of a tanh-squashed Gaussian."""
  hidden: Sequence[int]
  action_size: int

  @nn.compact
  def __call__(self, obs, skill):
    out = nets.MLP(tuple(self.hidden), 2 * self.action_size, "relu", name="mlp")(jnp.concatenate([obs, skill], -1))
    mean, raw = jnp.split(out, 2, axis=-1)
    lo, hi = LOG_STD_RANGE
    return mean, lo + 0.5 * (hi - lo) * (jnp.tanh(raw) + 1.0)


class TwinCritic(nn.Module):
  """(obs [B, D], skill [B, Z], action [B, A]) -> Q [2, B] (two independently initialised critics)."""
  hidden: Sequence[int]

  @nn.compact
  def __call__(self, obs, skill, action):
    x = jnp.concatenate([obs, skill, action], -1)
    return nets.mlp_family(2, self.hidden, 1, "relu", name="q")(x)[..., 0]


class SkillDynamics(nn.Module):
  """(normalised s [B, S], skill [B, Z]) -> (mixture logits [B, C], component means [B, C, S]) of the normalised Δs.

  Each component is a Gaussian with unit variance on the normalised Δs (DADS's fixed-variance mixture of experts)."""
  hidden: Sequence[int]
  num_components: int
  out_size: int

  @nn.compact
  def __call__(self, s, skill):
    h = jnp.concatenate([s, skill], -1)
    for i, width in enumerate(self.hidden):
      h = nn.relu(nn.Dense(width, name=f"hidden_{i}")(h))
    logits = nn.Dense(self.num_components, name="logits")(h)
    means = nn.Dense(self.num_components * self.out_size, name="means")(h)
    return logits, means.reshape(means.shape[:-1] + (self.num_components, self.out_size))


def sample_pre_tanh(actor: Actor, params, obs, skill, key):
  """A tanh-Gaussian sample before the squash, u [B, A] (the action is tanh(u)), and log π(tanh(u)) [B]."""
  mean, log_std = actor.apply(params, obs, skill)
  u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
  return u, nets.gaussian_log_prob(u, mean, log_std) - nets.tanh_log_det_jacobian(u)


def sample_action(actor: Actor, params, obs, skill, key):
  """A tanh-Gaussian sample and its log-probability (Jacobian included): ([B, A] in (-1, 1), [B])."""
  u, log_prob = sample_pre_tanh(actor, params, obs, skill, key)
  return jnp.tanh(u), log_prob


def pre_tanh_log_prob(actor: Actor, params, obs, skill, u):
  """log π(tanh(u) | obs, skill) [B] of pre-squash samples u [B, A]. Taken on u rather than on the action, because
  tanh(u) rounds to ±1 in float32 for |u| ≳ 9 and atanh cannot give u back there."""
  mean, log_std = actor.apply(params, obs, skill)
  return nets.gaussian_log_prob(u, mean, log_std) - nets.tanh_log_det_jacobian(u)


def deterministic_action(actor: Actor, params, obs, skill):
  """tanh(mean) [B, A]: how a learnt skill is run."""
  return jnp.tanh(actor.apply(params, obs, skill)[0])
