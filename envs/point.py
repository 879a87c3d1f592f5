"""A point mass in a walled square: the cheapest env of the project, for skill discovery (`doi dads`) on a CPU.

The state is the position (x, y); an action in [-1, 1]² moves it by `step_size · action`, and the walls at ±`bound`
stop it. There is no task reward (0 every step): the env exists so that unsupervised skill discovery and planning
over skills can be trained and checked in seconds, the way DADS's own point-mass env serves its authors. It follows
the project's env conventions (`done` 1 on time-out, `info["truncation"]`, `info["steps"]`, `info["qpos"]`, `info["qvel"]` = the step's displacement), so the
trainers treat it like the MJX robots.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.envs.base import Env, State

from doi_jax.errors import UserError


@dataclasses.dataclass(frozen=True)
class PointConfig:
  episode_length: int = 100
  """Steps per episode (a time-out ends it)."""
  step_size: float = 0.1
  """Displacement per step at |action| = 1 (m)."""
  bound: float = 12.0
  """Walls at x, y = ±bound (m): beyond the 10 m that a 100-step episode can go, so that skills are not told apart by
  the corners they run into."""
  init_noise: float = 0.1
  """Start positions are uniform in [-init_noise, init_noise]² (m)."""


class PointMass(Env):
  """obs = qpos = (x, y) [2]; action [2] in [-1, 1]; reward 0."""

  def __init__(self, config: PointConfig = PointConfig()):
    if config.episode_length < 1:
      raise UserError(f"env 'point2d': episode_length must be >= 1 (got {config.episode_length})")
    if not config.bound > 0 or not config.step_size > 0 or config.init_noise < 0:
      raise UserError("env 'point2d': bound and step_size must be > 0 and init_noise >= 0 "
                      f"(got {config.bound}, {config.step_size}, {config.init_noise})")
    self.config = config
    self.dt = 1.0

  @property
  def observation_size(self) -> int:
    return 2

  @property
  def action_size(self) -> int:
    return 2

  @property
  def backend(self) -> str:
    return "jax"

  def _state(self, pos, vel, steps, done, truncation) -> State:
    info = {"qpos": pos, "qvel": vel, "steps": steps, "truncation": truncation,
            "base_height": jnp.zeros(()), "projection": pos, "phi": pos}
    return State(pipeline_state=None, obs=pos, reward=jnp.zeros(()), done=done, metrics={}, info=info)

  def render_scene(self) -> dict:
    """The keyword arguments of `render_frames` that this env's config sets."""
    return {"bound": self.config.bound}

  def reset(self, rng: jax.Array) -> State:
    c = self.config
    pos = jax.random.uniform(rng, (2,), minval=-c.init_noise, maxval=c.init_noise)
    return self._state(pos, jnp.zeros_like(pos), jnp.zeros((), jnp.int32), jnp.zeros(()), jnp.zeros(()))

  def step(self, state: State, action: jax.Array) -> State:
    c = self.config
    pos = jnp.clip(state.obs + c.step_size * jnp.clip(action, -1.0, 1.0), -c.bound, c.bound)
    steps = state.info["steps"] + 1
    timeout = (steps >= c.episode_length).astype(jnp.float32)
    return self._state(pos, (pos - state.obs) / self.dt, steps, timeout, timeout)


def make(**overrides) -> PointMass:
  fields = {f.name for f in dataclasses.fields(PointConfig)}
  unknown = sorted(set(overrides) - fields)
  if unknown:
    raise UserError(f"env 'point2d': unknown config field(s) {', '.join(unknown)}; accepted: {', '.join(sorted(fields))}")
  return PointMass(PointConfig(**overrides))


def render_frames(qpos, height: int = 240, width: int = 320, bound: float | None = None, trail: bool = True,
                  goal=None, goal_radius: float | None = None, **_scene) -> np.ndarray:
  """uint8[T, H, W, 3] top-down frames of the positions qpos [T, 2]: the walled square (grid every 2 m), the path so
  far and the point. Drawn with PIL, so it needs no OpenGL. bound: the walls' half-width (default PointConfig's);
  the view is the square ±bound. goal (x, y): a green cross, with a circle of `goal_radius` where given; a goal
  with one coordinate NaN (a goal on one axis) is a line, with a band of ±goal_radius."""
  from PIL import Image, ImageDraw

  q = np.asarray(qpos, np.float64)
  if q.ndim != 2 or q.shape[1] != 2:
    raise ValueError(f"point2d render_frames: qpos must be [T, 2], got shape {q.shape}")
  b = float(PointConfig.bound if bound is None else bound)
  side = min(height, width) - 8
  ox, oy = (width - side) / 2, (height - side) / 2

  def px(p):  # world (x, y) → pixel (column, row); y up
    return ox + (p[0] + b) / (2 * b) * side, oy + (b - p[1]) / (2 * b) * side

  base = Image.new("RGB", (width, height), (255, 255, 255))
  d = ImageDraw.Draw(base)
  for g in np.arange(-np.floor(b / 2) * 2, b + 1e-9, 2.0):
    (x0, y0), (x1, y1) = px((g, -b)), px((g, b))
    d.line((x0, y0, x1, y1), fill=(230, 230, 230))
    (x0, y0), (x1, y1) = px((-b, g)), px((b, g))
    d.line((x0, y0, x1, y1), fill=(230, 230, 230))
  (x0, y0), (x1, y1) = px((-b, b)), px((b, -b))
  d.rectangle((x0, y0, x1, y1), outline=(60, 60, 60), width=2)
  cx, cy = px((0.0, 0.0))
  d.line((cx - 4, cy, cx + 4, cy), fill=(120, 120, 120))
  d.line((cx, cy - 4, cx, cy + 4), fill=(120, 120, 120))
  if goal is not None:
    g = np.asarray(goal, np.float64).reshape(-1)
    if g.size != 2:
      raise ValueError(f"point2d render_frames: goal must be (x, y), got {g.tolist()}")
    rr = (goal_radius or 0.0) / (2 * b) * side
    green = (0, 150, 0)
    if np.all(np.isfinite(g)):
      gx, gy = px(g)
      d.line((gx - 6, gy - 6, gx + 6, gy + 6), fill=green, width=2)
      d.line((gx - 6, gy + 6, gx + 6, gy - 6), fill=green, width=2)
      if rr:
        d.ellipse((gx - rr, gy - rr, gx + rr, gy + rr), outline=green)
    elif np.isfinite(g[0]) or np.isfinite(g[1]):
      axis = 0 if np.isfinite(g[0]) else 1
      for off in ((-rr, 0.0, rr) if rr else (0.0,)):
        v = g[axis] + off * (2 * b) / side
        (x0, y0), (x1, y1) = (px((v, -b)), px((v, b))) if axis == 0 else (px((-b, v)), px((b, v)))
        d.line((x0, y0, x1, y1), fill=green, width=2 if off == 0.0 else 1)
  pts = [px(p) for p in q]
  frames = np.empty((len(q), height, width, 3), np.uint8)
  r = max(3, side // 60)
  for t, (x, y) in enumerate(pts):
    im = base.copy()
    di = ImageDraw.Draw(im)
    if trail and t:
      di.line(pts[: t + 1], fill=(40, 110, 200), width=2)
    di.ellipse((x - r, y - r, x + r, y + r), fill=(220, 60, 30), outline=(0, 0, 0))
    frames[t] = np.asarray(im)
  return frames
