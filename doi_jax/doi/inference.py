"""Inference functions of trained DOI policies: pure JAX `(obs, ...) -> action` from parameters and the observation
statistics, next to the networks (cf. brax's `make_inference_fn`).

    act = make_inference_fn(policy_params, obs_mean, obs_std, act_dim=A, hidden=cfg.policy_hidden,
                            num_skills=cfg.num_skills)
    act(obs [..., D], eps_index, skill, key=None) -> actions [..., A] in (-1, 1)

`policy_params` are the skill-conditioned policies of a sweep, stacked on a leading [E] axis (one per ε or fixed σ,
as in a `doi train` checkpoint: `tree["doi"].policy.params`); `eps_index` picks one, `skill` (an int or an int
array broadcasting against obs[..., 0]) the skill z. `key=None` acts deterministically (tanh of the mean), a key
samples. `make_expert_inference_fn` is the same for the SMODICE expert π_E (one skill, no sweep axis). Both jit,
vmap and grad like any JAX function; they read nothing but their arguments and what they close over.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from doi_jax.doi.networks import TanhGaussianPolicy, tanh_gaussian_sample


def policy_network(act_dim: int, hidden: Sequence[int]) -> TanhGaussianPolicy:
  """π(a|s,z) of `doi train` (and π_E, with one skill): the module the trainer builds from `policy_hidden`."""
  return TanhGaussianPolicy(act_dim, tuple(hidden))


def make_inference_fn(policy_params: Any, obs_mean, obs_std, *, act_dim: int, hidden: Sequence[int],
                      num_skills: int) -> Callable:
  """`(obs [..., D], eps_index, skill, key=None) -> actions [..., A]` of the sweep's skill policies."""
  net = policy_network(act_dim, hidden)
  mean, std = jnp.asarray(obs_mean, jnp.float32), jnp.asarray(obs_std, jnp.float32)

  num_entries = int(jax.tree.leaves(policy_params)[0].shape[0])

  def policy_apply(obs, eps_index, skill, key=None):
    # Out-of-range indices would be clamped (eps_index) or give a zero one-hot (skill) without a word: refused
    # where they are concrete (Python, NumPy or JAX integers and integer arrays; traced values, under jit or vmap,
    # cannot be checked).
    for name, v, n in (("eps_index", eps_index, num_entries), ("skill", skill, num_skills)):
      _check_index(name, v, n)
    obs = jnp.asarray(obs, jnp.float32)
    params = jax.tree.map(lambda x: x[eps_index], policy_params)
    onehot = jnp.broadcast_to(jax.nn.one_hot(skill, num_skills, dtype=obs.dtype), obs.shape[:-1] + (num_skills,))
    m, s = net.apply(params, (obs - mean) / std, onehot)
    return tanh_gaussian_sample(m, s, key)

  return policy_apply


def _check_index(name: str, v: Any, n: int) -> None:
  """IndexError unless every value of the concrete integer (array) `v` lies in [0, n); traced values pass."""
  if isinstance(v, jax.core.Tracer):
    return
  if isinstance(v, (int, np.integer)):
    bad = None if 0 <= int(v) < n else int(v)
  elif isinstance(v, (np.ndarray, jax.Array)) and np.issubdtype(v.dtype, np.integer):
    a = np.asarray(v)
    out = (a < 0) | (a >= n)
    bad = int(a[out].flat[0]) if out.any() else None
  else:
    return
  if bad is not None:
    raise IndexError(f"policy_apply: {name} {bad} out of range: the run has {n} (0 … {n - 1})")


def make_expert_inference_fn(expert_params: Any, obs_mean, obs_std, *, act_dim: int,
                             hidden: Sequence[int]) -> Callable:
  """`(obs [..., D], key=None) -> actions [..., A]` of the SMODICE expert π_E."""
  net = policy_network(act_dim, hidden)
  mean, std = jnp.asarray(obs_mean, jnp.float32), jnp.asarray(obs_std, jnp.float32)

  def expert_apply(obs, key=None):
    obs = jnp.asarray(obs, jnp.float32)
    m, s = net.apply(expert_params, (obs - mean) / std, jnp.ones(obs.shape[:-1] + (1,), obs.dtype))
    return tanh_gaussian_sample(m, s, key)

  return expert_apply
