"""D4RL HDF5 files and Minari dataset folders as DOI data: read as they are, or converted once (`doi convert`).

`doi train --data DIR` reads DIR/offline.hdf5 (D_O) and DIR/expert.hdf5 (D_E); each of the two may be this
project's file, a D4RL file or a Minari dataset folder, or a symlink to one (a folder may also sit at DIR/offline/
and DIR/expert/). The format is recognised from the file itself (`detect`): this project's files carry the
`format_version` attribute; a Minari dataset is a folder (or its main_data.hdf5) whose HDF5 file holds groups
`episode_0, episode_1, ...`; any other HDF5 file is read as D4RL. External data is converted in memory and then
goes through the same checks as this project's files (keys, lengths, dtypes, non-finite values, actions in
[-1, 1], projection indices), with messages that name the source file and key.

    doi convert [--from d4rl|minari] SRC --out DIR (--expert SRC2 | --expert-share F)
                [--projection i,j,k] [--env NAME] [--force]

writes the same conversion as DIR/offline.hdf5 and DIR/expert.hdf5 in this project's format (each written to a
temporary name and renamed; an existing output is refused unless --force), for a one-time conversion of a large
dataset or to fix the projection.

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

Minari (≥ 0.4, HDF5 storage): a dataset folder ROOT holding data/main_data.hdf5, with the metadata in
data/metadata.json (Minari ≥ 0.5; ROOT/metadata.json is accepted too) or in main_data.hdf5's attributes
(Minari 0.4). Episode group `episode_i` holds `observations` [T+1, ...], `actions` [T, A], `rewards`,
`terminations`, `truncations` [T] and optional `infos/*`. Its transitions are (obs[t], a[t], obs[t+1]): no row
is dropped. `terminations` → `terminals`, `truncations` → `timeouts`; an episode whose last step is neither (a
collection that stopped mid-episode) ends with a time-out, since the next group is another episode. A Dict or
Tuple observation space is flattened in the order of the space in metadata.json (gymnasium's `flatten` order;
sorted keys when the metadata has no space), every leaf a real-valued Box; the columns are named in the
attribute `obs_names` (`key[i]`). Any other leaf (Discrete, Text, integer arrays) is refused naming its key, as
are Dict/Tuple/Discrete action spaces and Minari's arrow storage. `infos/*` leaves present in every episode with
one row per step (or per observation) pass through, nested names joined by ".". D_E from a Minari folder is the
states its episodes act from, obs[0..T-1] (the rows' s, as a D4RL file would hold them).

Every converted row carries `infos/episode` (the episode's index in the source) and `infos/timestep` (the step
within the episode) unless the source has infos of these names.

The expert states D_E: a second D4RL file or Minari folder (e.g. D4RL's `-expert-v2` file next to a `-medium-v2`
or `-random-v2` D_O), or `--expert-share F` (`expert_share`): the states of the fraction F of D_O's episodes with
the highest return (undiscounted sum of `rewards`), which stay in D_O, marked by `infos/is_expert`.

The projection Π(s) (the `projection` attribute): `--projection` when given, else the source's own `projection`
attribute, else the env registry's projection of the source's env (`envs.projection(name)`, when the registry
has one; D4RL files name no env, Minari's metadata does: its env_spec id), else all observation columns
(identity). What was chosen is printed as a note.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
import re
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from doi_jax import dataset
from doi_jax.errors import UserError

PROG = "doi convert"
FORMATS = ("d4rl", "minari")
_EPISODE = re.compile(r"episode_(\d+)")
_BOX_LIKE = ("Box",)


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


def detect(path: str | Path) -> str:
  """"native" (this project's file, or anything the native loader should report on: a missing or unreadable
  path), "minari" (a folder, or an HDF5 file with episode_<i> groups) or "d4rl" (any other HDF5 file)."""
  import h5py
  p = Path(path)
  if p.is_dir():
    return "minari"
  if not p.is_file():
    return "native"
  try:
    f = h5py.File(p, "r")
  except OSError:
    return "native"
  with f:
    if "format_version" in f.attrs:
      return "native"
    if any(_EPISODE.fullmatch(k) for k in f.keys()):
      return "minari"
  return "d4rl"


def single_source_message(path: str) -> str:
  fmt = detect(path)
  what = {"d4rl": "a D4RL HDF5 file", "minari": "a Minari dataset folder"}.get(fmt, "an HDF5 file")
  return (f"data {path!r} is {what}, not a data folder: DOI also needs the expert states D_E. Put it (or a symlink "
          f"to it) at DIR/offline.hdf5 and the expert data (e.g. D4RL's -expert-v2 file, or a Minari folder) at "
          f"DIR/expert.hdf5, then `doi train --data DIR`; or convert once: `doi convert {path} --out DIR --expert "
          f"EXPERT` (or `--expert-share F`: the states of the top fraction F of its episodes by return)")


# ------------------------------------------------------------------ D4RL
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


def _scalar_into(out: dict, name: str, node) -> None:
  import h5py
  if isinstance(node, h5py.Dataset) and node.shape == ():
    out[name] = dataset._attr_value(node[()])


# ------------------------------------------------------------------ Minari
def _minari_files(path: str | Path) -> tuple[Path, Path | None, dict]:
  """(main_data.hdf5, the metadata file or None, the metadata) of a Minari dataset folder or its main file."""
  import h5py
  p = Path(path)
  if p.is_file():
    main, data = p, p.parent
  elif (p / "data").is_dir() and is_minari_folder(p / "data"):
    data = p / "data"
    main = data / "main_data.hdf5"
  elif is_minari_folder(p):
    data = p
    main = data / "main_data.hdf5"
  else:
    raise UserError(f"{str(p)!r} is a folder, not an HDF5 file, nor a Minari dataset folder (no data/main_data.hdf5 "
                    f"in it)")
  candidates = [data / "metadata.json"] + ([data.parent / "metadata.json"] if data.name == "data" else [])
  meta_file = next((m for m in candidates if m.is_file()), None)
  meta: dict = {}
  if meta_file is not None:
    try:
      meta = json.loads(meta_file.read_text())
    except (OSError, ValueError) as e:
      raise UserError(f"{meta_file}: not readable JSON ({e})") from None
    if not isinstance(meta, dict):
      raise UserError(f"{meta_file}: expected a JSON object, got {type(meta).__name__}")
  fmt = meta.get("data_format", "hdf5")
  if fmt != "hdf5":
    raise UserError(f"{meta_file}: Minari data_format {fmt!r} is not supported: DOI reads Minari's HDF5 storage "
                    f"(data/main_data.hdf5); re-create the dataset with data_format='hdf5'")
  if not main.is_file():
    raise UserError(f"Minari dataset {str(p)!r}: {str(main)!r} does not exist")
  if meta_file is None:  # Minari 0.4: the metadata are main_data.hdf5's attributes
    try:
      with h5py.File(main, "r") as f:
        meta = {k: dataset._attr_value(v) for k, v in f.attrs.items()}
    except OSError as e:
      raise UserError(f"{str(main)!r} is not a readable HDF5 file ({e})") from None
  return main, meta_file, meta


def _space(meta: dict, key: str, where: str) -> dict | None:
  s = meta.get(key)
  if s is None:
    return None
  if isinstance(s, str):
    try:
      s = json.loads(s)
    except ValueError:
      raise UserError(f"{where}: {key!r} is not a serialised space: {s[:80]!r}") from None
  if not isinstance(s, dict) or "type" not in s:
    raise UserError(f"{where}: {key!r} is not a serialised space: {s!r:.80}")
  return s


def _env_id(meta: dict) -> str | None:
  spec = meta.get("env_spec")
  if isinstance(spec, str):
    try:
      spec = json.loads(spec)
    except ValueError:
      return None
  if isinstance(spec, dict) and isinstance(spec.get("id"), str):
    return spec["id"]
  return None


def _obs_leaves(node, space: dict | None, name: str) -> list[tuple[str, Any]]:
  """(name, h5py dataset) of every leaf of an observation, in the flattening order."""
  import h5py
  if space is None:  # no metadata: the storage's structure, keys sorted (gymnasium sorts a Dict's keys)
    if isinstance(node, h5py.Dataset):
      return [(name, node)]
    keys = list(node.keys())
    if keys and all(re.fullmatch(r"_index_\d+", k) for k in keys):
      keys.sort(key=lambda k: int(k[7:]))
    else:
      keys.sort()
    return [leaf for k in keys for leaf in _obs_leaves(node[k], None, _join(name, k))]
  kind = space.get("type")
  if kind in ("Dict", "Tuple"):
    if not isinstance(node, h5py.Group):
      raise UserError(f"{node.file.filename}: {node.name.lstrip('/')!r} is an array but the observation space is a "
                      f"{kind}")
    sub = space.get("subspaces") or ({} if kind == "Dict" else [])
    items = sub.items() if kind == "Dict" else ((f"_index_{i}", s) for i, s in enumerate(sub))
    out = []
    for k, s in items:
      if k not in node:
        raise UserError(f"{node.file.filename}: missing key {(node.name.lstrip('/') + '/' + k)!r} (a key of the "
                        f"observation space)")
      out += _obs_leaves(node[k], s, _join(name, k))
    return out
  if kind not in _BOX_LIKE:
    raise UserError(f"{node.file.filename}: observation key {name or 'observations'!r} is a {kind} space: "
                    f"unsupported (DOI needs real-valued observations: Box spaces, or Dict/Tuple spaces of Boxes, "
                    f"which are flattened)")
  if not isinstance(node, h5py.Dataset):
    raise UserError(f"{node.file.filename}: {node.name.lstrip('/')!r} is a group but the observation space is a Box")
  return [(name, node)]


def _join(a: str, b: str) -> str:
  return f"{a}.{b}" if a else b


def read_minari(path: str | Path) -> Source:
  """A Minari dataset folder (HDF5 storage) as this project's arrays: one row per step (obs[t], a[t], obs[t+1])."""
  import h5py
  main, meta_file, meta = _minari_files(path)
  where = str(meta_file or main)
  obs_space = _space(meta, "observation_space", where)
  act_space = _space(meta, "action_space", where)
  if act_space is not None and act_space.get("type") != "Box":
    raise UserError(f"{where}: action space {act_space.get('type')!r} is unsupported: DOI needs a Box action space "
                    f"with actions in [-1, 1]")
  fpath = str(main)
  try:
    f = h5py.File(main, "r")
  except OSError as e:
    raise UserError(f"{fpath!r} is not a readable HDF5 file ({e})") from None
  parts: dict[str, list[np.ndarray]] = {k: [] for k in (
      "observations", "actions", "next_observations", "rewards", "terminals", "timeouts", "infos/episode",
      "infos/timestep")}
  info_parts: list[dict[str, np.ndarray]] = []
  names: list[str] | None = None
  empty = 0
  with f:
    episodes = sorted((int(m.group(1)), k) for k in f.keys() if (m := _EPISODE.fullmatch(k)))
    if not episodes:
      raise UserError(f"{fpath}: no episode groups (episode_0, episode_1, ...): not a Minari dataset")
    for key, expected in (("total_episodes", len(episodes)),):
      if isinstance(meta.get(key), int) and meta[key] != expected:
        raise UserError(f"{where}: {key} is {meta[key]} but {fpath} holds {expected} episode groups (an incomplete "
                        f"download or copy?)")
    for ep_id, g in episodes:
      node = f[g]
      if not isinstance(node, h5py.Group):
        raise UserError(f"{fpath}: {g!r} is an array, expected an episode group")
      actions = dataset._read(f, fpath, f"{g}/actions", None, "f")
      if actions.ndim == 0:
        raise UserError(f"{fpath}: '{g}/actions' has rank 0, expected rank 2")
      actions = actions.reshape(actions.shape[0], int(np.prod(actions.shape[1:])))
      steps = actions.shape[0]
      if "observations" not in node:
        raise UserError(f"{fpath}: missing key '{g}/observations'")
      leaves = _obs_leaves(node["observations"], obs_space, "")
      cols, leaf_names = [], []
      for leaf_name, ds in leaves:
        arr = dataset._read(f, fpath, ds.name.lstrip("/"), None, "f")
        if arr.ndim == 0 or arr.shape[0] != steps + 1:
          raise UserError(f"{fpath}: '{ds.name.lstrip('/')}' has {arr.shape[0] if arr.ndim else 0} rows, expected "
                          f"{steps + 1} (one more than the {steps} rows of '{g}/actions': the reset observation "
                          f"and one per step)")
        arr = arr.reshape(steps + 1, int(np.prod(arr.shape[1:])))
        cols.append(arr)
        leaf_names += [f"{leaf_name}[{i}]" for i in range(arr.shape[1])] if leaf_name else [""] * arr.shape[1]
      obs = np.concatenate(cols, axis=1) if len(cols) > 1 else cols[0]
      if names is None:
        names, first = leaf_names, g
      elif leaf_names != names:
        raise UserError(f"{fpath}: '{g}/observations' ({_describe(leaf_names)}) differs from '{first}/observations' "
                        f"({_describe(names)})")
      rewards = _vector(f, fpath, f"{g}/rewards", "num")
      term = _flags(f, fpath, f"{g}/terminations")
      trunc = _flags(f, fpath, f"{g}/truncations")
      for k, arr in (("rewards", rewards), ("terminations", term), ("truncations", trunc)):
        if arr.shape[0] != steps:
          raise UserError(f"{fpath}: ragged lengths: '{g}/{k}' has {arr.shape[0]} rows, '{g}/actions' has {steps}")
      if steps == 0:
        empty += 1
        continue
      for k, arr in (("terminations", term), ("truncations", trunc)):
        early = np.flatnonzero(arr[:-1])
        if early.size:
          raise UserError(f"{fpath}: '{g}/{k}' is true at step {int(early[0])} of {steps}: only an episode's last "
                          f"step may end it")
      timeouts = trunc & ~term
      if not (term[-1] or trunc[-1]):
        timeouts[-1] = True  # stopped mid-episode: the next group is another episode
      parts["observations"].append(obs[:-1])
      parts["next_observations"].append(obs[1:])
      parts["actions"].append(actions)
      parts["rewards"].append(rewards)
      parts["terminals"].append(term)
      parts["timeouts"].append(timeouts)
      parts["infos/episode"].append(np.full(steps, ep_id, np.int64))
      parts["infos/timestep"].append(np.arange(steps, dtype=np.int64))
      info_parts.append(_minari_infos(node.get("infos"), steps) if isinstance(node.get("infos"), h5py.Group) else {})
  if not parts["observations"]:
    raise UserError(f"{fpath}: every episode is empty (0 steps): no transition to train on")
  arrays = {k: np.concatenate(v) for k, v in parts.items()}
  notes = []
  if empty:
    notes.append(f"{fpath}: skipped {empty} empty episode(s) (0 steps)")
  carried, skipped = _common_infos(info_parts)
  for k, v in carried.items():  # the source's own infos/episode or infos/timestep replace the derived ones
    arrays[f"infos/{k}"] = v
  if skipped:
    notes.append(f"{fpath}: infos not carried over (not in every episode, not one row per step, or not numeric): "
                 f"{', '.join(sorted(skipped))}")
  attrs: dict[str, Any] = {"source_format": "minari", "source": str(Path(path).resolve())}
  env = _env_id(meta)
  if env:
    attrs["env"] = env
  if names and names[0]:
    attrs["obs_names"] = names
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(names):
      groups.setdefault(n.rsplit("[", 1)[0], []).append(i)
    notes.append(f"{fpath}: flattened the observations: " + ", ".join(
        f"{k} → columns {v[0]}-{v[-1]}" if len(v) > 1 else f"{k} → column {v[0]}" for k, v in groups.items()))
  kept = {k: meta[k] for k in ("dataset_id", "minari_version", "algorithm_name", "code_permalink", "author",
                               "total_episodes", "total_steps") if k in meta}
  if kept:
    attrs["source_metadata"] = json.dumps(kept, default=str)
  return Source(path=fpath, format="minari", arrays=arrays, attrs=attrs, notes=notes)


def _describe(names: list[str]) -> str:
  keys = sorted({n.rsplit("[", 1)[0] for n in names if n})
  return f"{len(names)} columns" + (f": {', '.join(keys)}" if keys else "")


def _minari_infos(group, steps: int) -> dict[str, np.ndarray]:
  """Numeric leaves of an episode's infos group with `steps` or `steps + 1` rows, as `steps` rows."""
  import h5py
  out: dict[str, np.ndarray] = {}

  def visit(name, node):
    if not isinstance(node, h5py.Dataset):
      return
    key = name.replace("/", ".")
    arr = np.asarray(node[()])
    if arr.ndim == 0 or arr.dtype.kind not in "biuf" or arr.shape[0] not in (steps, steps + 1):
      out[key] = None  # marks it as not carried
      return
    out[key] = arr[:steps]
  group.visititems(visit)
  return out


def _common_infos(parts: list[dict[str, np.ndarray | None]]) -> tuple[dict[str, np.ndarray], set[str]]:
  every = set().union(*parts) if parts else set()
  carried, skipped = {}, set()
  for k in sorted(every):
    arrs = [p.get(k) for p in parts]
    if any(a is None for a in arrs) or len({(a.shape[1:], a.dtype.kind) for a in arrs}) != 1:
      skipped.add(k)
      continue
    carried[k] = np.concatenate(arrs)
  return carried, skipped


# ------------------------------------------------------------------ projection, validation, D_E
def registry_projection(env: str | None) -> list[int] | None:
  """The env registry's projection of `env` (`envs.projection(name)`), or None when it has none."""
  if not env:
    return None
  try:
    import envs
    fn = getattr(envs, "projection", None)
    proj = None if fn is None else fn(env)
  except Exception:  # an unknown env, or a registry without projections
    return None
  if proj is None:
    return None
  try:
    return [int(i) for i in proj]
  except (TypeError, ValueError):
    return None


def parse_projection(text: str, obs_dim: int | None = None, what: str = "--projection") -> list[int]:
  """'0,1,5' → [0, 1, 5] (UserError naming `what` otherwise)."""
  try:
    proj = [int(x) for x in str(text).replace(" ", "").split(",") if x != ""]
  except ValueError:
    raise UserError(f"{what} {text!r}: expected comma-separated integer observation indices, e.g. 0,1,5") from None
  if not proj:
    raise UserError(f"{what} {text!r}: expected at least one observation index")
  if len(set(proj)) != len(proj):
    raise UserError(f"{what} {text!r}: repeats indices")
  if obs_dim is not None and (min(proj) < 0 or max(proj) >= obs_dim):
    raise UserError(f"{what} {text!r}: indices out of range (the observations have {obs_dim} columns, 0-{obs_dim - 1})")
  return proj


def choose_projection(src: Source, projection: Sequence[int] | None = None) -> None:
  """Sets src.attrs['projection'] (see the module docstring for the order of precedence) and notes the choice."""
  env = src.attrs.get("env")
  if projection is not None:
    src.attrs["projection"] = [int(i) for i in projection]
    src.notes.append(f"{src.path}: projection Π(s) = columns {src.attrs['projection']} (--projection)")
  elif "projection" in src.attrs:
    src.notes.append(f"{src.path}: projection Π(s) = columns {src.attrs['projection']} (the file's attribute)")
  elif (proj := registry_projection(env)) is not None:
    src.attrs["projection"] = proj
    src.notes.append(f"{src.path}: projection Π(s) = columns {proj} (env {env!r} in the env registry)")
  else:
    why = f"env {env!r} has no projection in the env registry" if env else "no env name"
    src.notes.append(f"{src.path}: no 'projection' attribute and {why}: Π(s) = all {src.obs_dim} observation "
                     f"columns (choose with `doi convert ... --projection i,j,k`)")


def read_source(path: str | Path, fmt: str | None = None, projection: Sequence[int] | None = None,
                env: str | None = None) -> Source:
  """Reads a D4RL file or Minari folder (`fmt`: detected when None), with its projection chosen."""
  fmt = fmt or detect(path)
  if fmt == "d4rl":
    src = read_d4rl(path)
  elif fmt == "minari":
    src = read_minari(path)
  else:
    raise UserError(f"{str(path)!r} is not a D4RL file or Minari folder (format {fmt!r})")
  if env:
    src.attrs["env"] = env
  choose_projection(src, projection)
  return src


def _memory_file(arrays: dict[str, np.ndarray], attrs: dict[str, Any]):
  """An in-memory HDF5 file in this project's layout, for the native checks."""
  import h5py
  f = h5py.File(io.BytesIO(), "w")
  for k, v in arrays.items():
    f.create_dataset(k, data=dataset._storage(k, np.asarray(v)))
  for k, v in attrs.items():
    f.attrs[k] = dataset._encode_attr(v)
  return f


def validate(src: Source) -> dataset.OfflineData:
  """The native checks of D_O on a converted source (messages name the source file)."""
  with _memory_file(src.arrays, src.attrs) as f:
    return dataset._offline_from(f, src.path)


def _note(lines: Sequence[str]) -> None:
  for line in lines:
    print(f"note: {line}", file=sys.stderr)


def load_offline(path: str | Path, fmt: str | None = None,
                 projection: Sequence[int] | None = None) -> dataset.OfflineData:
  """D_O from a D4RL file or Minari folder, validated as a native file; the conversion's notes go to stderr."""
  src = read_source(path, fmt, projection)
  offline = validate(src)
  _note(src.notes)
  return offline


def load_expert(path: str | Path, fmt: str | None, offline: dataset.OfflineData) -> dataset.ExpertData:
  """D_E from a Minari folder (the states its episodes act from) or a D4RL file (its observations)."""
  fmt = fmt or detect(path)
  if fmt != "minari":
    return dataset.load_expert(path, offline)
  src = read_minari(path)
  with _memory_file({"observations": src.arrays["observations"]}, {}) as f:
    expert = dataset._expert_from(f, src.path, offline)
  return dataclasses.replace(expert, attrs={k: v for k, v in src.attrs.items() if k != "obs_names"})


def expert_share(offline: dataset.OfflineData, share: float) -> tuple[dataset.OfflineData, dataset.ExpertData]:
  """D_E = the states of the ceil(share · episodes) episodes of D_O with the highest return (sum of `rewards`).

  They stay in D_O, marked by infos/is_expert (which `doi eval` reads). Returns (D_O, D_E)."""
  if not (isinstance(share, (int, float)) and 0.0 < share <= 1.0):
    raise UserError(f"--expert-share {share!r}: must be a fraction in (0, 1]")
  if offline.rewards is None:
    raise UserError(f"{offline.path}: no 'rewards': --expert-share ranks episodes by return; give the expert states "
                    f"as a file or folder instead (--expert)")
  episode = np.cumsum(offline.init_mask) - 1
  returns = np.bincount(episode, weights=offline.rewards.astype(np.float64))
  k = max(1, math.ceil(share * returns.size))
  top = np.argsort(-returns, kind="stable")[:k]
  mask = np.isin(episode, top)
  infos = dict(offline.infos, is_expert=mask)
  attrs = dict(offline.attrs, expert_share=float(share))
  offline = dataclasses.replace(offline, infos=infos, attrs=attrs)
  _note([f"{offline.path}: D_E = the states of the {k} of {returns.size} episodes with the highest return "
         f"({int(mask.sum())} rows; returns {float(returns[top].min()):.4g} to {float(returns[top].max()):.4g})"])
  expert = dataset.ExpertData(
      path=f"{offline.path} (top {share:g} of episodes by return)", observations=offline.observations[mask],
      infos={}, attrs={"expert_share": float(share), "source": offline.attrs.get("source", offline.path)})
  return offline, expert


# ------------------------------------------------------------------ doi convert
def convert(src: str | Path, out: str | Path, *, fmt: str | None = None, expert: str | Path | None = None,
            share: float | None = None, projection: str | Sequence[int] | None = None, env: str | None = None,
            force: bool = False) -> dict:
  """Writes OUT/offline.hdf5 and OUT/expert.hdf5 (this project's format) from a D4RL file or Minari folder.

  Everything is read and checked before anything is written; an existing output is refused unless `force`.
  Returns a summary (rows, episodes, projection, D_E rows, the files)."""
  src_path, out = Path(src), Path(out)
  if out.exists() and not out.is_dir():
    raise UserError(f"--out {str(out)!r} is a file, not a folder")
  targets = (out / "offline.hdf5", out / "expert.hdf5")
  for t in targets:
    if (t.exists() or t.is_symlink()) and not force:
      raise UserError(f"{str(t)!r} exists: pass --force to overwrite it")
  if (expert is None) == (share is None):
    raise UserError("give the expert states D_E: --expert SRC2 (a D4RL file, e.g. the -expert-v2 one, or a Minari "
                    "folder) or --expert-share F (the states of the fraction F of SRC's episodes with the highest "
                    "return)")
  if not src_path.exists():
    raise UserError(f"SRC {str(src_path)!r} does not exist")
  found = detect(src_path)
  if found == "native":
    raise UserError(f"SRC {str(src_path)!r} is already in this project's format (or not an HDF5 file): "
                    f"`doi train --data` reads it as it is")
  if fmt not in (None, "auto") and fmt != found:
    raise UserError(f"--from {fmt}: SRC {str(src_path)!r} is a {found} dataset")
  if isinstance(projection, str):
    projection = parse_projection(projection)
  s = read_source(src_path, found, projection=projection, env=env)
  if projection is not None:
    parse_projection(",".join(map(str, projection)), s.obs_dim)  # the range, now that obs_dim is known
  offline = validate(s)
  if share is not None:
    offline, ex = expert_share(offline, share)
  else:
    ex = dataset.load_expert(expert, offline)
  _note(s.notes)
  proj = [int(i) for i in offline.projection]
  off_arrays = {"observations": offline.observations, "actions": offline.actions,
                "next_observations": offline.next_observations, "terminals": offline.terminals,
                "timeouts": offline.timeouts}
  if offline.rewards is not None:
    off_arrays["rewards"] = offline.rewards
  off_arrays.update({f"infos/{k}": v for k, v in offline.infos.items()})
  off_attrs = {k: v for k, v in offline.attrs.items() if k != "format_version"}
  off_attrs["projection"] = proj
  ex_attrs = {"projection": proj, "source_format": "expert_share" if expert is None else detect(expert),
              "source": ex.path if expert is None else str(Path(expert).resolve())}
  if ex.attrs.get("env") or off_attrs.get("env"):
    ex_attrs["env"] = ex.attrs.get("env") or off_attrs["env"]
  out.mkdir(parents=True, exist_ok=True)
  dataset.write_dataset(targets[1], {"observations": ex.observations}, ex_attrs)
  dataset.write_dataset(targets[0], off_arrays, off_attrs)
  return {"offline": str(targets[0]), "expert": str(targets[1]), "rows": offline.num_rows,
          "episodes": int(offline.init_mask.sum()), "dropped_rows": int(offline.attrs.get("dropped_rows", 0)),
          "projection": proj, "expert_rows": int(ex.observations.shape[0]), "format": found}


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else list(argv)
  parser = argparse.ArgumentParser(
      prog=PROG, description="Convert a D4RL HDF5 file or a Minari dataset folder into this project's data folder "
      "(OUT/offline.hdf5 and OUT/expert.hdf5). `doi train --data` also reads these formats as they are; see "
      "`doi_jax/external_data.py` for what is derived and dropped.")
  parser.add_argument("src", metavar="SRC", help="a D4RL HDF5 file or a Minari dataset folder: D_O")
  parser.add_argument("--from", dest="fmt", choices=("auto",) + FORMATS, default="auto",
                      help="the format of SRC (default: recognised from the file)")
  parser.add_argument("--out", required=True, metavar="DIR", help="the data folder to write")
  group = parser.add_mutually_exclusive_group()
  group.add_argument("--expert", metavar="SRC2", help="the expert states D_E: a D4RL file (e.g. the -expert-v2 "
                     "one), a Minari folder, or this project's expert.hdf5")
  group.add_argument("--expert-share", type=float, metavar="F", help="D_E = the states of the fraction F in (0, 1] "
                     "of SRC's episodes with the highest return (they stay in D_O, marked by infos/is_expert)")
  parser.add_argument("--projection", metavar="i,j,k", help="observation indices of Π(s) (default: SRC's attribute, "
                      "else the env registry's, else all columns)")
  parser.add_argument("--env", metavar="NAME", help="the env name to record (and to look the projection up by)")
  parser.add_argument("--force", action="store_true", help="overwrite existing OUT/offline.hdf5, OUT/expert.hdf5")
  try:
    args = parser.parse_args(argv)
  except SystemExit as e:  # --help, or a malformed option
    return int(e.code or 0)
  summary = convert(args.src, args.out, fmt=args.fmt, expert=args.expert, share=args.expert_share,
                    projection=args.projection, env=args.env, force=args.force)
  print(f"wrote {summary['offline']} ({summary['rows']} transitions, {summary['episodes']} episodes"
        f"{', ' + str(summary['dropped_rows']) + ' rows without a successor dropped' if summary['dropped_rows'] else ''}"
        f"; projection {summary['projection']}) and {summary['expert']} ({summary['expert_rows']} expert states)")
  print(f"next: doi train --data {args.out} --out RUN")
  return 0
