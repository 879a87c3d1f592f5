"""The converted form shared by the readers: `Source`, Minari folder recognition, and the flag/vector reads."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import numpy as np

from doi_jax import dataset
from doi_jax.errors import UserError

_EPISODE = re.compile(r"episode_(\d+)")


@dataclasses.dataclass
class Source:
  """An external dataset converted to this project's layout (not yet validated)."""
  path: str                       # what messages name
  format: str                     # "d4rl" | "minari"
  arrays: dict[str, np.ndarray]   # observations, actions, next_observations, terminals, timeouts, [rewards], infos/*
  attrs: dict[str, Any]
  notes: list[str] = dataclasses.field(default_factory=list)

  @property
  def obs_dim(self) -> int:
    return int(self.arrays["observations"].shape[1])


# ------------------------------------------------------------------ recognising a format
def is_minari_folder(path: str | Path) -> bool:
  """Whether `path` is a Minari dataset folder (ROOT with data/, or its data/ folder)."""
  p = Path(path)
  return p.is_dir() and any((p / sub).is_file() for sub in (
      "data/main_data.hdf5", "main_data.hdf5", "data/metadata.json", "metadata.json"))


def _flags(f, path: str, key: str) -> np.ndarray:
  arr = dataset._read(f, path, key, None, "b")
  if arr.ndim == 2 and arr.shape[1] == 1:
    arr = arr[:, 0]
  if arr.ndim != 1:
    raise UserError(f"{path}: {key!r} has rank {arr.ndim} (shape {arr.shape}), expected rank 1")
  return np.asarray(arr, bool)


def _vector(f, path: str, key: str, kind: str) -> np.ndarray:
  arr = dataset._read(f, path, key, None, kind)
  if arr.ndim == 2 and arr.shape[1] == 1:
    arr = arr[:, 0]
  if arr.ndim != 1:
    raise UserError(f"{path}: {key!r} has rank {arr.ndim} (shape {arr.shape}), expected rank 1")
  return arr
