"""Writing files so that no partial output ever looks complete.

Every writer in the project writes to a temporary name in the target folder and renames it
into place when the content is complete (rename is atomic on POSIX within a folder).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
  """Yields a temporary path next to `path`; renames it onto `path` if the block succeeds.

  On an exception the temporary file is removed and `path` is left untouched.
  """
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
  os.close(fd)
  tmp = Path(tmp)
  try:
    yield tmp
    # mkstemp makes the file private (0600); give the result the usual umask permissions.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, path)
  except BaseException:
    tmp.unlink(missing_ok=True)
    raise


def write_json(path: str | os.PathLike, obj: Any) -> None:
  """Writes `obj` as indented JSON, atomically."""
  with atomic_path(path) as tmp:
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def read_json(path: str | os.PathLike) -> Any:
  """The JSON in `path`; UserError naming the file when it is not valid JSON."""
  from doi_jax.errors import UserError
  try:
    return json.loads(Path(path).read_text())
  except json.JSONDecodeError as e:
    raise UserError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None


def _json_default(x: Any) -> Any:
  if hasattr(x, "tolist"):
    return x.tolist()
  if isinstance(x, Path):
    return str(x)
  raise TypeError(f"not JSON serialisable: {type(x).__name__}")


class JsonlWriter:
  """Appends one JSON object per line and flushes, so a killed run keeps what it logged."""

  def __init__(self, path: str | os.PathLike):
    self.path = Path(path)
    self.path.parent.mkdir(parents=True, exist_ok=True)
    self._f = open(self.path, "a", encoding="utf-8")

  def write(self, record: dict) -> None:
    self._f.write(json.dumps(record, default=_json_default, sort_keys=True) + "\n")
    self._f.flush()

  def close(self) -> None:
    self._f.close()

  def __enter__(self) -> "JsonlWriter":
    return self

  def __exit__(self, *exc) -> None:
    self.close()


def replace_folder(new: str | os.PathLike, dest: str | os.PathLike) -> None:
  """Puts the folder `new` at `dest`; the earlier `dest` (if any) is removed only once `new` is in place."""
  import shutil
  new, dest = Path(new), Path(dest)
  old = dest.with_name(dest.name + ".old")
  shutil.rmtree(old, ignore_errors=True)
  if dest.exists():
    dest.rename(old)
  new.rename(dest)
  shutil.rmtree(old, ignore_errors=True)
