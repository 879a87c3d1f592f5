"""Offscreen rendering of Solo12 trajectories with mujoco.Renderer on the CPU model.

Needs an OpenGL backend, named by MUJOCO_GL before mujoco is first imported: osmesa on a CPU machine (Debian package
libosmesa6), egl on a GPU machine (or with Mesa's EGL). `doi_jax.video.choose_gl_backend` finds one that works;
with MUJOCO_GL=disabled (or none set and none found) mujoco still simulates, and `render_frames` raises an error that
says what to install.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from envs.solo12.locomotion import build_mj_model


def render_frames(qpos: np.ndarray, height: int = 240, width: int = 320, camera: str | int | None = None,
                  obstacle_height: float | None = None, obstacle_width: float | None = None,
                  obstacle_distance: float = 1.0, obstacle_depth: float = 0.2) -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, 19] (camera None = the trunk-tracking camera "track")."""
  qpos = np.asarray(qpos, np.float64)
  if qpos.ndim != 2 or qpos.shape[1] != 19:
    raise ValueError(f"render_frames: qpos must be [T, 19], got shape {qpos.shape}")
  model = build_mj_model(obstacle_height, obstacle_width, obstacle_distance, obstacle_depth)
  data = mujoco.MjData(model)
  camera = "track" if camera is None else camera
  frames = np.empty((qpos.shape[0], height, width, 3), np.uint8)
  try:
    renderer = mujoco.Renderer(model, height=height, width=width)
  except Exception as e:  # no GLContext (MUJOCO_GL=disabled, or glfw without a display) or a context that fails
    from doi_jax.video import GL_HINT
    raise RuntimeError(f"{GL_HINT} (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}; mujoco.Renderer: "
                       f"{type(e).__name__}: {e})") from e
  with renderer:
    for t, q in enumerate(qpos):
      data.qpos[:] = q
      mujoco.mj_forward(model, data)
      renderer.update_scene(data, camera=camera)
      frames[t] = renderer.render()
  return frames
