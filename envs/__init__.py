"""MJX environments in the `brax.envs.base.Env` interface, and the one registry of every env the project knows.

    envs.make(name, **overrides)          the env `name` with its config fields overridden
    envs.names()  (or envs.NAMES)         registered names, in registration order
    envs.projection(name)                 observation indices of Π(s), what the DOI classifier sees, or None
    envs.disc_projection(name)            observation indices the DOI discriminator sees (None: Π(s)'s)
    envs.projection_attrs(name)           both, as the dataset attributes `doi collect` writes
    envs.observation_names(name)          one name per observation entry, or None
    envs.render_fn(name)                  `fn(qpos [T, nq], height=, width=, **scene) -> uint8[T, H, W, 3]`, or None
    envs.config_fields(name)              the override names `make` accepts (None: not known in advance)
    envs.register(name, factory, ...)     adds an env, from your own code too (see `register`)

Built in: solo12_locomotion, solo12_obstacle (envs.solo12), walker2d, halfcheetah, ant (envs.d4rl), point2d (envs.point). Unknown names,
unknown config fields and bad values raise `doi_jax.errors.UserError` naming the env and the field. Importing this
package is cheap: every built-in factory and lookup imports its env module (MuJoCo, MJX, JAX) only when called.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from typing import Any, Callable, Sequence, Union

from doi_jax.errors import UserError

# A value given to `register`, or a zero-argument callable that returns it (looked up when first needed)
Lazy = Union[Sequence[Any], Callable[[], Sequence[Any]], None]


@dataclasses.dataclass(frozen=True)
class EnvSpec:
  """One registered env: how to make it and what collection / evaluation need to know about its observations."""

  name: str
  factory: Callable[..., Any]
  """`factory(**overrides) -> brax.envs.base.Env`."""
  projection: Lazy = None
  disc_projection: Lazy = None
  obs_names: Lazy = None
  render: Callable[..., Any] | None = None
  description: str = ""
  fields: Lazy = None
  render_needs_gl: bool = True


_REGISTRY: dict[str, EnvSpec] = {}


def register(name: str, factory: Callable[..., Any], *, projection: Lazy = None, disc_projection: Lazy = None,
             obs_names: Lazy = None, render: Callable[..., Any] | None = None, description: str = "", fields: Lazy = None,
             render_needs_gl: bool = True, replace: bool = False) -> EnvSpec:
  """Registers `factory` under `name`, so that `envs.make(name, **overrides)` returns `factory(**overrides)`.

  factory: returns a `brax.envs.base.Env` (jit/vmap-able reset and step; `done` 1 on termination or time-out and
    `info["truncation"]` 1 on time-out, as the built-in envs). A factory without `**kwargs` gets a UserError naming
    the field for an override it has no parameter for; one with `**kwargs` checks its overrides itself (raise
    UserError for bad ones).
  projection: Π(s), the observation indices the DOI state classifier (and, without `disc_projection`, the
    discriminator) sees (ints), or a zero-argument callable returning them (so that registering does not import
    the env's module). `doi collect` writes it as the datasets' `projection` attribute.
  disc_projection: the observation indices the DOI discriminator sees, when not Π(s)'s (ints or a callable);
    written as the datasets' `disc_projection` attribute. E.g. the whole observation for the classifier, which must
    tell the expert's states from the rest, and a few task-level quantities for the discriminator, which defines
    what makes skills differ.
  obs_names: one name per observation entry (or a callable returning them).
  render: `fn(qpos [T, nq], height=240, width=320, **scene) -> uint8[T, H, W, 3]` for videos.
  render_needs_gl: whether `render` draws with MuJoCo's OpenGL renderer (then the commands choose MUJOCO_GL
    before mujoco is imported); False for a renderer that draws by itself, as point2d's.
  fields: the override names the factory accepts (or a callable returning them), for `config_fields`; default:
    the factory's keyword parameters (unknown if it takes **kwargs).
  replace: allow replacing an env registered under the same name (otherwise that is a UserError).
  """
  if not isinstance(name, str) or not name or name != name.strip() or any(c.isspace() for c in name):
    raise UserError(f"envs.register: name must be a non-empty string without spaces (got {name!r})")
  if not callable(factory):
    raise UserError(f"envs.register({name!r}): factory must be callable (got {type(factory).__name__})")
  if name in _REGISTRY and not replace:
    raise UserError(f"envs.register: env {name!r} is already registered (pass replace=True to replace it)")
  if render is not None and not callable(render):
    raise UserError(f"envs.register({name!r}): render must be callable or None")
  spec_ = EnvSpec(name=name, factory=factory,
                  projection=projection if projection is None or callable(projection) else tuple(projection),
                  disc_projection=(disc_projection if disc_projection is None or callable(disc_projection)
                                   else tuple(disc_projection)),
                  obs_names=obs_names if obs_names is None or callable(obs_names) else tuple(obs_names),
                  render=render, description=description,
                  fields=fields if fields is None or callable(fields) else tuple(fields),
                  render_needs_gl=bool(render_needs_gl))
  proj = None if callable(projection) else _check_projection(name, spec_.projection)
  disc = None if callable(disc_projection) else _check_projection(name, spec_.disc_projection, "disc_projection")
  obs = None if callable(obs_names) else _check_obs_names(name, spec_.obs_names)
  for what, cols in (("projection", proj), ("disc_projection", disc)):
    if cols and obs is not None and max(cols) >= len(obs):
      raise UserError(f"envs.register({name!r}): {what} index {max(cols)} is out of range for "
                      f"{len(obs)} observation names")
  _REGISTRY[name] = spec_
  return spec_


def unregister(name: str) -> None:
  """Removes a registered env (UserError if there is none of that name)."""
  spec(name)
  del _REGISTRY[name]


def names() -> tuple[str, ...]:
  """The registered env names, in registration order."""
  return tuple(_REGISTRY)


def __getattr__(attr: str):
  if attr == "NAMES":  # kept as an attribute; computed, so that it includes envs registered later
    return names()
  raise AttributeError(f"module 'envs' has no attribute {attr!r}")


def spec(name: str) -> EnvSpec:
  """The registration of `name` (UserError for an unknown name)."""
  if name not in _REGISTRY:
    raise UserError(f"unknown env {name!r}; known: {', '.join(names())}")
  return _REGISTRY[name]


def make(name: str, /, **overrides: Any):
  """The env `name` with its config fields overridden (UserError for an unknown name, field or value)."""
  s = spec(name)
  accepted = _named_parameters(s.factory)
  if accepted is not None:
    unknown = sorted(set(overrides) - accepted)
    if unknown:
      raise UserError(f"env {name!r}: unknown config field(s) {', '.join(unknown)}; accepted: "
                      f"{', '.join(sorted(accepted)) or '(none)'}")
  return s.factory(**overrides)


def projection(name: str) -> list[int] | None:
  """Π(s) of env `name`: the observation indices that the DOI classifier sees (None if not registered)."""
  s = spec(name)
  return None if s.projection is None else list(_check_projection(name, _resolve(s.projection)))


def disc_projection(name: str) -> list[int] | None:
  """The observation indices of env `name` that the DOI discriminator sees, or None: Π(s)'s (`projection`)."""
  s = spec(name)
  return (None if s.disc_projection is None
          else list(_check_projection(name, _resolve(s.disc_projection), "disc_projection")))


def projection_attrs(name: str) -> dict[str, list[int]]:
  """The dataset attributes `projection` and `disc_projection` that `doi collect` writes for env `name` (each only
  where the registry has it)."""
  out = {}
  if (proj := projection(name)) is not None:
    out["projection"] = proj
  if (disc := disc_projection(name)) is not None:
    out["disc_projection"] = disc
  return out


def observation_names(name: str) -> list[str] | None:
  """One name per observation entry of env `name` (None if not registered)."""
  s = spec(name)
  return None if s.obs_names is None else list(_check_obs_names(name, _resolve(s.obs_names)))


def render_fn(name: str) -> Callable[..., Any] | None:
  """The frame renderer of env `name` (None if it has none)."""
  return spec(name).render


def config_fields(name: str) -> frozenset[str] | None:
  """The override names `make(name, ...)` accepts, or None when not known in advance (a factory with **kwargs
  registered without `fields`). Lets a caller pass an option only to the envs that have it."""
  s = spec(name)
  if s.fields is not None:
    return frozenset(_resolve(s.fields))
  return None if (accepted := _named_parameters(s.factory)) is None else frozenset(accepted)


def _resolve(value: Lazy):
  return value() if callable(value) else value


def _check_projection(name: str, value, what: str = "projection") -> tuple[int, ...] | None:
  if value is None:
    return None
  value = tuple(value)
  if not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in value):
    raise UserError(f"env {name!r}: {what} must be observation indices (ints >= 0), got {value!r}")
  if len(set(value)) != len(value):
    raise UserError(f"env {name!r}: {what} repeats indices: {list(value)}")
  return value


def _check_obs_names(name: str, value) -> tuple[str, ...] | None:
  if value is None:
    return None
  value = tuple(value)
  if not all(isinstance(n, str) for n in value):
    raise UserError(f"env {name!r}: obs_names must be strings")
  return value


def _named_parameters(fn: Callable[..., Any]) -> set[str] | None:
  """The keyword parameters of fn, or None if it takes **kwargs (or has no inspectable signature)."""
  try:
    params = inspect.signature(fn).parameters.values()
  except (TypeError, ValueError):
    return None
  if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
    return None
  keyword = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
  return {p.name for p in params if p.kind in keyword}


# --- Solo12 (envs.solo12) ---------------------------------------------------------------------------------------------
# name -> defaults that differ from LocomotionConfig's
_SOLO12_DEFAULTS: dict[str, dict[str, Any]] = {
    "solo12_locomotion": {},
    "solo12_obstacle": {"obstacle_height": 0.05, "obstacle_width": 0.3},  # as `doi eval`'s obstacle test
}


def _make_solo12(name: str, /, **config_overrides: Any):
  """The Solo12 env `name` with its LocomotionConfig fields overridden (`reward` may be a RewardConfig or a dict)."""
  from envs.solo12 import LocomotionConfig, RewardConfig, Solo12Locomotion  # lazy: importing envs stays cheap

  fields = {f.name for f in dataclasses.fields(LocomotionConfig)}
  unknown = sorted(set(config_overrides) - fields)
  if unknown:
    raise UserError(f"env {name!r}: unknown config field(s) {', '.join(unknown)}; "
                    f"LocomotionConfig fields: {', '.join(sorted(fields))}")
  kwargs = {**_SOLO12_DEFAULTS[name], **config_overrides}
  if isinstance(kwargs.get("reward"), dict):
    rfields = {f.name for f in dataclasses.fields(RewardConfig)}
    bad = sorted(set(kwargs["reward"]) - rfields)
    if bad:
      raise UserError(f"env {name!r}: unknown reward field(s) {', '.join(bad)}; RewardConfig fields: "
                      f"{', '.join(sorted(rfields))}")
    kwargs["reward"] = RewardConfig(**kwargs["reward"])
  for k in ("command_vx", "command_vy", "command_wz", "friction_range", "added_mass_range", "fixed_command"):
    if isinstance(kwargs.get(k), list):
      kwargs[k] = tuple(kwargs[k])
  if name == "solo12_obstacle" and kwargs.get("obstacle_height") is None:
    raise UserError("env 'solo12_obstacle' needs obstacle_height (m), e.g. 0.05")
  return Solo12Locomotion(LocomotionConfig(**kwargs))


def _solo12_projection() -> tuple[int, ...]:
  from envs.solo12.constants import PROJECTION_INDICES
  return tuple(PROJECTION_INDICES)


def _solo12_obs_names() -> tuple[str, ...]:
  """`<slice name>_<i>` in observation order (the names `doi collect` has always written)."""
  from envs.solo12.constants import OBS_SLICES
  out: list[str] = []
  for key, sl in sorted(OBS_SLICES.items(), key=lambda kv: kv[1].start):
    out += [f"{key}_{i}" for i in range(sl.stop - sl.start)]
  return tuple(out)


def _solo12_fields() -> tuple[str, ...]:
  from envs.solo12 import LocomotionConfig
  return tuple(f.name for f in dataclasses.fields(LocomotionConfig))


def _solo12_render(qpos, **kw):
  from envs.solo12.render import render_frames
  return render_frames(qpos, **kw)


for _name, _what in (("solo12_locomotion", "Solo12 quadruped, velocity tracking"),
                     ("solo12_obstacle", "Solo12 quadruped, a box across the path (obstacle_height × obstacle_width m)")):
  register(_name, functools.partial(_make_solo12, _name), projection=_solo12_projection,
           obs_names=_solo12_obs_names, render=_solo12_render, fields=_solo12_fields, description=_what)


# --- D4RL locomotion (envs.d4rl) --------------------------------------------------------------------------------------
def _make_d4rl(name: str, /, **overrides: Any):
  from envs import d4rl
  return d4rl.make(name, **overrides)


def _d4rl_layout(name: str, key: str):
  def get():
    from envs.d4rl.layouts import LAYOUTS
    return LAYOUTS[name][key]
  return get


def _d4rl_fields(name: str):
  def get():
    from envs import d4rl
    return tuple(f.name for f in dataclasses.fields(d4rl.module(name).CONFIG))
  return get


def _d4rl_render(name: str):
  def render(qpos, **kw):
    from envs import d4rl
    return d4rl.render_frames(name, qpos, **kw)
  return render


for _name, _what in (("walker2d", "D4RL / gym Walker2d-v2 (17-d observation)"),
                     ("halfcheetah", "D4RL / gym HalfCheetah-v2 (17-d observation)"),
                     ("ant", "D4RL / gym Ant-v2 (111-d observation; contact forces 0 as in D4RL's data)")):
  register(_name, functools.partial(_make_d4rl, _name), projection=_d4rl_layout(_name, "classifier_projection"),
           disc_projection=_d4rl_layout(_name, "projection"),
           obs_names=_d4rl_layout(_name, "obs_names"), render=_d4rl_render(_name), fields=_d4rl_fields(_name),
           description=_what)

del _name, _what


# --- a point mass (envs.point): skill discovery in seconds -------------------------------------------------------------
def _make_point(**overrides: Any):
  from envs import point
  return point.make(**overrides)


def _point_fields() -> tuple[str, ...]:
  from envs.point import PointConfig
  return tuple(f.name for f in dataclasses.fields(PointConfig))


def _point_render(qpos, **kw):
  from envs.point import render_frames
  return render_frames(qpos, **kw)


register("point2d", _make_point, projection=(0, 1), obs_names=("x", "y"), fields=_point_fields, render=_point_render,
         render_needs_gl=False, description="a point mass in a walled square (no task reward): `doi dads` in seconds")
