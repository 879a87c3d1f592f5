"""DOI's networks (flax.linen), built from the shared MLP of `doi_jax/nets.py` (which also holds
the tanh-Gaussian log-probability and `gradient_step`). Every module documents the shapes it maps.

Skill-indexed families (one value net per skill, M discriminators of the DISDAIN ensemble)
are `nn.vmap`ped modules (`nets.mlp_family`): parameters carry a leading axis and the members are initialised
independently (`split_rngs`), so a family is one fused computation on the device.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from doi_jax.nets import MLP, mlp_family

# SMODICE's clamps for the tanh-Gaussian policy (pre-tanh mean, log-std); atanh's is in nets.py.
MEAN_CLAMP = 7.24
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class SkillValues(nn.Module):
  """V_z(s) for every skill: obs [..., D] -> [Z, ...], one independent MLP per skill (`zero_init`: each starts as
  V_z ≡ 0)."""
  num_skills: int
  hidden: Sequence[int]
  zero_init: bool = False

  @nn.compact
  def __call__(self, obs: jax.Array) -> jax.Array:
    return mlp_family(self.num_skills, self.hidden, 1, "relu", name="values", zero_out=self.zero_init)(obs)[..., 0]


class TanhGaussianPolicy(nn.Module):
  """π(a|s,z): obs [..., D], skill one-hot [..., Z] -> (mean, log_std) each [..., A] (pre-tanh).

  The skill enters as a one-hot input (as in the data collector); the SMODICE expert is the
  same module with one skill.
  """
  act_dim: int
  hidden: Sequence[int]

  @nn.compact
  def __call__(self, obs: jax.Array, skill_onehot: jax.Array) -> tuple[jax.Array, jax.Array]:
    x = jnp.concatenate([obs, skill_onehot.astype(obs.dtype)], axis=-1)
    out = MLP(tuple(self.hidden), 2 * self.act_dim, "relu", name="trunk")(x)
    mean, log_std = jnp.split(out, 2, axis=-1)
    return (jnp.clip(mean, -MEAN_CLAMP, MEAN_CLAMP),
            jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX))


def tanh_gaussian_sample(mean: jax.Array, log_std: jax.Array, key: jax.Array | None) -> jax.Array:
  """An action in (-1, 1): tanh(mean) when `key` is None (deterministic), else a sample."""
  if key is None:
    return jnp.tanh(mean)
  return jnp.tanh(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype))


class Classifier(nn.Module):
  """Expert-vs-offline state classifier: Π(s) [..., P] -> logit [...] (SMODICE: tanh MLP)."""
  hidden: Sequence[int]

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    return MLP(tuple(self.hidden), 1, "tanh", name="net")(x)[..., 0]


class DiscriminatorEnsemble(nn.Module):
  """M skill discriminators q_i(z|Π(s)): Π(s) [..., P] -> logits [M, ..., Z], independent inits."""
  num_members: int
  num_skills: int
  hidden: Sequence[int]

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    return mlp_family(self.num_members, self.hidden, self.num_skills, "relu", name="members")(x)
