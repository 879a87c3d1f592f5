"""Offscreen rendering of Solo12 trajectories with mujoco.Renderer on the CPU model (see envs/rendering.py for the
OpenGL backends it needs)."""

from __future__ import annotations

import numpy as np

from envs.rendering import model_frames
from envs.solo12.locomotion import build_mj_model


def render_frames(qpos: np.ndarray, height: int = 240, width: int = 320, camera: str | int | None = None,
                  obstacle_height: float | None = None, obstacle_width: float | None = None,
                  obstacle_distance: float = 1.0, obstacle_depth: float = 0.2, fixed_view=None) -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, 19] (camera None = the trunk-tracking camera "track").
  fixed_view: the poses that camera "fixed" keeps in view (default: qpos)."""
  qpos = np.asarray(qpos, np.float64)
  if qpos.ndim != 2 or qpos.shape[1] != 19:
    raise ValueError(f"render_frames: qpos must be [T, 19], got shape {qpos.shape}")
  model = build_mj_model(obstacle_height, obstacle_width, obstacle_distance, obstacle_depth)
  return model_frames(model, qpos, height, width, "track" if camera is None else camera, fixed_view=fixed_view)
