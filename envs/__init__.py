"""MJX environments in the `brax.envs.base.Env` interface.

`envs.make(name, **config_overrides)` builds a registered env; names: solo12_locomotion, solo12_obstacle.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from doi_jax.errors import UserError

# name -> defaults that differ from LocomotionConfig's
_REGISTRY: dict[str, dict[str, Any]] = {
    "solo12_locomotion": {},
    "solo12_obstacle": {"obstacle_height": 0.3},
}

NAMES = tuple(_REGISTRY)


def make(name: str, **config_overrides: Any):
  """The env `name` with its LocomotionConfig fields overridden (`reward` may be a RewardConfig or a dict)."""
  from envs.solo12 import LocomotionConfig, RewardConfig, Solo12Locomotion  # lazy: importing envs stays cheap

  if name not in _REGISTRY:
    raise UserError(f"unknown env {name!r}; known: {', '.join(NAMES)}")
  fields = {f.name for f in dataclasses.fields(LocomotionConfig)}
  unknown = sorted(set(config_overrides) - fields)
  if unknown:
    raise UserError(f"env {name!r}: unknown config field(s) {', '.join(unknown)}; "
                    f"LocomotionConfig fields: {', '.join(sorted(fields))}")
  kwargs = {**_REGISTRY[name], **config_overrides}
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
    raise UserError("env 'solo12_obstacle' needs obstacle_height (m), e.g. 0.3 or 0.6")
  return Solo12Locomotion(LocomotionConfig(**kwargs))
