"""Offscreen frames of a MuJoCo model's poses with mujoco.Renderer (CPU model), shared by every env's render_frames.

Needs an OpenGL backend, named by MUJOCO_GL before mujoco is first imported: osmesa on a CPU machine (Debian package
libosmesa6), egl on a GPU machine (or with Mesa's EGL). `doi_jax.video.choose_gl_backend` finds one that works; with
MUJOCO_GL=disabled (or none set and none found) mujoco still simulates, and `model_frames` raises an error that says
what to install.

OSMesa draws in software, several times slower than a GPU: there `model_frames` renders without multisampling and
floor reflections and with a 1024-px shadow map (0.21 → 0.09 s per 320×240 Solo12 frame on one CPU core; the
shadows, which show the feet's contacts, stay). `DOI_RENDER_QUALITY=full` keeps the model's own settings.
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np


def software_rendering() -> bool:
  """True where frames are drawn in software (MUJOCO_GL=osmesa) and `DOI_RENDER_QUALITY` is not `full`."""
  return (os.environ.get("MUJOCO_GL", "").lower() == "osmesa"
          and os.environ.get("DOI_RENDER_QUALITY", "").lower() != "full")


def fast_settings(mj_model: mujoco.MjModel) -> mujoco.MjModel:
  """A copy of `mj_model` that software OpenGL draws about twice as fast: no multisampling, no reflections, a
  1024-px shadow map."""
  m = copy.copy(mj_model)
  m.vis.quality.offsamples = 0
  m.vis.quality.shadowsize = min(int(m.vis.quality.shadowsize), 1024)
  m.mat_reflectance[:] = 0.0
  return m


FIXED = "fixed"
"""The camera name of a still view that frames the whole episode (`fixed_camera`), for any model."""


def fixed_camera(mj_model: mujoco.MjModel, qpos: np.ndarray, elevation: float = -50.0,
                 azimuth: float = 90.0) -> mujoco.MjvCamera:
  """A still free camera that keeps the root body's whole path [T] in view: it looks at the middle of the path's
  bounding box, from above at `elevation` degrees, far enough for the box plus a margin of one body size. Where the
  tracking camera shows the gait, this one shows where the body goes (the direction of a skill)."""
  data = mujoco.MjData(mj_model)
  path = np.empty((len(qpos), 3))
  for t, q in enumerate(qpos):
    data.qpos[:] = q
    mujoco.mj_kinematics(mj_model, data)
    path[t] = data.xpos[1]                                  # body 0 is the world; body 1 the root of the robot
  lo, hi = path.min(0), path.max(0)
  cam = mujoco.MjvCamera()
  cam.type = mujoco.mjtCamera.mjCAMERA_FREE
  cam.lookat[:] = (lo + hi) / 2
  cam.lookat[2] = max(cam.lookat[2] - 0.3, 0.0)
  extent = float(np.max(hi[:2] - lo[:2]))
  cam.distance = 1.2 * extent + 2.0 * float(mj_model.stat.extent) ** 0.5 + 1.0
  cam.elevation, cam.azimuth = elevation, azimuth
  return cam


def model_frames(mj_model: mujoco.MjModel, qpos: np.ndarray, height: int = 240, width: int = 320,
                 camera: str | int | None = "track", fast: bool | None = None, fixed_view=None) -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, nq], each after mj_forward, seen from `camera` (a camera of the
  model by name or id, an `mujoco.MjvCamera`, or "fixed": `fixed_camera` of the poses `fixed_view` [T', nq], by
  default qpos: a still view of the whole episode; clips given the same fixed_view share one view).

  fast: draw with `fast_settings` (None: where `software_rendering()`)."""
  qpos = np.asarray(qpos, np.float64)
  if qpos.ndim != 2 or qpos.shape[1] != mj_model.nq:
    raise ValueError(f"render_frames: qpos must be [T, {mj_model.nq}], got shape {qpos.shape}")
  if software_rendering() if fast is None else fast:
    mj_model = fast_settings(mj_model)
  if isinstance(camera, str) and camera == FIXED:
    view = qpos if fixed_view is None else np.asarray(fixed_view, np.float64).reshape(-1, mj_model.nq)
    camera = fixed_camera(mj_model, view)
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
