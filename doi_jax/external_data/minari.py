"""Minari dataset folders as this project's arrays (`read_minari`).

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
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from doi_jax import dataset
from doi_jax.errors import UserError
from doi_jax.external_data._source import _EPISODE, Source, _flags, _vector, is_minari_folder

_BOX_LIKE = ("Box",)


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
    _check_total(meta, "total_episodes", len(episodes), where, f"{fpath} holds {len(episodes)} episode groups")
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
  steps_total = sum(a.shape[0] for a in parts["actions"])
  _check_total(meta, "total_steps", steps_total, where, f"its {len(episodes)} episodes hold {steps_total} steps")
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


def _check_total(meta: dict, key: str, found: int, where: str, what: str) -> None:
  """UserError when the metadata's count `key` (total_episodes, total_steps) is not what the file holds."""
  v = meta.get(key)
  if isinstance(v, int) and not isinstance(v, bool) and v != found:
    raise UserError(f"{where}: {key} is {v} but {what} (an incomplete download or copy?)")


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
