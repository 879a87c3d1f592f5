"""D4RL HDF5 files as this project's arrays (`read_d4rl`).

D4RL (the files of d4rl's `get_dataset`): flat keys `observations` [N, D], `actions` [N, A], `rewards` [N],
`terminals` [N], `timeouts` [N], optional `next_observations` [N, D], `infos/*` [N, ...] and `metadata/*`.
Rows are transitions in episode order; an episode ends at a row with `terminals` or `timeouts` (or at the
file's last row). Without `next_observations`, s' of a row is the next row's observation within the episode:
  - the last row of an episode cut by a time limit (and the file's last row when it ends no episode) has no
    successor in the file: it is dropped, and the row before it, the episode's new last row, becomes its
    time-out (d4rl's `qlearning_dataset` drops the same rows);
  - a terminal row is kept with s' = s: DOI never bootstraps from s' after a termination (not_terminal = 0),
    so the value is unused.
With `next_observations` nothing is derived or dropped. Numeric and boolean `infos/*` pass through; `metadata/*`
scalars (the algorithm, the iteration, ...) are kept in the attribute `source_metadata` (JSON).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from doi_jax import dataset
from doi_jax.errors import UserError
from doi_jax.external_data._source import Source, _flags, _vector


def read_d4rl(path: str | Path) -> Source:
  """A D4RL HDF5 file as this project's arrays (see the module docstring for the rows derived and dropped)."""
  import h5py
  path = str(path)
  with dataset._open(path, "D4RL dataset") as f:
    obs = dataset._read(f, path, "observations", 2, "f")
    n, d = obs.shape
    if n == 0:
      raise UserError(f"{path}: 'observations' is empty (0 rows)")
    actions = dataset._read(f, path, "actions", None, "f")
    if actions.ndim == 1:
      actions = actions[:, None]
    if actions.ndim != 2:
      raise UserError(f"{path}: 'actions' has rank {actions.ndim} (shape {actions.shape}), expected rank 2")
    terminals = _flags(f, path, "terminals")
    timeouts = _flags(f, path, "timeouts")
    rewards = _vector(f, path, "rewards", "num") if "rewards" in f else None
    next_obs = dataset._read(f, path, "next_observations", 2, "f") if "next_observations" in f else None
    for key, arr in (("actions", actions), ("next_observations", next_obs), ("terminals", terminals),
                     ("timeouts", timeouts), ("rewards", rewards)):
      if arr is not None and arr.shape[0] != n:
        raise UserError(f"{path}: ragged lengths: {key!r} has {arr.shape[0]} rows, 'observations' has {n}")
    infos = {k: v for k, v in dataset._read_infos(f, path, n).items() if v.dtype.kind in "biuf"}
    attrs = {k: dataset._attr_value(v) for k, v in f.attrs.items()}
    meta = {}
    if isinstance(f.get("metadata"), h5py.Group):
      f["metadata"].visititems(lambda name, node: _scalar_into(meta, name, node))
  notes = []
  arrays = {"observations": obs, "actions": actions}
  starts = dataset.episode_starts(terminals, timeouts)
  episode = np.cumsum(starts) - 1
  idx = np.arange(n)
  timestep = idx - np.maximum.accumulate(np.where(starts, idx, 0))
  if next_obs is None:
    ends = terminals | timeouts
    open_end = not ends[-1]
    ends[-1] = True                      # the file's last row ends its episode
    keep = ~ends | terminals             # rows with a successor in the file, and terminal rows (s' unused)
    next_obs = np.empty_like(obs)
    next_obs[:-1] = obs[1:]
    next_obs[terminals] = obs[terminals]
    timeouts = timeouts.copy()
    dropped = np.flatnonzero(~keep)
    before = dropped[dropped > 0] - 1
    timeouts[before[~ends[before]]] = True   # the episode's new last row is its time-out
    tail = ", and the file's last row" if open_end else ""
    notes.append(
        f"{path}: no 'next_observations': s' is the next row of the episode; dropped {dropped.size} of {n} rows "
        f"with no successor in the file (the last row of each episode cut by a time limit{tail}); terminal rows "
        f"are kept with s' = s")
    attrs["dropped_rows"] = int(dropped.size)
  else:
    keep = np.ones(n, bool)
  arrays.update(next_observations=next_obs, terminals=terminals, timeouts=timeouts)
  if rewards is not None:
    arrays["rewards"] = rewards
  for k, v in infos.items():
    arrays[f"infos/{k}"] = v
  arrays.setdefault("infos/episode", episode.astype(np.int64))
  arrays.setdefault("infos/timestep", timestep.astype(np.int64))
  arrays = {k: v[keep] for k, v in arrays.items()}
  if not arrays["observations"].shape[0]:
    raise UserError(f"{path}: no transition is left: every episode is a single row cut by a time limit")
  if meta:
    attrs["source_metadata"] = json.dumps(meta, default=str)
  env = attrs.get("env") or next((meta[k] for k in ("env", "env_name", "env_id") if isinstance(meta.get(k), str)), None)
  if env:
    attrs["env"] = env
  attrs.update(source_format="d4rl", source=str(Path(path).resolve()))
  return Source(path=path, format="d4rl", arrays=arrays, attrs=attrs, notes=notes)


def _scalar_into(out: dict, name: str, node) -> None:
  import h5py
  if isinstance(node, h5py.Dataset) and node.shape == ():
    out[name] = dataset._attr_value(node[()])
