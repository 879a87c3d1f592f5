"""D4RL locomotion envs on MuJoCo MJX: walker2d, halfcheetah, ant (gym's v2 layouts, rewards and terminations).

Each is brax's env of the same name (brax's MJCF model, backend 'mjx') under a thin layer (`common.D4RLEnv`) and
an `EpisodeLimit` of 1000 steps; `envs.make("walker2d", **overrides)` builds one. Importing this package is cheap
(layouts only); the env modules (`envs.d4rl.walker2d`, `.halfcheetah`, `.ant`: class, config, `make`,
`render_frames`, `OBS_NAMES`, `PROJECTION`, `PHI`) load brax, MJX and JAX.
"""

from __future__ import annotations

import importlib

from envs.d4rl.layouts import ACTION_RANGE, DEFAULT_EPISODE_LENGTH, LAYOUTS

NAMES = ("walker2d", "halfcheetah", "ant")


def module(name: str):
  """The env module of `name` (one of NAMES)."""
  if name not in NAMES:
    raise KeyError(name)
  return importlib.import_module(f"envs.d4rl.{name}")


def make(name: str, /, **overrides):
  """The D4RL env `name` with its config fields overridden (UserError for unknown fields or bad values)."""
  return module(name).make(**overrides)


def render_frames(name: str, qpos, **kw):
  """Frames of the poses qpos [T, nq] of env `name` (see the env module's render_frames)."""
  return module(name).render_frames(qpos, **kw)


__all__ = ["ACTION_RANGE", "DEFAULT_EPISODE_LENGTH", "LAYOUTS", "NAMES", "make", "module", "render_frames"]
