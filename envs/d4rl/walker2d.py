"""Walker2d (gym Walker2d-v2, as in D4RL's walker2d-*-v2) on MJX: brax's `Walker2d` with backend 'mjx'.

Model: brax's walker2d.xml, gym's model adapted for brax (its comments: RK4 replaced by MuJoCo's Euler integrator,
the root slide joints moved onto the torso's hinge and their `ref` dropped; the torso height below is the world z
either way). 4 physics steps of 2 ms per control step (dt 0.008 s, gym's frame_skip 4).

Observation (17, gym's layout): qpos[1:] (torso height (world z), torso pitch, 6 joint angles) then qvel (9) clipped
to ±10; see layouts.WALKER2D_OBS_NAMES. Reward: x velocity of the torso + 1 (alive) - 1e-3 |a|². Termination:
torso height outside (0.8, 2.0) m or pitch outside (-1, 1) rad. Reset: qpos0 and qvel 0, each + U(±0.005).
Actions [-1, 1]^6 (torques, gear 100). Episodes end after 1000 steps (`EpisodeLimit`).
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.envs import walker2d as _brax

from envs.d4rl import layouts as L
from envs.d4rl.common import D4RLEnv, EpisodeLimit, check_common, check_range, make_config, quiet_brax, sync_mj_model
from envs.d4rl.common import render_frames as _render

NAME = "walker2d"
OBS_NAMES = L.WALKER2D_OBS_NAMES
OBS_SLICES = L.WALKER2D_OBS_SLICES
OBS_SIZE = len(OBS_NAMES)
ACTION_SIZE = 6
PROJECTION = L.WALKER2D_PROJECTION
PHI = L.WALKER2D_PHI


@dataclasses.dataclass(frozen=True)
class Walker2dConfig:
  """Walker2d settings (`envs.make("walker2d", **overrides)` overrides any field); defaults = gym / D4RL."""

  episode_length: int = L.DEFAULT_EPISODE_LENGTH
  """Control steps (8 ms each) before a time-out."""
  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 1e-3
  healthy_reward: float = 1.0
  """Reward per step alive."""
  terminate_when_unhealthy: bool = True
  healthy_z_range: tuple[float, float] = (0.8, 2.0)
  """Torso heights (m, world z) of a healthy walker."""
  healthy_angle_range: tuple[float, float] = (-1.0, 1.0)
  """Torso pitch (rad) of a healthy walker."""
  reset_noise_scale: float = 5e-3
  """Half-width of the uniform noise on qpos and qvel at reset."""

  def __post_init__(self):
    check_common(self)
    check_range(self, "healthy_z_range")
    check_range(self, "healthy_angle_range")


class Walker2d(D4RLEnv, _brax.Walker2d):
  """brax's Walker2d on MJX with the D4RLEnv layer (fixed sizes, float32, info keys, non-finite guard)."""

  NAME = NAME
  OBSERVATION = ("the torso's height (world z of the torso body, m; gym's qpos[1]), then qpos[2:] (torso pitch, 6 "
                 "joint angles), then qvel (9: torso x, z and pitch velocity, 6 joint velocities) clipped to ±10, in "
                 "gym's Walker2d-v2 order (the names)")

  def __init__(self, config: Walker2dConfig = Walker2dConfig()):
    self.config = config
    with quiet_brax():
      super().__init__(forward_reward_weight=config.forward_reward_weight, ctrl_cost_weight=config.ctrl_cost_weight,
                       healthy_reward=config.healthy_reward,
                       terminate_when_unhealthy=config.terminate_when_unhealthy,
                       healthy_z_range=tuple(config.healthy_z_range),
                       healthy_angle_range=tuple(config.healthy_angle_range),
                       reset_noise_scale=config.reset_noise_scale,
                       exclude_current_positions_from_observation=True, backend="mjx")
    sync_mj_model(self.sys)


CONFIG = Walker2dConfig


def make(**overrides) -> EpisodeLimit:
  """Walker2d with `Walker2dConfig` fields overridden, inside its episode limit."""
  cfg = make_config(NAME, Walker2dConfig, overrides)
  return EpisodeLimit(Walker2d(cfg), cfg.episode_length)


@functools.lru_cache(maxsize=1)
def build_mj_model() -> mujoco.MjModel:
  """The CPU model (brax's walker2d.xml as brax loads it), for rendering."""
  from brax.io import mjcf
  from etils import epath
  with quiet_brax():
    return mjcf.load_mjmodel(epath.resource_path("brax") / "envs/assets/walker2d.xml")


def render_frames(qpos: np.ndarray, height: int = 240, width: int = 320, camera: str | int | None = None,
                  fixed_view=None, **unused_scene) -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, 9] (camera None = the torso-tracking camera "track").
  fixed_view: the poses that camera "fixed" keeps in view (default: qpos)."""
  return _render(build_mj_model(), qpos, height, width, camera, fixed_view)
