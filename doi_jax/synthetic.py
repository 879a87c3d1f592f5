"""A small synthetic dataset in the project's format: a 2-D point mass and several behaviours.

Used by the tests and as a quick end-to-end example that needs no simulator. The state is
(x, y, vx, vy); actions are accelerations in [-1, 1]^2. Behaviours (`infos/skill`):
  0 expert   — drives the velocity to (1, 0): the "walk forward at 1 m/s" of this toy world
  1 random   — uniform random actions
  2 up       — drives the velocity to (0.5, 0.8)
  3 down     — drives the velocity to (0.5, -0.8)
  4 still    — drives the velocity to (0, 0)
Episodes end by time-out, or terminate when the mass leaves the band |y| < 4. The projection
Π(s) is the velocity (indices 2, 3), like Solo12's base velocity.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from doi_jax.dataset import write_dataset

TARGETS = {0: (1.0, 0.0), 2: (0.5, 0.8), 3: (0.5, -0.8), 4: (0.0, 0.0)}
NAMES = ("expert", "random", "up", "down", "still")
DT = 0.1
ENV_NAME = "point_mass_synthetic"


def _policy(behaviour: int, obs: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
  if behaviour == 1:
    return rng.uniform(-1.0, 1.0, size=2)
  target = np.asarray(TARGETS[behaviour])
  a = 2.0 * (target - obs[2:4]) + noise * rng.normal(size=2)
  return np.clip(a, -1.0, 1.0)


def rollout(behaviour: int, n_episodes: int, episode_length: int, rng: np.random.Generator,
            noise: float = 0.3) -> dict[str, np.ndarray]:
  """Episodes of one behaviour, as dataset rows."""
  rows: dict[str, list] = {k: [] for k in ("observations", "actions", "next_observations", "rewards",
                                            "terminals", "timeouts")}
  for _ in range(n_episodes):
    obs = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.2, 0.2, 2)])
    for t in range(episode_length):
      a = _policy(behaviour, obs, rng, noise)
      vel = 0.8 * obs[2:4] + 0.5 * a + 0.05 * rng.normal(size=2)
      nxt = np.concatenate([obs[:2] + DT * vel, vel])
      terminal = abs(nxt[1]) >= 4.0
      timeout = (t == episode_length - 1) and not terminal
      rows["observations"].append(obs)
      rows["actions"].append(a)
      rows["next_observations"].append(nxt)
      rows["rewards"].append(np.exp(-np.sum((vel - np.array([1.0, 0.0])) ** 2) / 0.25))
      rows["terminals"].append(terminal)
      rows["timeouts"].append(timeout)
      obs = nxt
      if terminal:
        break
  out = {k: np.asarray(v) for k, v in rows.items()}
  for k in ("observations", "actions", "next_observations", "rewards"):
    out[k] = out[k].astype(np.float32)
  return out


def write_synthetic(out_dir: str | os.PathLike, n_episodes: int = 40, episode_length: int = 50,
                    expert_fraction: float = 0.1, n_expert_episodes: int = 20, seed: int = 0) -> Path:
  """Writes out_dir/offline.hdf5 and out_dir/expert.hdf5; returns out_dir.

  `n_episodes` offline episodes: `expert_fraction` of them by the expert, the rest split over
  the other behaviours. The expert file holds `n_expert_episodes` separate expert episodes.
  """
  rng = np.random.default_rng(seed)
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  n_exp = max(1, int(round(expert_fraction * n_episodes)))
  others = [b for b in range(len(NAMES)) if b != 0]
  counts = {0: n_exp}
  for i, b in enumerate(others):
    counts[b] = (n_episodes - n_exp) // len(others) + (1 if i < (n_episodes - n_exp) % len(others) else 0)
  parts = []
  for b, c in counts.items():
    if c == 0:
      continue
    r = rollout(b, c, episode_length, rng)
    n = len(r["observations"])
    r["infos/skill"] = np.full(n, b, np.int32)
    r["infos/is_expert"] = np.full(n, b == 0)
    parts.append(r)
  offline = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
  attrs = {"env": ENV_NAME, "projection": [2, 3], "obs_names": ["x", "y", "vx", "vy"],
           "behaviours": list(NAMES), "seed": seed}
  write_dataset(out / "offline.hdf5", offline, attrs)
  expert = rollout(0, n_expert_episodes, episode_length, rng)
  write_dataset(out / "expert.hdf5", {"observations": expert["observations"]},
                {"env": ENV_NAME, "projection": [2, 3]})
  return out


# ------------------------------------------------------------------ a start state every behaviour shares
# A second toy with Solo12's start: every episode begins at rest with a zero previous action, and rest is *sticky*
# (below |a| = 0.6 on both axes a resting mass does not move, as a gait must be committed to). The observation is
# (vx, vy, previous action): like Solo12's, it has no coordinate that drifts over an episode. Behaviours of D_O
# (`infos/skill`, 40-step episodes ending by time-out): random 50 %, still 25 %, expert 5 % (a committed push, then
# drives v to (1, 0)), up 10 % and down 10 % (to (0.5, ±0.8)). The expert file holds expert states. Π(s) = v.
# docs/why_policies_walk.md uses it to show where SMODICE's π_E stays at rest and what makes it leave.
STICKY_NAMES = ("random", "still", "expert", "up", "down")
STICKY_SHARES = (0.5, 0.25, 0.05, 0.1, 0.1)
STICKY_TARGETS = {2: (1.0, 0.0), 3: (0.5, 0.8), 4: (0.5, -0.8)}
STICKY_THRESHOLD, STICKY_LENGTH = 0.6, 40
STICKY_ENV = "sticky_start_toy"


def sticky_step(obs: np.ndarray, action: np.ndarray, rng: np.random.Generator) -> np.ndarray:
  """Next observation [..., 4] of the sticky-start world for observations [..., 4] and actions [..., 2]."""
  v, a = obs[..., 0:2], np.asarray(action)
  at_rest = (np.linalg.norm(v, axis=-1) < 0.05) & (np.max(np.abs(a), axis=-1) < STICKY_THRESHOLD)
  vel = 0.8 * v + 0.5 * a + 0.02 * rng.normal(size=v.shape)
  vel = np.where(at_rest[..., None], 0.0, vel)
  return np.concatenate([vel, a], axis=-1)


def _sticky_behaviour(b: int, obs: np.ndarray, rng: np.random.Generator, random_amplitude: float) -> np.ndarray:
  if b == 0:
    return random_amplitude * rng.uniform(-1, 1, 2)
  if b == 1:
    return np.clip(0.1 * rng.normal(size=2), -1, 1)
  t, v = np.asarray(STICKY_TARGETS[b]), obs[0:2]
  if np.linalg.norm(v) < 0.05:  # at rest: a committed push
    return np.clip(np.sign(t) * (np.abs(t) > 0.1) + 0.1 * rng.normal(size=2), -1, 1)
  return np.clip(2.0 * (t - v) + 0.2 * rng.normal(size=2), -1, 1)


def _sticky_episodes(b: int, n: int, rng: np.random.Generator, random_amplitude: float) -> dict[str, np.ndarray]:
  obs = np.zeros((n, STICKY_LENGTH + 1, 4))
  acts = np.zeros((n, STICKY_LENGTH, 2))
  for e in range(n):
    for t in range(STICKY_LENGTH):
      acts[e, t] = _sticky_behaviour(b, obs[e, t], rng, random_amplitude)
      obs[e, t + 1] = sticky_step(obs[e, t], acts[e, t], rng)
  nxt = obs[:, 1:].reshape(-1, 4)
  out = {"observations": obs[:, :-1].reshape(-1, 4), "actions": acts.reshape(-1, 2), "next_observations": nxt,
         "rewards": np.exp(-np.sum((nxt[:, 0:2] - [1.0, 0.0]) ** 2, axis=-1) / 0.25),
         "terminals": np.zeros(n * STICKY_LENGTH, bool),
         "timeouts": np.tile(np.arange(STICKY_LENGTH) == STICKY_LENGTH - 1, n)}
  for k in ("observations", "actions", "next_observations", "rewards"):
    out[k] = out[k].astype(np.float32)
  return out


def write_sticky_start(out_dir: str | os.PathLike, n_episodes: int = 400, n_expert_episodes: int = 50,
                       random_amplitude: float = 1.0, seed: int = 0) -> Path:
  """Writes the sticky-start world's out_dir/offline.hdf5 (`n_episodes` episodes in STICKY_SHARES) and
  out_dir/expert.hdf5; returns out_dir. `random_amplitude`: range of the random behaviour's actions (1: it
  reaches the expert's velocity by chance now and then; 0.7: rarely)."""
  rng = np.random.default_rng(seed)
  parts = []
  for b, share in enumerate(STICKY_SHARES):
    r = _sticky_episodes(b, max(1, int(n_episodes * share)), rng, random_amplitude)
    m = len(r["observations"])
    r["infos/skill"], r["infos/is_expert"] = np.full(m, b, np.int32), np.full(m, b == 2)
    parts.append(r)
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  attrs = {"env": STICKY_ENV, "projection": [0, 1], "obs_names": ["vx", "vy", "prev_ax", "prev_ay"],
           "behaviours": list(STICKY_NAMES), "seed": seed}
  write_dataset(out / "offline.hdf5", {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, attrs)
  expert = _sticky_episodes(2, n_expert_episodes, rng, random_amplitude)
  write_dataset(out / "expert.hdf5", {"observations": expert["observations"]},
                {"env": STICKY_ENV, "projection": [0, 1]})
  return out


def sticky_rollout(act, n: int = 32, seed: int = 1) -> np.ndarray:
  """|vx − 1| [T, n] of `n` episodes from rest in the sticky-start world; act(obs [n, 4], t) -> actions [n, 2]."""
  rng = np.random.default_rng(seed)
  obs, errs = np.zeros((n, 4)), []
  for t in range(STICKY_LENGTH):
    obs = sticky_step(obs, np.asarray(act(obs, t)), rng)
    errs.append(np.abs(obs[:, 0] - 1.0))
  return np.asarray(errs)


def sticky_expert_error(trainer, expert_state, normalizer, n: int = 32, seed: int = 1,
                        sampled: bool = False) -> np.ndarray:
  """|vx − 1| [T, n] of a trained π_E (`Trainer`, its `ExpertState`, the data's `Normalizer`) from rest in the
  sticky-start world; actions are the policy's mean, or samples (keys from `seed`) with `sampled`."""
  import jax
  import jax.numpy as jnp

  from doi_jax.doi.networks import tanh_gaussian_sample
  keys = jax.random.split(jax.random.PRNGKey(seed), STICKY_LENGTH)

  def act(obs, t):
    m, s = trainer.policy_net.apply(expert_state.policy.params, jnp.asarray(normalizer(obs), jnp.float32),
                                    jnp.ones((len(obs), 1)))
    return tanh_gaussian_sample(m, s, keys[t] if sampled else None)
  return sticky_rollout(act, n, seed)
