"""Videos of evaluation rollouts: one clip per skill and a strip that tiles all skills side by side.

Frames come from the env's renderer (`envs.render_fn(env_name)`: Solo12, walker2d, halfcheetah, ant, or a renderer
registered with `envs.register(..., render=fn)`) applied to the qpos that the MJX rollout recorded, so the video
shows exactly the simulated episode that the metrics were computed on. mp4 (H.264 via imageio-ffmpeg) by default,
gif when the path ends in `.gif`; `doi eval` writes them at the env's control rate (1 / dt: Solo12 50 fps).

MuJoCo's renderer needs an OpenGL backend, named by `MUJOCO_GL` before mujoco is first imported: `osmesa` (software,
Debian package libosmesa6), `egl` (a GPU driver, or Mesa's EGL), or `disabled` (no rendering; everything else in
mujoco still works). A backend that is named but missing makes `import mujoco` itself fail, so `choose_gl_backend`
tries each candidate in a separate Python first; `set_gl_backend` (used by `doi eval` and `doi dads`), `make test` and
`make eval` use it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from doi_jax.fileio import atomic_path


GL_BACKENDS = ("osmesa", "egl")  # the offscreen backends MuJoCo has on Linux
GL_OFF = ("disable", "disabled", "off", "false", "0")  # MuJoCo's spellings of "no rendering"
GL_HINT = ("no OpenGL backend for MuJoCo rendering: install libosmesa6 (Debian/Ubuntu: apt-get install libosmesa6) "
           "or run with MUJOCO_GL=egl on a machine with a GPU driver")

# Renders one 16×16 frame: opening the context alone can succeed on a backend that then fails to draw.
_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 1"/><geom size=".1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
with mujoco.Renderer(m, 16, 16) as r:
  r.update_scene(d)
  r.render()
"""
_probed: dict[str, str | None] = {}


def gl_error(backend: str, timeout: float = 120.0) -> str | None:
  """None when MuJoCo renders offscreen with `MUJOCO_GL=backend` (tried once per process, in a fresh Python);
  otherwise why it does not (the last line of the error)."""
  backend = backend.lower().strip()
  if backend in GL_OFF:
    return f"rendering is switched off (MUJOCO_GL={backend})"
  if backend not in _probed:
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
      r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=timeout)
      lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
      _probed[backend] = None if r.returncode == 0 else (lines[-1] if lines else f"exit code {r.returncode}")
    except (OSError, subprocess.SubprocessError) as e:
      _probed[backend] = f"{type(e).__name__}: {e}"
  return _probed[backend]


def choose_gl_backend(prefer: Sequence[str] = GL_BACKENDS) -> str:
  """The first backend of `prefer` that renders here, else "disabled" (mujoco then imports and simulates, without
  rendering). Does not look at or set `MUJOCO_GL`."""
  for b in prefer:
    if gl_error(b) is None:
      return b
  return "disabled"


def set_gl_backend(log=print) -> str | None:
  """Chooses MUJOCO_GL for this process before anything imports mujoco (it reads the variable once, at import), and
  returns it (None where mujoco is imported already: too late to choose).

  A backend whose library is missing makes `import mujoco` itself fail, not just rendering, so each candidate is
  tried in a separate Python first: egl first with a GPU, osmesa (software) first without; if neither renders,
  MUJOCO_GL=disabled and everything but rendering still works (`log` says what to install). A MUJOCO_GL set by the
  user is kept when it works here; one that does not is replaced by what does, and `log` says so."""
  if "mujoco" in sys.modules:
    return None
  asked = os.environ.get("MUJOCO_GL", "").strip()
  if asked and asked.lower() in GL_OFF:
    return asked
  if asked:
    err = gl_error(asked)
    if err is None:
      return asked
  try:
    import jax
    gpu = jax.default_backend() == "gpu"
  except Exception:
    gpu = False
  candidates = tuple(b for b in (("egl", "osmesa") if gpu else ("osmesa", "egl")) if b != asked.lower())
  backend = choose_gl_backend(candidates)
  os.environ["MUJOCO_GL"] = backend
  if backend in GL_BACKENDS:
    os.environ["PYOPENGL_PLATFORM"] = backend  # mujoco refuses a PYOPENGL_PLATFORM that differs from MUJOCO_GL
    if asked:
      log(f"MUJOCO_GL={asked} does not render here ({err}); using MUJOCO_GL={backend}, which does")
  elif asked:
    log(f"MUJOCO_GL={asked} does not render here ({err}), nor does {' or '.join(candidates)}: {GL_HINT}; "
        "MUJOCO_GL=disabled, no videos")
  else:
    log(f"{GL_HINT}; MUJOCO_GL=disabled, no videos")
  return backend


def label(frames: np.ndarray, text: str) -> np.ndarray:
  """Writes `text` in the top-left corner of every frame of `frames [T, H, W, 3]` (uint8)."""
  from PIL import Image, ImageDraw  # pillow comes with imageio
  # PIL's built-in bitmap font has no Greek letters.
  text = text.replace("ε", "eps").replace("σ", "sigma").encode("ascii", "replace").decode()
  out = np.empty_like(frames)
  for t, f in enumerate(frames):
    im = Image.fromarray(f)
    d = ImageDraw.Draw(im)
    x0, y0, x1, y1 = d.textbbox((4, 4), text)
    d.rectangle((x0 - 2, y0 - 2, x1 + 2, y1 + 2), fill=(0, 0, 0))
    d.text((4, 4), text, fill=(255, 255, 255))
    out[t] = np.asarray(im)
  return out


def tile(clips: Sequence[np.ndarray], gap: int = 4) -> np.ndarray:
  """Side-by-side strip of equally long clips `[T, H, W, 3]` each → `[T, H, n·W + (n−1)·gap, 3]` (white gaps)."""
  if not clips:
    raise ValueError("tile needs at least one clip")
  t, h = clips[0].shape[:2]
  for c in clips:
    if c.shape[:2] != (t, h):
      raise ValueError(f"clips differ in length or height: {c.shape} vs {clips[0].shape}")
  return _join(clips, 2, gap)


def _join(clips: Sequence[np.ndarray], axis: int, gap: int) -> np.ndarray:
  """Clips [T, H, W, 3] concatenated along `axis` (1: below each other, 2: side by side) with white gaps."""
  parts = []
  for i, c in enumerate(clips):
    if i:
      shape = list(c.shape)
      shape[axis] = gap
      parts.append(np.full(shape, 255, np.uint8))
    parts.append(c)
  return np.concatenate(parts, axis=axis)


def grid(clips: Sequence[np.ndarray], columns: int, gap: int = 4) -> np.ndarray:
  """Clips `[T, H, W, 3]` tiled row by row, `columns` to a row (the last row padded with white) → one clip."""
  if columns < 1:
    raise ValueError(f"grid needs columns >= 1, got {columns}")
  clips = list(clips)
  if not clips:
    raise ValueError("grid needs at least one clip")
  blank = np.full_like(clips[0], 255)
  rows = []
  for r in range(0, len(clips), columns):
    row = clips[r:r + columns]
    if rows:
      row = row + [blank] * (columns - len(row))
    rows.append(tile(row, gap))
  return _join(rows, 1, gap)


def _even(frames: np.ndarray, block: int = 16) -> np.ndarray:
  """Pads H and W up to a multiple of `block` (H.264 encoders want it; imageio would otherwise resize)."""
  _, h, w, _ = frames.shape
  ph, pw = (-h) % block, (-w) % block
  if ph or pw:
    frames = np.pad(frames, ((0, 0), (0, ph), (0, pw), (0, 0)), constant_values=255)
  return frames


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: float = 50.0) -> Path:
  """Writes `frames [T, H, W, 3]` uint8 as mp4 (or gif for a `.gif` path), atomically. Returns the path."""
  import imageio.v2 as imageio
  path = Path(path)
  frames = np.asarray(frames)
  if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] == 0:
    raise ValueError(f"write_video expects non-empty [T, H, W, 3] frames, got {frames.shape}")
  frames = frames.astype(np.uint8)
  with atomic_path(path, suffix=path.suffix) as tmp, warnings.catch_warnings():
    # imageio-ffmpeg starts ffmpeg with fork+exec; JAX's at-fork warning does not apply to an immediate exec.
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    if path.suffix == ".gif":
      imageio.mimsave(tmp, list(frames), duration=1000.0 / fps, loop=0)
    else:
      try:
        import imageio_ffmpeg  # noqa: F401  (imageio's mp4 writer)
      except ImportError as e:
        raise RuntimeError("mp4 videos need imageio-ffmpeg: pip install 'doi-jax[video]' (or imageio-ffmpeg), "
                           "or write gif (doi eval --video-format gif)") from e
      frames = _even(frames)
      writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16,
                                  pixelformat="yuv420p", ffmpeg_log_level="error")
      try:
        for f in frames:
          writer.append_data(f)
      finally:
        writer.close()
  return path


def count_frames(path: str | os.PathLike) -> int:
  """Number of frames in a video file, by decoding it (for tests and sanity checks)."""
  import imageio.v2 as imageio
  with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    reader = imageio.get_reader(path)
    try:
      return sum(1 for _ in reader)
    finally:
      reader.close()


def render_clips(qpos: np.ndarray, height: int = 240, width: int = 320, render_fn=None,
                 env_name: str = "solo12_locomotion", **scene) -> list[np.ndarray]:
  """Renders `qpos [P, T, nq]` (one recorded episode per policy) → P clips `[T, H, W, 3]`.

  `scene`: the obstacle's geometry (`obstacle_height`, `obstacle_width`, …) as in the simulated env (renderers of
  envs without one ignore it). `render_fn` defaults to `envs.render_fn(env_name)` (looked up lazily: importing
  mujoco decides the GL backend); RuntimeError when that env has no renderer.
  """
  if render_fn is None:
    import envs
    render_fn = envs.render_fn(env_name)
    if render_fn is None:
      raise RuntimeError(f"env {env_name!r} has no renderer (envs.register(..., render=fn)): no frames")
  return [np.asarray(render_fn(np.asarray(q), height=height, width=width, **scene)) for q in qpos]
