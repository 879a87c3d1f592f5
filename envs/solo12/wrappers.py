"""Batching and auto-reset for trainers (PPO, DOMINO) that want a vectorised, self-resetting env.

Use `wrap_for_training` instead of `brax.envs.training.wrap`: our env already counts `info["steps"]` and sets
`info["truncation"]`, and brax's EpisodeWrapper would add its own count on top (episodes of half length). The
signature matches what `brax.training.agents.ppo.train(wrap_env_fn=...)` calls.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.envs.base import Env, State, Wrapper


class VmapAutoReset(Wrapper):
  """Vmaps the env; an env that is done restarts from the first state of its episode slot.

  Like brax's AutoResetWrapper, the restart state is the env's first reset state (so command and domain
  randomisation stay fixed per slot), but the *whole* state is restored (info included: lag buffer, last action,
  step counter), not only pipeline_state and obs. `done`, `reward`, `metrics` and `info["truncation"]` of the step
  that ended the episode are kept, as trainers need them (and `info["steps"]` until the next step, as in brax).
  The noise key keeps advancing. Also keeps brax's `info["episode_metrics"]` / `info["episode_done"]` (running
  episode sums), which brax PPO's unroll reads.
  """

  def reset(self, rng: jax.Array) -> State:
    state = jax.vmap(self.env.reset)(rng)
    state.info["first_state"] = _strip(state)
    # brax PPO reads these (as its EpisodeWrapper writes them): running sums of the current episode
    zero = jnp.zeros_like(state.reward)
    state.info["episode_done"] = zero
    state.info["episode_metrics"] = {"sum_reward": zero, "length": zero, **{k: zero for k in state.metrics}}
    return state

  def step(self, state: State, action: jax.Array) -> State:
    first = state.info["first_state"]
    inner = state.replace(info={k: v for k, v in state.info.items() if k not in _WRAPPER_KEYS})
    # the step counter of an episode that just ended is shown for one step (brax's eval reads it), then zeroed here
    inner.info["steps"] = jnp.where(state.done > 0, jnp.zeros_like(state.info["steps"]), state.info["steps"])
    nstate = jax.vmap(self.env.step)(inner, action)
    done = nstate.done
    keep = 1.0 - state.info["episode_done"]
    episode_metrics = {k: v * keep for k, v in state.info["episode_metrics"].items()}
    episode_metrics["sum_reward"] += nstate.reward
    episode_metrics["length"] += 1.0
    for k, v in nstate.metrics.items():
      episode_metrics[k] += v

    def where_done(x, y):
      d = jnp.reshape(done, done.shape + (1,) * (x.ndim - done.ndim)) > 0
      return jnp.where(d, x, y)

    restored = jax.tree.map(where_done, first, _strip(nstate).replace(
        info={k: nstate.info[k] for k in first.info}))
    info = dict(nstate.info)  # keys that outer wrappers keep (e.g. brax's eval metrics) pass through
    info.update({k: v for k, v in restored.info.items() if k not in ("truncation", "rng", "steps")})
    info["first_state"] = first
    info["episode_done"] = done
    info["episode_metrics"] = episode_metrics
    return nstate.replace(pipeline_state=restored.pipeline_state, obs=restored.obs, info=info)


_WRAPPER_KEYS = ("first_state", "episode_done", "episode_metrics")


def _strip(state: State) -> State:
  """The part of a state that is restored on reset (reward/done/metrics are zeros there anyway)."""
  return State(pipeline_state=state.pipeline_state, obs=state.obs, reward=jnp.zeros_like(state.reward),
               done=jnp.zeros_like(state.done), metrics={},
               info={k: v for k, v in state.info.items() if k not in _WRAPPER_KEYS})


def wrap_for_training(env: Env, episode_length: int | None = None, action_repeat: int = 1,
                      randomization_fn: Callable[..., Any] | None = None) -> Wrapper:
  """Vmapped, auto-resetting env for brax PPO's `wrap_env_fn` (episode length comes from the env's config)."""
  del episode_length  # the env's own config.episode_length decides time-outs
  if action_repeat != 1:
    raise ValueError("wrap_for_training: action_repeat must be 1 (the env already runs 4 physics steps per step)")
  if randomization_fn is not None:
    raise ValueError("wrap_for_training: domain randomisation is inside the env (LocomotionConfig.randomize)")
  return VmapAutoReset(env)
