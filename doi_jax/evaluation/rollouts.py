"""The MJX Monte Carlo of `doi eval`: the env that reproduces the data (`make_env`), every (ε, skill) policy and the
SMODICE expert as one batched actor (`policy_table`), and one jitted `lax.scan` rollout over policies × episodes
(`make_rollout`). JAX and the envs are imported inside the functions: an offline-only evaluation never loads them."""

from __future__ import annotations

from typing import Callable

from doi_jax import metrics
from doi_jax.errors import UserError


def make_rollout(env, act_fn: Callable, num_policies: int, episodes: int, num_steps: int, gamma: float):
  """One jitted `key -> summaries` that runs `num_policies × episodes` episodes of `num_steps` in one `lax.scan`.

  `act_fn(obs [P·B, D], key) -> actions [P·B, A]` acts for every env at once, rows grouped by policy (policy p owns
  rows p·B … p·B + B − 1); `key` is a fresh PRNG key each step (for sampled actions). The env has no auto-reset: an
  episode that is done is frozen (its state stops changing), and every statistic is masked by `alive` from then on.
  Returns per-episode arrays `[P, B, ...]`: return, length, vel_err, base_height, fell, success, psi `[P, B, F]`,
  and qpos `[P, T, nq]` of episode 0 of each policy (for the videos).
  """
  import jax
  import jax.numpy as jnp

  p_count, b_count = num_policies, episodes

  def rollout(key):
    keys = jax.random.split(key, p_count * b_count)
    k_act = jax.random.fold_in(key, 1)
    state = jax.vmap(env.reset)(keys)

    def step(state, k):
      action = act_fn(state.obs, k)
      nxt = jax.vmap(env.step)(state, action)
      finished = state.done > 0
      # Freeze finished episodes: the env keeps stepping a fallen robot (no auto-reset), which could go non-finite.
      nxt = jax.tree.map(lambda n, o: jnp.where(finished.reshape(finished.shape + (1,) * (n.ndim - 1)), o, n),
                         nxt, state)
      rec = {
          "phi": state.info["phi"],
          "done": nxt.done,
          "reward": nxt.reward,
          "fell": nxt.done * (1.0 - nxt.info["truncation"]),
          "vel_err": jnp.abs(nxt.info["projection"][:, 0] - nxt.info["command"][:, 0]),
          "base_height": nxt.info["base_height"],
          "success": nxt.info["obstacle_success"],
          "qpos": state.info["qpos"].reshape(p_count, b_count, -1)[:, 0],
      }
      return nxt, rec

    _, tr = jax.lax.scan(step, state, jax.random.split(k_act, num_steps))
    alive = metrics.alive_mask(tr["done"])  # [T, PB]
    out = {
        "return": jnp.sum(alive * tr["reward"], axis=0),
        "length": jnp.sum(alive, axis=0),
        "vel_err": metrics.masked_time_mean(tr["vel_err"], alive),
        "base_height": metrics.masked_time_mean(tr["base_height"], alive),
        "fell": (jnp.sum(alive * tr["fell"], axis=0) > 0).astype(jnp.float32),
        "success": jnp.max(alive * tr["success"], axis=0),
        "psi": metrics.successor_representation(tr["phi"], tr["done"], gamma),
    }
    out = {k: v.reshape((p_count, b_count) + v.shape[1:]) for k, v in out.items()}
    out["qpos"] = jnp.swapaxes(tr["qpos"], 0, 1)
    return out

  return jax.jit(rollout)


def policy_table(trained, episodes: int) -> tuple[Callable, int]:
  """`act_fn(obs [P·B, D]) -> actions [P·B, A]` for all DOI (ε, skill) policies (policy p = e·Z + z) and the SMODICE
  expert (p = E·Z), each acting on its own B = `episodes` rows. Deterministic actions (tanh of the mean).

  The DOI policies are evaluated as one batched network per ε (vmap over ε, skills as a [Z, B] one-hot grid), not per
  env: a per-env gather of the parameters would copy the network P·B times every step.
  """
  import jax
  import jax.numpy as jnp
  e_count, z_count, b = len(trained.epsilons), int(trained.num_skills), int(episodes)
  p_count = e_count * z_count + 1
  skills = jnp.broadcast_to(jnp.arange(z_count)[:, None], (z_count, b))

  def act(obs, key=None):
    del key  # deterministic
    o = obs.reshape((p_count, b) + obs.shape[1:])
    doi = o[:-1].reshape((e_count, z_count, b) + obs.shape[1:])
    a_doi = jax.vmap(lambda oe, e: trained.policy_apply(oe, e, skills))(doi, jnp.arange(e_count))
    a_exp = trained.expert_apply(o[-1])
    return jnp.concatenate([a_doi.reshape((-1,) + a_doi.shape[3:]), a_exp], axis=0)

  return act, p_count


def make_env(name: str, settings: dict, episode_length: int, obstacle_height: float | None = None):
  """`envs.make(name)` with `settings` (see `inputs.env_settings`), `episode_length` when non-zero and the obstacle's
  height; UserError when the env cannot be made."""
  import envs
  kw = dict(settings)
  if episode_length:
    kw["episode_length"] = episode_length
  if obstacle_height is not None:
    kw["obstacle_height"] = float(obstacle_height)
  try:
    return envs.make(name, **kw)
  except UserError:
    raise
  except Exception as e:
    raise UserError(f"cannot make env {name!r} with {kw}: {type(e).__name__}: {e}") from e
