"""The one rollout program of the D4RL collection: checkpoint evaluation, reference returns and every dataset row.

A chunk is W *windows* of T = episode_length steps rolled out in one jitted `lax.scan` (one host transfer). Every
window starts from a fresh reset; an episode that ends inside it (termination or the env's time-out) is followed by
a new one (auto-reset), and the window's last row is flagged a time-out: the rows of collect.py's Solo12 files.

Each window has its own policy, given by a spec row (checkpoint index into the stacked policies, or -1 for uniform
random actions in [-1, 1]; deterministic flag; is-expert flag): the stacked checkpoint parameters are gathered per
window once per chunk, so one compiled program serves every recipe, the evaluation of all checkpoints and both
reference policies. Keys are `fold_in(fold_in(PRNGKey(seed), stream), chunk)`: the same config gives the same rows.
"""

from __future__ import annotations

from typing import Callable, Iterator

import numpy as np

SPEC_RANDOM = -1  # checkpoint index of a window that acts uniformly at random


def make_chunk_fn(env, act: Callable, episode_length: int):
  """A jitted `(stacked_policies, spec [W, 3] int, key) -> rows` (time-major `[T, W, ...]`), `act` from
  `ppo_expert.make_act`."""
  import jax
  import jax.numpy as jnp
  # Jitted so that the placeholder's shapes and the reset in the loop share one trace (jit caches it).
  reset = jax.jit(jax.vmap(env.reset))

  def chunk(stack, spec, key):
    W = spec.shape[0]
    random = spec[:, 0] < 0
    deterministic = spec[:, 1] > 0
    params = jax.tree.map(lambda x: x[jnp.maximum(spec[:, 0], 0)], stack)   # [W, ...]: each window's policy
    k_reset, k_roll = jax.random.split(key)
    reset_keys = jax.random.split(k_reset, W)
    # Resets happen at the top of a step, for the envs whose episode ended (all of them at step 0, from a
    # zero placeholder state): one traced reset serves the start and the auto-resets.
    placeholder = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), jax.eval_shape(reset, reset_keys))

    def step(carry, k):
      state, reset_keys, ended = carry
      k_policy, k_random = jax.random.split(k)
      keys = jax.vmap(jax.random.split)(reset_keys)
      fresh = reset(keys[:, 1])
      state = jax.tree.map(lambda r, n: jnp.where(ended.reshape(ended.shape + (1,) * (n.ndim - 1)), r, n),
                           fresh, state)
      obs = state.obs
      policy_action = jax.vmap(act)(params, obs, jax.random.split(k_policy, W), deterministic)
      random_action = jax.random.uniform(k_random, (W, env.action_size), minval=-1.0, maxval=1.0)
      action = jnp.where(random[:, None], random_action, policy_action)
      nstate = jax.vmap(env.step)(state, action)
      row = dict(observations=obs, actions=action, next_observations=nstate.obs, rewards=nstate.reward,
                 done=nstate.done, truncation=nstate.info["truncation"], qpos=state.info["qpos"],
                 qvel=state.info["qvel"], base_height=state.info["base_height"])
      return (nstate, keys[:, 0], nstate.done > 0), row

    carry = (placeholder, reset_keys, jnp.ones((W,), bool))
    _, rows = jax.lax.scan(step, carry, jax.random.split(k_roll, episode_length))
    return rows

  return jax.jit(chunk)


def chunks(chunk_fn, stack, specs: np.ndarray, num_windows: int, seed: int, stream: int,
           interrupt: Callable[[int], None] | None = None) -> Iterator[tuple[dict, np.ndarray]]:
  """Rolls out `specs` [N, 3] `num_windows` at a time; yields (env-major rows `[n, T, ...]`, their specs [n, 3]).
  The last chunk is padded to `num_windows` windows (one compiled shape) and the padding dropped."""
  import jax
  base = jax.random.fold_in(jax.random.PRNGKey(seed), stream)
  for c in range(-(-len(specs) // num_windows)):
    if interrupt is not None:
      interrupt(c)
    spec = np.asarray(specs[c * num_windows:(c + 1) * num_windows], np.int32)
    valid = len(spec)
    padded = np.concatenate([spec, np.repeat(spec[-1:], num_windows - valid, axis=0)])
    rows = jax.device_get(chunk_fn(stack, padded, jax.random.fold_in(base, c)))
    yield {k: np.swapaxes(np.asarray(v), 0, 1)[:valid] for k, v in rows.items()}, spec


def first_episode_returns(rows: dict) -> tuple[np.ndarray, np.ndarray]:
  """(return, length) of the first episode of each window (complete: a window is one episode limit long, so its
  first episode ends by termination or time-out inside it)."""
  T = rows["rewards"].shape[1]
  ends = rows["done"] > 0
  ends[:, -1] = True
  first = np.argmax(ends, axis=1)
  mask = np.arange(T)[None, :] <= first[:, None]
  return (rows["rewards"] * mask).sum(axis=1, dtype=np.float64), first + 1


def dataset_rows(rows: dict, spec: np.ndarray, checkpoint_steps, own: int | None = None) -> dict[str, np.ndarray]:
  """Env-major rows of a chunk -> dataset rows in the D4RL layout (window after window). `own`: the number of the
  collection's own policies in the stack; the ones after them are extra experts, and infos/source says whose each
  row is (0: the collection's own or random, j + 1: extra expert j). None: no infos/source."""
  n, T = rows["rewards"].shape
  done = rows["done"] > 0
  trunc = rows["truncation"] > 0
  terminals = done & ~trunc
  timeouts = trunc.copy()
  timeouts[:, -1] |= ~terminals[:, -1]            # the window's end cuts the running episode
  flat = lambda x: x.reshape((n * T,) + x.shape[2:])
  steps = np.asarray(checkpoint_steps, np.int64)
  checkpoint = np.where(spec[:, 0] < 0, -1, steps[np.maximum(spec[:, 0], 0)])
  out = {k: flat(rows[k]).astype(np.float32) for k in ("observations", "actions", "next_observations", "rewards")}
  out.update({"terminals": flat(terminals), "timeouts": flat(timeouts),
              "infos/checkpoint": np.repeat(checkpoint, T), "infos/is_expert": np.repeat(spec[:, 2] > 0, T),
              "infos/base_height": flat(rows["base_height"]).astype(np.float32),
              "infos/qpos": flat(rows["qpos"]).astype(np.float32),
              "infos/qvel": flat(rows["qvel"]).astype(np.float32)})
  if own is not None:
    out["infos/source"] = np.repeat(np.where(spec[:, 0] >= own, spec[:, 0] - own + 1, 0), T).astype(np.int32)
  return out


def _stats(returns: np.ndarray, lengths: np.ndarray) -> dict:
  return {"mean": float(returns.mean()), "std": float(returns.std()), "episodes": int(returns.size),
          "mean_length": float(lengths.mean())}


def _returns(chunk_fn, stack, specs: np.ndarray, num_windows: int, seed: int, stream: int):
  returns, lengths = [], []
  for rows, _ in chunks(chunk_fn, stack, specs, num_windows, seed, stream):
    r, n = first_episode_returns(rows)
    returns.append(r)
    lengths.append(n)
  return np.concatenate(returns), np.concatenate(lengths)


def evaluate(chunk_fn, stack, num_checkpoints: int, *, eval_episodes: int, reference_episodes: int,
             deterministic: bool, num_windows: int, seed: int, stream: int) -> dict:
  """Mean first-episode returns: of every checkpoint (`eval_episodes` windows each) and of the two reference
  policies, uniform random actions and the last checkpoint, `reference_episodes` windows each (the expert's
  reference when the last checkpoint is the expert; `evaluate_policy` measures another one)."""
  det = int(deterministic)
  C = num_checkpoints
  specs = np.asarray([(c, det, 0) for c in range(C) for _ in range(eval_episodes)]
                     + [(SPEC_RANDOM, 0, 0)] * reference_episodes + [(C - 1, det, 1)] * reference_episodes, np.int32)
  R, L = _returns(chunk_fn, stack, specs, num_windows, seed, stream)
  ce, e = C * eval_episodes, eval_episodes
  return {"checkpoints": [_stats(R[c * e:(c + 1) * e], L[c * e:(c + 1) * e]) for c in range(C)],
          "random": _stats(R[ce:ce + reference_episodes], L[ce:ce + reference_episodes]),
          "expert": _stats(R[ce + reference_episodes:], L[ce + reference_episodes:])}


def evaluate_policy(chunk_fn, stack, index: int, *, episodes: int, deterministic: bool, num_windows: int, seed: int,
                    stream: int) -> dict:
  """The mean first-episode return of checkpoint `index` over `episodes` windows (a reference return)."""
  specs = np.asarray([(index, int(deterministic), 1)] * episodes, np.int32)
  return _stats(*_returns(chunk_fn, stack, specs, num_windows, seed, stream))
