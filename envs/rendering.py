"""Offscreen frames of a MuJoCo model's poses with mujoco.Renderer (CPU model), shared by every env's render_frames.

Needs an OpenGL backend, named by MUJOCO_GL before mujoco is first imported: osmesa on a CPU machine (Debian package
libosmesa6), egl on a GPU machine (or with Mesa's EGL). `doi_jax.video.choose_gl_backend` finds one that works; with
MUJOCO_GL=disabled (or none set and none found) mujoco still simulates, and `model_frames` raises an error that says
what to install.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np


def model_frames(mj_model: mujoco.MjModel, qpos: np.ndarray, height: int = 240, width: int = 320,
                 camera: str | int | None = "track") -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, nq], each after mj_forward, seen from `camera`."""
  qpos = np.asarray(qpos, np.float64)
  if qpos.ndim != 2 or qpos.shape[1] != mj_model.nq:
    raise ValueError(f"render_frames: qpos must be [T, {mj_model.nq}], got shape {qpos.shape}")
  data = mujoco.MjData(mj_model)
  frames = np.empty((qpos.shape[0], height, width, 3), np.uint8)
  try:
    renderer = mujoco.Renderer(mj_model, height=height, width=width)
  except Exception as e:  # no GLContext (MUJOCO_GL=disabled, or glfw without a display) or a context that fails
    from doi_jax.video import GL_HINT
    raise RuntimeError(f"{GL_HINT} (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}; mujoco.Renderer: "
                       f"{type(e).__name__}: {e})") from e
  with renderer:
    for t, q in enumerate(qpos):
      data.qpos[:] = q
      mujoco.mj_forward(mj_model, data)
      renderer.update_scene(data, camera=camera)
      frames[t] = renderer.render()
  return frames
