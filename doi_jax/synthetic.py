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
