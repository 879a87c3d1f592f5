"""Dataset files: loading with full validation, and atomic chunked writing.

The layout is D4RL's (see the project README, "Bring your own dataset"): one HDF5 file per
dataset, N rows = N transitions in episode order.

  observations       float32 [N, D]   required
  actions            float32 [N, A]   offline: required, values in [-1, 1]
  next_observations  float32 [N, D]   offline: required
  rewards            float32 [N]      optional (DOI does not use it)
  terminals          bool    [N]      offline: required (no bootstrap from s')
  timeouts           bool    [N]      offline: required (bootstrap; next row starts an episode)
  infos/<name>       [N, ...]         optional extras (skill, checkpoint, is_expert, qpos, ...)

File attributes: `env`, `projection` (observation indices of Π(s), what the state classifier sees; absent =
identity), `disc_projection` (the observation indices the discriminator sees; absent = Π(s)'s), `obs_names`,
`format_version`, and free-form extras.

`load_offline` / `load_expert` / `load_pair` also take real D4RL files and Minari dataset folders
as they are: a file without `format_version` or a folder is converted in memory by
doi_jax/external_data/ (which says what is derived and dropped) and then checked exactly as a
native file, with messages that name the source file.

A loader either returns fully validated arrays or raises `UserError` naming the file, the key
and the problem; nothing is half-loaded. Writers go through a temporary name and rename on
success, so a crash never leaves a valid-looking partial file.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from doi_jax.errors import UserError
from doi_jax.fileio import atomic_path

FORMAT_VERSION = 1
OFFLINE_REQUIRED = ("observations", "actions", "next_observations", "terminals", "timeouts")
ACTION_TOLERANCE = 1e-5
NEXT_OBS_MISMATCH_NOTE = 0.1
"""Share of the rows inside episodes whose next_observations differ from the next row's observations above which
the loader prints a note (the rows are then not one trajectory after another: shuffled, interleaved, subsampled)."""


@dataclasses.dataclass(frozen=True)
class OfflineData:
  """The offline dataset D_O, validated (numpy, host memory)."""
  path: str
  observations: np.ndarray       # f32 [N, D]
  actions: np.ndarray            # f32 [N, A]
  next_observations: np.ndarray  # f32 [N, D]
  terminals: np.ndarray          # bool [N]
  timeouts: np.ndarray           # bool [N]
  init_mask: np.ndarray          # bool [N]: row 0 and every row after a terminal or time-out
  projection: np.ndarray         # int32 [P]: observation indices of Π(s)
  rewards: np.ndarray | None     # f32 [N] or None
  infos: dict[str, np.ndarray]
  attrs: dict[str, Any]

  @property
  def num_rows(self) -> int:
    return int(self.observations.shape[0])

  @property
  def obs_dim(self) -> int:
    return int(self.observations.shape[1])

  @property
  def act_dim(self) -> int:
    return int(self.actions.shape[1])

  @property
  def env_name(self) -> str | None:
    env = self.attrs.get("env")
    return None if env is None else str(env)


@dataclasses.dataclass(frozen=True)
class ExpertData:
  """The expert dataset D_E: states only (validated against the offline file)."""
  path: str
  observations: np.ndarray  # f32 [M, D]
  infos: dict[str, np.ndarray]
  attrs: dict[str, Any]


def fingerprint(*arrays: np.ndarray) -> str:
  """A short hash of the arrays' dtypes, shapes and contents: the same data anywhere give the same string."""
  import hashlib
  h = hashlib.blake2b(digest_size=12)
  for a in arrays:
    a = np.ascontiguousarray(a)
    h.update(f"{a.dtype.str}{a.shape};".encode())
    h.update(memoryview(a).cast("B"))
  return h.hexdigest()


def episode_starts(terminals: np.ndarray, timeouts: np.ndarray) -> np.ndarray:
  """bool [N]: row 0 and every row that follows a terminal or a time-out."""
  ends = np.logical_or(terminals, timeouts)
  starts = np.zeros_like(ends, dtype=bool)
  if starts.size:
    starts[0] = True
    starts[1:] = ends[:-1]
  return starts


def _attr_value(v: Any) -> Any:
  if isinstance(v, bytes):
    return v.decode("utf-8", "replace")
  if isinstance(v, np.ndarray):
    if v.dtype.kind in "SO":
      return [x.decode() if isinstance(x, bytes) else str(x) for x in v.tolist()]
    return v.tolist()
  if isinstance(v, np.generic):
    return v.item()
  return v


def _open(path: str | os.PathLike, what: str):
  import h5py
  p = Path(path)
  if not p.exists():
    raise UserError(f"{what} file {str(p)!r} does not exist")
  if p.is_dir():
    raise UserError(f"{what} file {str(p)!r} is a folder, not an HDF5 file")
  try:
    return h5py.File(p, "r")
  except OSError as e:
    raise UserError(f"{what} file {str(p)!r} is not a readable HDF5 file ({e})") from None


def _read(f, path: str, key: str, rank: int | None, kind: str) -> np.ndarray:
  """Reads one dataset, checking rank and dtype kind: 'f' floating point (the format's float32: integers are
  refused), 'num' any number (stored as float32), 'b' boolean-like (bool or 0/1), 'any'."""
  import h5py
  if key not in f:
    raise UserError(f"{path}: missing key {key!r}")
  node = f[key]
  if not isinstance(node, h5py.Dataset):
    raise UserError(f"{path}: {key!r} is a group, expected an array")
  arr = node[()]
  arr = np.asarray(arr)
  if rank is not None and arr.ndim != rank:
    raise UserError(f"{path}: {key!r} has rank {arr.ndim} (shape {arr.shape}), expected rank {rank}")
  if kind in ("f", "num"):
    if arr.dtype.kind not in ("f" if kind == "f" else "fiu"):
      raise UserError(f"{path}: {key!r} has dtype {arr.dtype}, expected " + (
          "floating point (the format stores float32)" if kind == "f" else "numbers"))
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
      bad = np.argwhere(~np.isfinite(arr))[0]
      raise UserError(f"{path}: {key!r} has non-finite values (first at index {tuple(int(i) for i in bad)})")
    big = np.finfo(np.float32).max
    if arr.dtype.itemsize > 4 and arr.size and (arr.max() > big or arr.min() < -big):  # before the cast overflows
      bad = np.argwhere(np.abs(arr) > big)[0]
      raise UserError(f"{path}: {key!r} exceeds the float32 range (|x| <= {big:.4g}) that the format stores: "
                      f"{arr[tuple(bad)].item()!r} at index {tuple(int(i) for i in bad)}")
    arr = arr.astype(np.float32, copy=False)
  elif kind == "b":
    if arr.dtype.kind == "b":
      return arr
    if arr.dtype.kind not in "fiu":
      raise UserError(f"{path}: {key!r} must be boolean (or 0/1), got dtype {arr.dtype}")
    _check_01(arr, f"{path}: {key!r} must be boolean (or 0/1)")
    arr = arr.astype(bool)
  return arr


def _check_01(arr: np.ndarray, message: str, per_row: bool = False) -> None:
  """UserError `message` + the first value that is neither 0 nor 1 and where it is (`per_row`: its row, and how many
  of the rows hold such a value)."""
  bad = np.argwhere((arr != 0) & (arr != 1))
  if bad.size:
    at = tuple(int(i) for i in bad[0])
    where = f"row {at[0]}, {bad.shape[0]} of {arr.shape[0]} rows" if per_row else f"index {at}"
    raise UserError(f"{message}, but holds the value {arr[at].item()!r} (first at {where})")


def _read_infos(f, path: str, n: int) -> dict[str, np.ndarray]:
  import h5py
  infos: dict[str, np.ndarray] = {}
  if "infos" not in f:
    return infos
  group = f["infos"]
  if not isinstance(group, h5py.Group):
    raise UserError(f"{path}: 'infos' must be a group of arrays")
  for name, node in group.items():
    if not isinstance(node, h5py.Dataset):
      continue
    arr = np.asarray(node[()])
    if arr.ndim == 0 or arr.shape[0] != n:
      raise UserError(f"{path}: 'infos/{name}' has {arr.shape[0] if arr.ndim else 0} rows, expected {n} "
                      f"(one per transition)")
    if name == "is_expert":  # a flag: which rows are the expert's (`doi eval`'s Π ceiling and data expert)
      if arr.ndim != 1 or arr.dtype.kind not in "biuf":
        raise UserError(f"{path}: 'infos/is_expert' must be a 0/1 flag per row (bool [N]), got dtype {arr.dtype} "
                        f"and shape {arr.shape}")
      _check_01(arr, f"{path}: 'infos/is_expert' must be a 0/1 flag per row", per_row=True)
    infos[name] = arr
  return infos


def _holds_bool(value: Any) -> bool:
  """Whether `value` is a boolean, or a list / array holding one."""
  if isinstance(value, (bool, np.bool_)):
    return True
  if isinstance(value, (list, tuple)):
    return any(_holds_bool(x) for x in value)
  if isinstance(value, (str, bytes)) or not hasattr(value, "__array__"):
    return False
  arr = np.asarray(value)
  return arr.dtype.kind == "b" or arr.dtype.kind == "O" and any(_holds_bool(x) for x in arr.ravel().tolist())


def check_not_mask(value: Any, what: str) -> None:
  """UserError naming `what` if `value` (a projection given as indices) is a boolean or holds booleans: a mask
  would be read as the indices 0 and 1."""
  if not _holds_bool(value):
    return
  arr = np.asarray(value)
  shown = arr.tolist() if arr.dtype.kind == "b" else value
  hint = (f" (this mask's: {','.join(map(str, np.flatnonzero(arr).tolist()))})"
          if arr.dtype.kind == "b" and arr.ndim == 1 and arr.any() else "")
  raise UserError(f"{what} {shown!r}: a projection is a list of observation column indices, not a boolean mask; "
                  f"give the indices of the columns{hint}")


def _projection(attrs: Mapping[str, Any], path: str, obs_dim: int, key: str = "projection") -> np.ndarray | None:
  """The attribute `key` (`projection` or `disc_projection`) as validated observation indices, None if absent."""
  if key not in attrs:
    return None
  check_not_mask(attrs[key], f"{path}: attribute {key!r}")
  proj = np.asarray(attrs[key])
  if proj.ndim == 0:
    proj = proj[None]
  if proj.ndim != 1 or proj.size == 0 or proj.dtype.kind not in "iu":
    raise UserError(f"{path}: attribute {key!r} must be a non-empty list of integer observation "
                    f"indices, got {attrs[key]!r}")
  if proj.min() < 0 or proj.max() >= obs_dim:
    raise UserError(f"{path}: attribute {key!r} has indices out of range: {proj.tolist()} "
                    f"(observations have {obs_dim} columns)")
  if len(set(proj.tolist())) != proj.size:
    raise UserError(f"{path}: attribute {key!r} repeats indices: {proj.tolist()}")
  return proj.astype(np.int32)


def disc_projection_attr(offline: OfflineData) -> np.ndarray | None:
  """The file's `disc_projection` attribute (the columns the discriminator sees, validated on load), or None."""
  cols = offline.attrs.get("disc_projection")
  return None if cols is None else np.atleast_1d(np.asarray(cols)).astype(np.int32)


def _resolve(path: str | os.PathLike) -> str:
  """`path`, or the folder `X` when `path` is a missing `X.hdf5` and `X/` exists (a Minari folder beside it)."""
  p = Path(path)
  if not p.exists() and p.suffix == ".hdf5" and p.with_suffix("").is_dir():
    return str(p.with_suffix(""))
  return str(path)


def load_offline(path: str | os.PathLike) -> OfflineData:
  """Loads and validates the offline dataset (D_O). Raises UserError on any violation.

  `path` may also be a D4RL HDF5 file or a Minari dataset folder (recognised by its keys and attributes, see
  doi_jax/external_data/): it is converted in memory and then checked exactly as this project's files are."""
  from doi_jax import external_data
  path = _resolve(path)
  fmt = external_data.detect(path)
  if fmt != "native":
    return external_data.load_offline(path, fmt)
  with _open(path, "offline dataset") as f:
    return _offline_from(f, path)


def _offline_from(f, path: str) -> OfflineData:
  """The checks of `load_offline` on an open HDF5 file or group `f` (messages name `path`)."""
  obs = _read(f, path, "observations", 2, "f")
  n, d = obs.shape
  if n == 0:
    raise UserError(f"{path}: 'observations' is empty (0 rows)")
  if d == 0:
    raise UserError(f"{path}: 'observations' has 0 columns")
  actions = _read(f, path, "actions", 2, "f")
  next_obs = _read(f, path, "next_observations", 2, "f")
  terminals = _read(f, path, "terminals", 1, "b")
  timeouts = _read(f, path, "timeouts", 1, "b")
  rewards = _read(f, path, "rewards", 1, "num") if "rewards" in f else None  # unused by DOI: numbers will do
  for key, arr in (("actions", actions), ("next_observations", next_obs), ("terminals", terminals),
                   ("timeouts", timeouts), ("rewards", rewards)):
    if arr is not None and arr.shape[0] != n:
      raise UserError(f"{path}: ragged lengths: {key!r} has {arr.shape[0]} rows, 'observations' has {n}")
  if next_obs.shape[1] != d:
    raise UserError(f"{path}: 'next_observations' has {next_obs.shape[1]} columns, 'observations' has {d}")
  if actions.shape[1] == 0:
    raise UserError(f"{path}: 'actions' has 0 columns")
  amax = float(np.max(np.abs(actions)))
  if amax > 1.0 + ACTION_TOLERANCE:
    raise UserError(f"{path}: 'actions' must lie in [-1, 1] (max |a| = {amax:.4g}); rescale the actions "
                    f"of your environment to [-1, 1] before training")
  infos = _read_infos(f, path, n)
  attrs = {k: _attr_value(v) for k, v in f.attrs.items()}
  _check_format_version(attrs, path)
  proj = _projection(attrs, path, d)
  _projection(attrs, path, d, "disc_projection")
  print_notes(structure_notes(path, obs, next_obs, terminals, timeouts))
  return OfflineData(
      path=path, observations=obs, actions=np.clip(actions, -1.0, 1.0), next_observations=next_obs,
      terminals=terminals, timeouts=timeouts, init_mask=episode_starts(terminals, timeouts),
      projection=np.arange(d, dtype=np.int32) if proj is None else proj,
      rewards=rewards, infos=infos, attrs=attrs)


def structure_notes(path: str, obs: np.ndarray, next_obs: np.ndarray, terminals: np.ndarray,
                    timeouts: np.ndarray, chunk: int = 65536) -> list[str]:
  """Notes (not errors) on rows that do not read as episodes of transitions: no episode end before the last row,
  or next_observations[i] != observations[i + 1] inside episodes on more than NEXT_OBS_MISMATCH_NOTE of the rows
  (relative tolerance 1e-5). Vectorised, in chunks of `chunk` rows."""
  n = obs.shape[0]
  ends = np.logical_or(terminals, timeouts)
  notes = []
  if n > 1 and not ends[:-1].any():
    last = " but the last row" if ends[-1] else ""
    notes.append(f"{path}: no episode ends (terminals/timeouts all 0{last}): the whole file is read as one episode")
  inside = np.flatnonzero(~ends[:-1])  # rows i whose successor i + 1 is the same episode's next row
  if inside.size:
    differ = 0
    for lo in range(0, inside.size, chunk):
      i = inside[lo:lo + chunk]
      a, b = next_obs[i], obs[i + 1]
      differ += int(np.any(np.abs(a - b) > 1e-6 + 1e-5 * np.abs(b), axis=1).sum())
    if differ > NEXT_OBS_MISMATCH_NOTE * inside.size:
      notes.append(f"{path}: next_observations differ from the next row's observations within episodes on "
                   f"{100 * differ / inside.size:.0f} % of rows ({differ} of {inside.size}): are the rows in episode "
                   f"order, one transition after another, with terminals/timeouts marking each episode's end?")
  return notes


def print_notes(lines) -> None:
  """Prints notes (not errors) on the data on stderr, one `note: ...` line each (also doi_jax/external_data/'s)."""
  for line in lines:
    print(f"note: {line}", file=sys.stderr)


def _check_format_version(attrs: dict, path: str) -> None:
  """UserError unless the file's `format_version` (when it has one) is the layout this reader knows."""
  if "format_version" not in attrs:
    return
  v = attrs["format_version"]
  if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
    raise UserError(f"{path}: attribute 'format_version' is {v!r}; expected the integer {FORMAT_VERSION}")
  if int(v) != FORMAT_VERSION:
    raise UserError(f"{path}: attribute 'format_version' is {int(v)}; this doi-jax reads format_version "
                    f"{FORMAT_VERSION}" + (" (the file was written by a newer doi-jax)" if int(v) > FORMAT_VERSION
                                           else ""))


def load_expert(path: str | os.PathLike, offline: OfflineData) -> ExpertData:
  """Loads and validates the expert dataset (D_E, states only) against the offline dataset.

  `path` may also be a D4RL HDF5 file (its `observations`) or a Minari dataset folder (the states its
  episodes act from); see doi_jax/external_data/."""
  from doi_jax import external_data
  path = _resolve(path)
  if external_data.detect(path) == "minari":
    return external_data.load_expert(path, "minari", offline)
  with _open(path, "expert dataset") as f:  # D4RL files: their `observations` are D_E as they are
    return _expert_from(f, path, offline)


def _expert_from(f, path: str, offline: OfflineData) -> ExpertData:
  """The checks of `load_expert` on an open HDF5 file or group `f` (messages name `path`)."""
  obs = _read(f, path, "observations", 2, "f")
  if obs.shape[0] == 0:
    raise UserError(f"{path}: 'observations' is empty (0 rows)")
  if obs.shape[1] != offline.obs_dim:
    raise UserError(f"{path}: obs_dim mismatch: 'observations' has {obs.shape[1]} columns, the offline "
                    f"dataset {offline.path!r} has {offline.obs_dim}")
  infos = _read_infos(f, path, obs.shape[0])
  attrs = {k: _attr_value(v) for k, v in f.attrs.items()}
  _check_format_version(attrs, path)
  proj = _projection(attrs, path, obs.shape[1])
  if proj is not None and not np.array_equal(proj, offline.projection):
    raise UserError(f"{path}: attribute 'projection' {proj.tolist()} does not match the offline dataset's "
                    f"{offline.projection.tolist()}")
  disc, disc_offline = _projection(attrs, path, obs.shape[1], "disc_projection"), disc_projection_attr(offline)
  if disc is not None and (disc_offline is None or not np.array_equal(disc, disc_offline)):
    raise UserError(f"{path}: attribute 'disc_projection' {disc.tolist()} does not match the offline dataset's "
                    f"{'(none)' if disc_offline is None else disc_offline.tolist()}")
  return ExpertData(path=path, observations=obs, infos=infos, attrs=attrs)


def load_pair(data_dir: str | os.PathLike, *, expert: str | os.PathLike | None = None,
              expert_share: float | None = None) -> tuple[OfflineData, ExpertData]:
  """Loads DIR/offline.hdf5 (D_O) and DIR/expert.hdf5 (D_E).

  Each of the two may be this project's file, a D4RL HDF5 file or a Minari dataset folder (a symlink to one will
  do; `DIR/offline/` and `DIR/expert/` are accepted for folders too). `data_dir` may also be one D4RL file or
  Minari folder, as D_O, when D_E is given: `expert` (a file or folder in any of these formats) or `expert_share`
  (the states of that fraction of D_O's episodes with the highest return; see external_data.expert_share).
  `expert` / `expert_share` also replace DIR/expert.hdf5 of a data folder."""
  from doi_jax import external_data
  d = Path(data_dir)
  if not d.exists():
    raise UserError(f"data folder {str(d)!r} does not exist (expected offline.hdf5 and expert.hdf5 in it)")
  if expert is not None and expert_share is not None:
    raise UserError("give the expert states D_E one way: an expert file or folder, or a share of D_O's episodes")
  if expert_share is not None:
    expert_share = external_data.check_share(expert_share)  # before anything is read
  members = any((d / n).exists() for n in ("offline.hdf5", "offline"))
  folder = d.is_dir() and (members or not external_data.is_minari_folder(d))
  if folder:
    offline = load_offline(d / "offline.hdf5")
  elif expert is None and expert_share is None:
    raise UserError(external_data.single_source_message(str(d)))
  else:
    offline = load_offline(d)
  if expert_share is not None:
    return external_data.expert_share(offline, expert_share)
  return offline, load_expert(d / "expert.hdf5" if expert is None else expert, offline)


def _encode_attr(v: Any) -> Any:
  """HDF5 attributes hold numbers, strings and flat arrays; anything else is stored as JSON."""
  import h5py
  if isinstance(v, (list, tuple)) and v and all(isinstance(x, (bool, np.bool_)) for x in v):
    return np.asarray(v, dtype=bool)
  if isinstance(v, (list, tuple)) and v and all(isinstance(x, (int, np.integer)) and not isinstance(x, bool)
                                                for x in v):
    return np.asarray(v, dtype=np.int64)
  if isinstance(v, (list, tuple)) and v and all(isinstance(x, str) for x in v):
    return np.asarray(v, dtype=h5py.string_dtype())
  if isinstance(v, (dict, list, tuple)) or v is None:
    return json.dumps(v, default=str)
  return v


class DatasetWriter:
  """Writes a dataset in chunks to a temporary file; renames it into place on success.

      with DatasetWriter(out / "offline.hdf5", attrs={"env": ..., "projection": [0, 1, 5]}) as w:
        for chunk in chunks:
          w.append({"observations": ..., "actions": ..., "infos/skill": ...})

  Keys and per-row shapes are fixed by the first chunk; later chunks must match. If the block
  raises, the temporary file is deleted and nothing appears at `path`.
  """

  def __init__(self, path: str | os.PathLike, attrs: Mapping[str, Any] | None = None,
               chunk_rows: int = 65536):
    self.path = Path(path)
    self.attrs = dict(attrs or {})
    for key in ("projection", "disc_projection"):
      if key in self.attrs:
        check_not_mask(self.attrs[key], f"{self.path}: attribute {key!r}")
    self.attrs.setdefault("format_version", FORMAT_VERSION)
    self.chunk_rows = chunk_rows
    self.rows = 0
    self._ctx = None
    self._file = None
    self._shapes: dict[str, tuple] = {}

  def __enter__(self) -> "DatasetWriter":
    import h5py
    self._ctx = atomic_path(self.path)
    tmp = self._ctx.__enter__()
    self._file = h5py.File(tmp, "w")
    for k, v in self.attrs.items():
      self._file.attrs[k] = _encode_attr(v)
    return self

  def append(self, chunk: Mapping[str, Any]) -> None:
    arrays = {k: np.asarray(v) for k, v in chunk.items()}
    lengths = {k: a.shape[0] if a.ndim else -1 for k, a in arrays.items()}
    if len(set(lengths.values())) != 1 or -1 in lengths.values():
      raise ValueError(f"{self.path}: chunk has ragged lengths {lengths}")
    n = next(iter(lengths.values()))
    if not self._shapes:
      for k, a in arrays.items():
        a = _storage(k, a)
        self._shapes[k] = a.shape[1:]
        self._file.create_dataset(k, shape=(0,) + a.shape[1:], maxshape=(None,) + a.shape[1:],
                                  dtype=a.dtype, chunks=(min(self.chunk_rows, max(n, 1)),) + a.shape[1:])
    if set(arrays) != set(self._shapes):
      raise ValueError(f"{self.path}: chunk keys {sorted(arrays)} differ from the first chunk's "
                       f"{sorted(self._shapes)}")
    for k, a in arrays.items():
      a = _storage(k, a)
      if a.shape[1:] != self._shapes[k]:
        raise ValueError(f"{self.path}: {k!r} rows have shape {a.shape[1:]}, first chunk had {self._shapes[k]}")
      ds = self._file[k]
      ds.resize(self.rows + n, axis=0)
      ds[self.rows:self.rows + n] = a
    self.rows += n

  def __exit__(self, exc_type, exc, tb) -> None:
    self._file.close()
    if exc_type is None and self.rows == 0:
      exc = ValueError(f"{self.path}: nothing was written")
      self._ctx.__exit__(type(exc), exc, None)
      raise exc
    self._ctx.__exit__(exc_type, exc, tb)


def _storage(key: str, a: np.ndarray) -> np.ndarray:
  if key in ("terminals", "timeouts") or a.dtype == bool:
    return a.astype(bool)
  if a.dtype.kind == "f":
    return a.astype(np.float32)
  return a


def write_dataset(path: str | os.PathLike, arrays: Mapping[str, Any],
                  attrs: Mapping[str, Any] | None = None) -> None:
  """Writes a whole dataset at once (atomically)."""
  with DatasetWriter(path, attrs) as w:
    w.append(arrays)
