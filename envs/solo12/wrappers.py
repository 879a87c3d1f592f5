"""Batching and auto-reset for trainers (PPO, DOMINO) that want a vectorised, self-resetting env.

Use `wrap_for_training` instead of `brax.envs.training.wrap`: our env already counts `info["steps"]` and sets
`info["truncation"]`, and brax's EpisodeWrapper would add its own count on top (episodes of half length). The
signature matches what `brax.training.agents.ppo.train(wrap_env_fn=...)` calls.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper


class VmapAutoReset(Wrapper):
  """Vmaps the env; an env that is done restarts from the first state of its episode slot.

  Like brax's AutoResetWrapper, the restart state is the env's first reset state (so command and domain
  randomisation stay fixed per slot), but the *whole* state is restored (info included: lag buffer, last action,
  step counter), not only pipeline_state and obs. `done`, `reward`, `metrics` and `info["truncation"]` of the step
  that ended the episode are kept, as trainers need them. The noise key keeps advancing.
  """

  def reset(self, rng: jax.Array) -> State:
    state = jax.vmap(self.env.reset)(rng)
    state.info["first_state"] = _strip(state)
    return state

  def step(self, state: State, action: jax.Array) -> State:
    first = state.info["first_state"]
    inner = state.replace(info={k: v for k, v in state.info.items() if k != "first_state"})
    nstate = jax.vmap(self.env.step)(inner, action)
    done = nstate.done

    def where_done(x, y):
      d = jnp.reshape(done, done.shape + (1,) * (x.ndim - done.ndim)) > 0
      return jnp.where(d, x, y)

    restored = jax.tree.map(where_done, first, _strip(nstate))
    info = dict(restored.info)
    info["truncation"] = nstate.info["truncation"]
    info["rng"] = nstate.info["rng"]
    info["first_state"] = first
    return nstate.replace(pipeline_state=restored.pipeline_state, obs=restored.obs, info=info)


def _strip(state: State) -> State:
  """The part of a state that is restored on reset (reward/done/metrics are zeros there anyway)."""
  return State(pipeline_state=state.pipeline_state, obs=state.obs, reward=jnp.zeros_like(state.reward),
               done=jnp.zeros_like(state.done), metrics={},
               info={k: v for k, v in state.info.items() if k != "first_state"})


def wrap_for_training(env: Env, episode_length: int | None = None, action_repeat: int = 1,
                      randomization_fn: Callable[..., Any] | None = None) -> Wrapper:
  """Vmapped, auto-resetting env for brax PPO's `wrap_env_fn` (episode length comes from the env's config)."""
  del episode_length  # the env's own config.episode_length decides time-outs
  if action_repeat != 1:
    raise ValueError("wrap_for_training: action_repeat must be 1 (the env already runs 4 physics steps per step)")
  if randomization_fn is not None:
    raise ValueError("wrap_for_training: domain randomisation is inside the env (LocomotionConfig.randomize)")
  return VmapAutoReset(env)
