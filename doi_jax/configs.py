"""Named configurations and command-line overrides.

Hyper-parameters are typed (frozen) dataclasses with a docstring per field. A named config
(`default` for a 2-core CPU, `paper` for the paper's scale on a GPU) is just an instance.
Any field can be overridden on the command line: `--field value`, nested as
`--section.field value`; a boolean field is a flag pair `--field` / `--no-field` (parsed by tyro,
which also writes `--help` from the docstrings).
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, Mapping, Sequence, TypeVar

import tyro

from doi_jax.errors import UserError

T = TypeVar("T")


def pick(named: Mapping[str, T], name: str, what: str = "config") -> T:
  """Returns `named[name]` or raises a UserError that lists the known names."""
  if name not in named:
    raise UserError(f"unknown {what} {name!r}; known: {', '.join(sorted(named))}")
  return named[name]


def override(default: T, args: Sequence[str], prog: str, description: str | None = None) -> T:
  """Parses `args` as overrides of the dataclass instance `default` (tyro)."""
  return tyro.cli(type(default), default=default, args=list(args), prog=prog, description=description)


def to_dict(cfg: Any) -> dict:
  """A JSON-ready dict of a (nested) dataclass config."""
  return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def from_dict(cls: type[T], d: Mapping[str, Any]) -> T:
  """Rebuilds a nested dataclass config from `to_dict`'s output (unknown keys are an error)."""
  kwargs = {}
  fields = {f.name: f for f in dataclasses.fields(cls)}
  for k, v in d.items():
    if k not in fields:
      raise UserError(f"config field {k!r} is not a field of {cls.__name__}")
    ftype = fields[k].type
    sub = _dataclass_type(cls, k)
    if sub is not None and isinstance(v, Mapping):
      v = from_dict(sub, v)
    elif isinstance(v, list):
      v = tuple(v)
    kwargs[k] = v
  return cls(**kwargs)


def _dataclass_type(cls: type, name: str):
  import typing
  hints = typing.get_type_hints(cls)
  t = hints.get(name)
  return t if dataclasses.is_dataclass(t) else None
