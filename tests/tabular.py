"""Phase 1 with a tabular value function, for the tests that check it against exact answers."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from doi_jax.doi import dice
from doi_jax.doi.networks import SkillValues
from doi_jax.nets import init_learner


def phase1_log_ratios(eye: np.ndarray, s: np.ndarray, s2: np.ndarray, init: np.ndarray, reward: np.ndarray, *,
                      gamma: float, clip: float, steps: int, seed: int = 0) -> np.ndarray:
  """log η [Z, N] of Phase 1 (the KL dual) on rows s → s2 of one-hot states `eye`, V_z a linear layer on them.

  `init` indexes the rows' start states, `reward` is [Z, N]; full-batch Adam with a cosine decay from 0.1."""
  net = SkillValues(reward.shape[0], hidden=())
  tx = optax.adam(optax.cosine_decay_schedule(0.1, steps, alpha=1e-3))
  batch = dict(obs=jnp.asarray(eye[s]), next_obs=jnp.asarray(eye[s2]), not_terminal=jnp.ones(len(s)),
               init_obs=jnp.asarray(eye[init]), reward=jnp.asarray(reward, jnp.float32))
  step = dice.make_step(net.apply, tx, gamma)

  @jax.jit
  def run(key):
    learner = init_learner(net.init(key, batch["obs"][:1]), tx)
    learner, _ = jax.lax.scan(lambda l, _: (step(l, batch, None)[0], None), learner, None, length=steps)
    _, (e, _) = dice.dual_loss(learner.params, net.apply, batch, gamma)
    return dice.log_ratios(e, clip)
  return np.asarray(run(jax.random.PRNGKey(seed)), np.float64)
