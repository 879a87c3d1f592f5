"""HalfCheetah (gym HalfCheetah-v2, as in D4RL's halfcheetah-*-v2) on MJX: brax's `Halfcheetah`, backend 'mjx'.

Model: brax's half_cheetah.xml (gym's model). 5 physics steps of 10 ms per control step (dt 0.05 s, gym's
frame_skip 5).

Observation (17, gym's layout): qpos[1:] (torso z offset from the start, torso pitch, 6 joint angles) then qvel (9),
unclipped; see layouts.HALFCHEETAH_OBS_NAMES. Reward: x velocity of the torso - 0.1 |a|². No termination (only the
time-out). Reset: qpos0 + U(±0.1), qvel N(0, 0.1²). Actions [-1, 1]^6 (torques, gears 120 90 60 120 60 30).
Episodes end after 1000 steps (`EpisodeLimit`).
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.envs import half_cheetah as _brax

from envs.d4rl import layouts as L
from envs.d4rl.common import D4RLEnv, EpisodeLimit, check_common, make_config, quiet_brax, sync_mj_model
from envs.d4rl.common import render_frames as _render

NAME = "halfcheetah"
OBS_NAMES = L.HALFCHEETAH_OBS_NAMES
OBS_SLICES = L.HALFCHEETAH_OBS_SLICES
OBS_SIZE = len(OBS_NAMES)
ACTION_SIZE = 6
PROJECTION = L.HALFCHEETAH_PROJECTION
PHI = L.HALFCHEETAH_PHI


@dataclasses.dataclass(frozen=True)
class HalfCheetahConfig:
  """HalfCheetah settings (`envs.make("halfcheetah", **overrides)` overrides any field); defaults = gym / D4RL."""

  episode_length: int = L.DEFAULT_EPISODE_LENGTH
  """Control steps (50 ms each) before a time-out."""
  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 0.1
  reset_noise_scale: float = 0.1
  """Half-width of the uniform qpos noise and standard deviation of the qvel noise at reset."""

  def __post_init__(self):
    check_common(self)


class HalfCheetah(D4RLEnv, _brax.Halfcheetah):
  """brax's Halfcheetah on MJX with the D4RLEnv layer (fixed sizes, float32, info keys, non-finite guard)."""

  NAME = NAME
  OBSERVATION = ("qpos[1:] (torso z offset from the start, torso pitch, 6 joint angles), then qvel (9: torso x, z and "
                 "pitch velocity, 6 joint velocities), unclipped, in gym's HalfCheetah-v2 order (the names)")

  def __init__(self, config: HalfCheetahConfig = HalfCheetahConfig()):
    self.config = config
    with quiet_brax():
      super().__init__(forward_reward_weight=config.forward_reward_weight, ctrl_cost_weight=config.ctrl_cost_weight,
                       reset_noise_scale=config.reset_noise_scale,
                       exclude_current_positions_from_observation=True, backend="mjx")
    sync_mj_model(self.sys)


CONFIG = HalfCheetahConfig


def make(**overrides) -> EpisodeLimit:
  """HalfCheetah with `HalfCheetahConfig` fields overridden, inside its episode limit."""
  cfg = make_config(NAME, HalfCheetahConfig, overrides)
  return EpisodeLimit(HalfCheetah(cfg), cfg.episode_length)


@functools.lru_cache(maxsize=1)
def build_mj_model() -> mujoco.MjModel:
  """The CPU model (brax's half_cheetah.xml as brax loads it), for rendering."""
  from brax.io import mjcf
  from etils import epath
  with quiet_brax():
    return mjcf.load_mjmodel(epath.resource_path("brax") / "envs/assets/half_cheetah.xml")


def render_frames(qpos: np.ndarray, height: int = 240, width: int = 320, camera: str | int | None = None,
                  fixed_view=None, **unused_scene) -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, 9] (camera None = the torso-tracking camera "track").
  fixed_view: the poses that camera "fixed" keeps in view (default: qpos)."""
  return _render(build_mj_model(), qpos, height, width, camera, fixed_view)
