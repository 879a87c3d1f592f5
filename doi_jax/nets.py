"""The network and gradient pieces that DOI (`doi/`) and the DOMINO collector (`domino/`) share.

  MLP, ACTIVATIONS          one flax.linen MLP for every network of both (as brax/training/networks.py)
  gaussian_log_prob, ...    the diagonal Gaussian density and the tanh log-Jacobian
  Learner, gradient_step    parameters + optimiser state, and one optimiser step on a loss

Brax's `gradients.gradient_update_fn` is not used for the step: it calls `optimizer.update`
without the parameters (which optimisers with weight decay need) and returns a flat tuple;
`gradient_step` is the same three lines on a `Learner`.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

ACTIVATIONS: dict[str, Callable] = {"relu": nn.relu, "tanh": nn.tanh, "elu": nn.elu, "swish": nn.swish}

# atanh of an action is taken at most at ±(1 − 1e-6) (SMODICE's clamp).
ATANH_CLIP = 1.0 - 1e-6


class MLP(nn.Module):
  """[..., in] -> [..., out]; `hidden=()` is a single linear layer (a table on one-hot inputs).

  `out_scale=None`: flax's default initialisation (LeCun normal) on every layer. A number:
  orthogonal initialisation with gain √2 on the hidden layers and `out_scale` on the last (PPO's).
  The layers are `Dense_0 … Dense_n` under the module's name (the checkpoints' parameter paths).
  """
  hidden: Sequence[int]
  out: int
  activation: str = "relu"
  out_scale: float | None = None
  zero_out: bool = False
  """The last layer's kernel starts at zero (its bias is zero anyway): the MLP starts as the constant 0."""

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    act = ACTIVATIONS[self.activation]
    if self.out_scale is None:
      hidden_init = out_init = nn.linear.default_kernel_init
    else:
      hidden_init = nn.initializers.orthogonal(jnp.sqrt(2.0))
      out_init = nn.initializers.orthogonal(self.out_scale)
    for h in self.hidden:
      x = act(nn.Dense(h, kernel_init=hidden_init)(x))
    return nn.Dense(self.out, kernel_init=nn.initializers.zeros if self.zero_out else out_init)(x)


def mlp_family(num: int, hidden: Sequence[int], out: int, activation: str, name: str,
               zero_out: bool = False) -> nn.Module:
  """`num` independently initialised MLPs as one `nn.vmap`ped module: x [..., in] -> [num, ..., out].

  Parameters carry a leading axis of size `num`; call it inside a parent's `nn.compact` method.
  """
  family = nn.vmap(MLP, variable_axes={"params": 0}, split_rngs={"params": True},
                   in_axes=None, out_axes=0, axis_size=num)
  return family(tuple(hidden), out, activation, zero_out=zero_out, name=name)


# --- densities -----------------------------------------------------------------------------------

def _gaussian_log_density(u, mean, log_std):
  z = (u - mean) * jnp.exp(-log_std)
  return -0.5 * z * z - log_std - 0.5 * jnp.log(2.0 * jnp.pi)


def _tanh_log_det(u):
  # log(1 - tanh(u)^2) in the overflow-free form 2(log 2 - u - softplus(-2u)).
  return 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def gaussian_log_prob(u, mean, log_std):
  """Diagonal Gaussian log-density of `u [..., A]`, summed over A."""
  return jnp.sum(_gaussian_log_density(u, mean, log_std), axis=-1)


def tanh_log_det_jacobian(u):
  """`Σ log(1 − tanh(u)²)` over the last axis, computed stably."""
  return jnp.sum(_tanh_log_det(u), axis=-1)


def tanh_gaussian_log_prob(mean: jax.Array, log_std: jax.Array, actions: jax.Array) -> jax.Array:
  """log π(a) of a tanh-squashed Gaussian, Jacobian included: [..., A] x3 -> [...]."""
  u = jnp.arctanh(jnp.clip(actions, -ATANH_CLIP, ATANH_CLIP))
  return jnp.sum(_gaussian_log_density(u, mean, log_std) - _tanh_log_det(u), axis=-1)


# --- optimisation --------------------------------------------------------------------------------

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
