"""Skill-conditioned actor and critic (flax.linen) and the action distribution.

The inputs are the normalised env observation with the one-hot skill appended. Actor and
critic are separate MLPs (lab config: 512-256-128 ELU). The critic has two heads: the value of
the extrinsic (task) reward and of the intrinsic (diversity) reward, which are mixed only in
the advantages (DOMINO keeps them apart because their scales differ). The MLP, the Gaussian
log-density and the tanh log-Jacobian are the shared ones of `doi_jax/nets.py`.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from doi_jax.nets import MLP, tanh_log_det_jacobian


class Actor(nn.Module):
  """`x [..., D+K] -> (mean [..., A], log_std [A])`; state-independent log-std (rsl_rl)."""
  hidden_sizes: Sequence[int]
  action_size: int
  activation: str = "elu"
  init_std: float = 1.0

  @nn.compact
  def __call__(self, x):
    # Small last layer: the initial policy is centred on the default pose.
    mean = MLP(self.hidden_sizes, self.action_size, self.activation, out_scale=0.01)(x)
    log_std = self.param("log_std", nn.initializers.constant(jnp.log(self.init_std)), (self.action_size,))
    return mean, log_std


class Critic(nn.Module):
  """`x [..., D+K] -> values [..., 2]` (extrinsic, intrinsic)."""
  hidden_sizes: Sequence[int]
  activation: str = "elu"

  @nn.compact
  def __call__(self, x):
    return MLP(self.hidden_sizes, 2, self.activation, out_scale=1.0)(x)


def policy_input(obs_norm, skill, num_skills: int):
  """Normalised obs `[..., D]` and integer skill (broadcasting to obs's leading dims) -> `[..., D+K]`."""
  onehot = jax.nn.one_hot(skill, num_skills, dtype=obs_norm.dtype)
  onehot = jnp.broadcast_to(onehot, obs_norm.shape[:-1] + (num_skills,))
  return jnp.concatenate([obs_norm, onehot], axis=-1)


# --- action distribution ------------------------------------------------------------------------
# Both kinds sample a pre-squash Gaussian u ~ N(mean, std). PPO's ratio uses the Gaussian density
# of u: the tanh Jacobian is the same under the old and the new policy and cancels in the ratio.
# The env (and the dataset) gets a = tanh(u) or clip(u, -1, 1), always in [-1, 1].


def gaussian_entropy(log_std):
  """Entropy of the pre-squash Gaussian (summed over A); used as the entropy bonus."""
  return jnp.sum(log_std + 0.5 * jnp.log(2.0 * jnp.pi * jnp.e), axis=-1)


def entropy(mean, log_std, noise, kind: str):
  """Entropy bonus of the action distribution, `[...]`.

  Gaussian entropy, plus for tanh the expected log-Jacobian at a reparameterised sample
  `u = mean + std·noise` (Brax's estimate): the pre-squash entropy alone grows without bound
  by saturating the actions at ±1; the Jacobian term makes saturation cost entropy.
  """
  h = gaussian_entropy(log_std)
  if kind == "tanh":
    h = h + tanh_log_det_jacobian(mean + jnp.exp(log_std) * noise)
  return h


def gaussian_kl(mean_old, log_std_old, mean_new, log_std_new):
  """KL(old || new) of diagonal Gaussians, summed over A (adaptive step size)."""
  var_old, var_new = jnp.exp(2 * log_std_old), jnp.exp(2 * log_std_new)
  return jnp.sum(log_std_new - log_std_old + (var_old + (mean_old - mean_new) ** 2) / (2 * var_new) - 0.5,
                 axis=-1)


def squash(u, kind: str):
  """Pre-squash sample -> env action in [-1, 1]."""
  if kind == "tanh":
    return jnp.tanh(u)
  if kind == "clip":
    return jnp.clip(u, -1.0, 1.0)
  raise ValueError(f"action_dist must be 'tanh' or 'clip', got {kind!r}")
