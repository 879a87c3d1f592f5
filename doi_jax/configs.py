"""Named configurations, command-line parsing and overrides: one pattern for every command.

Hyper-parameters are typed (frozen) dataclasses with a docstring per field. A named config
(`default` for a 2-core CPU, `paper` for the paper's scale on a GPU) is just an instance.

A command (`doi train`, `doi collect`) is a frozen dataclass too: its own options (paths, flags),
a `config: Literal[<names>]` field and a `cfg` field holding the config dataclass, flattened into
the command's options (`tyro.conf.arg(name="")`), and a `validate()` that raises UserError.
`parse_command` picks the named config given by `--config NAME` as the *defaults* of `cfg` and lets
tyro parse the whole command line against them, so `--help` lists every option with the default
of the chosen config (`doi train --config paper --help` shows the paper's). Any field can be
overridden: `--field value`, nested as `--section.field value`; a boolean field is a flag pair
`--field` / `--no-field`. (tyro's own `overridable_config_cli` selects the base config with a
positional subcommand, `doi train paper ...`; ours keeps the `--config NAME` spelling.)

From Python, `resolve(named, config, overrides)` does the same: a name or a config instance, then
keyword overrides (nested dataclasses as dicts).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import typing
from typing import Any, Literal, Mapping, Sequence, TypeVar

import numpy as np

import tyro

from doi_jax.errors import UserError


def _paragraphs(text: str) -> str:
  """A docstring's wrapped lines joined into paragraphs: blank lines separate paragraphs, and a line that starts a
  list item ("- ", "* ", "1. ") starts a line of its own."""
  import re
  import textwrap
  first, brk, rest = text.partition("\n")
  lines = [first.strip(), *textwrap.dedent(rest).splitlines()] if brk else [text.strip()]
  out: list[str] = []
  for line in (ln.rstrip() for ln in lines):
    if not line:
      if out and out[-1] != "\n\n":
        out.append("\n\n")
    elif out and out[-1] != "\n\n" and not re.match(r"\s*([-*•]|\d+[.)])\s", line):
      glued = re.search(r"[A-Za-z]-$", out[-1]) is not None  # "heavy-" + "tailed": a compound word's wrap
      out.append(("" if glued else " ") + line.strip())
    else:
      out.append(("" if not out or out[-1] == "\n\n" else "\n") + line)
  return "".join(out).strip()


def _join_docstring_lines() -> None:
  """Help texts as paragraphs: tyro keeps a field docstring's line break wherever the next line does not start with
  a letter, and the continuation lines of our docstrings start with their indentation, so every source line break
  showed in --help. (tyro's helper is private: where it is absent, help keeps the source line breaks.)"""
  strings = getattr(tyro, "_strings", None)
  if getattr(strings, "remove_single_line_breaks", None) is not None:
    strings.remove_single_line_breaks = _paragraphs


_join_docstring_lines()

T = TypeVar("T")


def pick(named: Mapping[str, T], name: str, what: str = "config") -> T:
  """Returns `named[name]` or raises a UserError that lists the known names."""
  if name not in named:
    raise UserError(f"unknown {what} {name!r}; known: {', '.join(sorted(named))}")
  return named[name]


def override(default: T, args: Sequence[str], prog: str, description: str | None = None) -> T:
  """Parses `args` as overrides of the dataclass instance `default` (tyro)."""
  return tyro.cli(type(default), default=default, args=list(args), prog=prog, description=description)


C = TypeVar("C")


def config_name_of(args: Sequence[str], default: str = "default") -> str:
  """The value of `--config NAME` (or `--config=NAME`) in `args`, else `default`; other options are left alone."""
  pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
  pre.add_argument("--config", default=default)
  known, _ = pre.parse_known_args(list(args))
  return known.config


def parse_command(cls: type[C], named: Mapping[str, Any], args: Sequence[str], prog: str,
                  description: str | None = None, default: str = "default") -> C:
  """Parses a command line into the command dataclass `cls` (fields `config` and `cfg`, see the module doc).

  `--config NAME` selects `named[NAME]` (UserError listing the names if unknown) as the defaults of `cls.cfg`;
  every other option overrides them. `--help` (SystemExit 0) lists them all; a malformed option is tyro's usage
  error (SystemExit 2). The result is not validated: call its `validate()`.
  """
  name = config_name_of(args, default)
  base = pick(named, name)
  return tyro.cli(cls, default=cls(config=name, cfg=base), args=list(args), prog=prog, description=description)


def replace(cfg: T, overrides: Mapping[str, Any], prefix: str = "") -> T:
  """`cfg` with the fields in `overrides` replaced; a nested dataclass field takes a dict of its own overrides.

  Every value is checked against its field's type before anything uses it (UserError naming the field): an int,
  float, str or bool field takes a value of that type (NumPy scalars as Python's, an int for a float field; a
  bool or a str is not a number, 2.5 or 16.0 not an integer; a path will do for a str), a `tuple[X, ...]` field a
  list, tuple or array of them or one value (a 1-tuple), a Literal field one of its choices. Lists become tuples,
  and ints floats where the field is a float: the same config as the command line's. UserError for a name that is
  not a field."""
  if not overrides:
    return cfg
  cls = type(cfg)
  fields = {f.name for f in dataclasses.fields(cls)}
  hints = typing.get_type_hints(cls)
  kwargs = {}
  for k, v in overrides.items():
    if k not in fields:
      raise UserError(f"{k!r} is not a field of {cls.__name__}; known: {', '.join(sorted(fields))}")
    current = getattr(cfg, k)
    if dataclasses.is_dataclass(current) and isinstance(v, Mapping):
      v = replace(current, v, prefix=f"{prefix}{k}.")
    else:
      v = _coerce(hints.get(k), v, prefix + k)
    kwargs[k] = v
  return dataclasses.replace(cfg, **kwargs)


def resolve(named: Mapping[str, T], config: "str | T", overrides: Mapping[str, Any] | None = None,
            what: str = "config") -> tuple[str | None, T]:
  """(name or None, config) from a named config's name or a config instance, plus `overrides` (see `replace`)."""
  if isinstance(config, str):
    name, base = config, pick(named, config, what)
  elif dataclasses.is_dataclass(config) and not isinstance(config, type):
    name, base = None, config
  else:
    raise UserError(f"{what} must be a name ({', '.join(sorted(named))}) or a config instance, got "
                    f"{type(config).__name__}")
  return name, replace(base, overrides or {})


def _plain(v: Any) -> Any:
  """NumPy (and JAX) scalars as Python's, arrays as lists (a 0-d array as its scalar)."""
  if isinstance(v, np.generic):
    return v.item()
  if not isinstance(v, (str, bytes)) and hasattr(v, "__array__") and hasattr(v, "shape"):
    a = np.asarray(v)
    return a.item() if a.ndim == 0 else a.tolist()
  return v


def _scalar(hint: Any, v: Any) -> tuple[bool, Any]:
  """(whether `v` is a value of the scalar type `hint`, `v` as one: an int for a float field becomes a float)."""
  v = _plain(v)
  if typing.get_origin(hint) is Literal:
    return any(v == a and type(v) is type(a) for a in typing.get_args(hint)), v
  if hint is float and isinstance(v, (int, float)) and not isinstance(v, bool):
    return True, float(v)
  if hint is str and isinstance(v, os.PathLike):  # a path for a path field
    return True, os.fspath(v)
  if hint in (int, float, str, bool):
    return _is_of(hint, v), v
  return True, v  # a type this check does not know: the dataclass (its validate) decides


def _coerce(hint: Any, v: Any, name: str) -> Any:
  """`v` as a value of a field of type `hint` (see `replace`); UserError naming the field `name` otherwise."""
  if dataclasses.is_dataclass(hint):
    if not isinstance(v, hint):
      raise UserError(f"config field {name!r} is {v!r}, not a dict of {hint.__name__}'s fields or a {hint.__name__}")
    return v
  if typing.get_origin(hint) is tuple:
    args = typing.get_args(hint)
    v = _plain(v)
    items = list(v) if isinstance(v, (list, tuple)) else [v]  # one value: a 1-tuple
    types = [args[0]] * len(items) if len(args) == 2 and args[1] is Ellipsis else list(args)
    want = _type_name(hint) or _tuple_name(args)
    if len(types) != len(items):
      raise UserError(f"config field {name!r} is {v!r}, not {want}")
    out = []
    for t, x in zip(types, items):
      ok, x = _scalar(t, x)
      if not ok:
        raise UserError(f"config field {name!r} is {v!r}, not {want}" + (
            f" ({x!r} is not {_type_name(t) or _choices(t)})" if isinstance(v, (list, tuple)) else ""))
      out.append(x)
    return tuple(out)
  ok, v2 = _scalar(hint, v)
  if not ok:
    raise UserError(f"config field {name!r} is {v!r}, not {_type_name(hint) or _choices(hint)}")
  return v2


def _choices(hint: Any) -> str:
  """How a message names the values of a Literal type (or the type itself)."""
  if typing.get_origin(hint) is Literal:
    return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
  return getattr(hint, "__name__", str(hint))


def _tuple_name(args: tuple) -> str:
  """A fixed-length tuple type's name in a message: "a list of 2 numbers"."""
  names = {_type_name(t) for t in args}
  if len(names) == 1 and (one := names.pop()) is not None:
    items = {"an integer": "integers", "a number": "numbers", "a string": "strings", "true or false": "booleans"}
    return f"a list of {len(args)} {items.get(one, one)}"
  return f"a list of {len(args)} values"


def to_dict(cfg: Any) -> dict:
  """A JSON-ready dict of a (nested) dataclass config."""
  return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def from_dict(cls: type[T], d: Mapping[str, Any]) -> T:
  """Rebuilds a nested dataclass config from `to_dict`'s output. Unknown keys are an error, and so is a value not of
  its field's type where that is int, float, str, bool or a tuple of them (a hand-edited record)."""
  kwargs = {}
  fields = {f.name: f for f in dataclasses.fields(cls)}
  hints = typing.get_type_hints(cls)
  for k, v in d.items():
    if k not in fields:
      raise UserError(f"config field {k!r} is not a field of {cls.__name__}")
    want = _type_name(hints[k])  # None: a type this check does not know (the dataclass then decides)
    if want is not None and not _is_of(hints[k], v):
      raise UserError(f"config field {k!r} is {v!r}, not {want}")
    sub = _dataclass_type(cls, k)
    if sub is not None and isinstance(v, Mapping):
      v = from_dict(sub, v)
    elif isinstance(v, list):
      v = tuple(v)
    kwargs[k] = v
  return cls(**kwargs)


def _is_of(hint, v) -> bool:
  """Whether the JSON value `v` is one of a field of type `hint` (int, float, str, bool, tuple[X, ...])."""
  if typing.get_origin(hint) is tuple:
    args = typing.get_args(hint)
    return isinstance(v, (list, tuple)) and all(_is_of(args[0], x) for x in v)
  if hint is bool:
    return isinstance(v, bool)
  if hint is int:
    return isinstance(v, int) and not isinstance(v, bool)
  if hint is float:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
  return isinstance(v, hint)


def _type_name(hint) -> str | None:
  """How a message names the type `hint`; None for one `_is_of` does not check (unions, literals, dataclasses)."""
  if typing.get_origin(hint) is tuple:
    args = typing.get_args(hint)
    items = {int: "integers", float: "numbers", str: "strings", bool: "booleans"}.get(args[0])
    return f"a list of {items}" if items and len(args) == 2 and args[1] is Ellipsis else None
  return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(hint)


def _dataclass_type(cls: type, name: str):
  import typing
  hints = typing.get_type_hints(cls)
  t = hints.get(name)
  return t if dataclasses.is_dataclass(t) else None
