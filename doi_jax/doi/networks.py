"""Networks (flax.linen). Every module documents the shapes it maps.

Skill-indexed families (one value net per skill, M discriminators of the DISDAIN ensemble)
are `nn.vmap`ped modules: parameters carry a leading axis and the members are initialised
independently (`split_rngs`), so a family is one fused computation on the device.
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import optax
from flax import struct
import jax
import jax.numpy as jnp

# SMODICE's clamps for the tanh-Gaussian policy (pre-tanh mean, log-std) and for atanh.
MEAN_CLAMP = 7.24
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
ATANH_CLIP = 1.0 - 1e-6

_ACTIVATIONS = {"relu": nn.relu, "tanh": nn.tanh, "elu": nn.elu}


class MLP(nn.Module):
  """[..., in] -> [..., out]; `hidden=()` is a single linear layer (a table on one-hot inputs)."""
  hidden: Sequence[int]
  out: int
  activation: str = "relu"

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    act = _ACTIVATIONS[self.activation]
    for h in self.hidden:
      x = act(nn.Dense(h)(x))
    return nn.Dense(self.out)(x)


class SkillValues(nn.Module):
  """V_z(s) for every skill: obs [..., D] -> [Z, ...], one independent MLP per skill."""
  num_skills: int
  hidden: Sequence[int]

  @nn.compact
  def __call__(self, obs: jax.Array) -> jax.Array:
    family = nn.vmap(MLP, variable_axes={"params": 0}, split_rngs={"params": True},
                     in_axes=None, out_axes=0, axis_size=self.num_skills)
    return family(tuple(self.hidden), 1, "relu", name="values")(obs)[..., 0]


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


def tanh_gaussian_log_prob(mean: jax.Array, log_std: jax.Array, actions: jax.Array) -> jax.Array:
  """log π(a) of a tanh-squashed Gaussian, Jacobian included: [..., A] x3 -> [...]."""
  a = jnp.clip(actions, -ATANH_CLIP, ATANH_CLIP)
  u = jnp.arctanh(a)
  z = (u - mean) * jnp.exp(-log_std)
  gauss = -0.5 * z * z - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
  # log(1 - tanh(u)^2) in the overflow-free form 2(log 2 - u - softplus(-2u)).
  log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
  return jnp.sum(gauss - log_det, axis=-1)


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
    family = nn.vmap(MLP, variable_axes={"params": 0}, split_rngs={"params": True},
                     in_axes=None, out_axes=0, axis_size=self.num_members)
    return family(tuple(self.hidden), self.num_skills, "relu", name="members")(x)


class Learner(struct.PyTreeNode):
  """Parameters of one network (family) and their optimiser state; the optimiser is static."""
  params: Any
  opt_state: Any


def init_learner(params: Any, tx: optax.GradientTransformation) -> Learner:
  return Learner(params=params, opt_state=tx.init(params))


def gradient_step(learner: Learner, tx: optax.GradientTransformation, loss_fn, *args):
  """One optimiser step on `loss_fn(params, *args) -> (loss, aux)`; returns (learner, loss, aux)."""
  (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(learner.params, *args)
  updates, opt_state = tx.update(grads, learner.opt_state, learner.params)
  return Learner(optax.apply_updates(learner.params, updates), opt_state), loss, aux
