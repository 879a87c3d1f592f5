"""The run-folder toolkit shared by `doi train`, `doi collect` and the DOMINO trainer's host loop.

One implementation of each thing a resumable output folder needs (cf. brax/training/checkpoint.py, shared by every
agent there):

- `Checkpoints`: an orbax CheckpointManager over a folder, synchronous (a returned save is on disk), or read-only
  for looking and restoring; `latest_checkpoint(path)` reads the last finished step without creating anything.
- `truncate_log(path, key, last)`: a resumed run drops the metrics.jsonl records logged after the checkpoint it
  resumes from (a kill between writing the log and saving the checkpoint), and a torn last line.
- `json_floats(x)`: numbers for a strict-JSON log: NaN and ±inf become null.
- `config_diff(now, before)`: the fields in which two JSON records differ, as one readable line each; `comparable`
  drops the keys that a resume must ignore (`provenance`: where and with what the run was made).
- `nonempty_leaves(tree)` / `from_nonempty_leaves(abstract, got)`: a whole training state as orbax can store it.
- `deferred_interrupt()`: Ctrl-C waits until the block (a checkpoint being written) is done.
- `with_provenance(record)`: the record plus `provenance` (doi_jax.provenance.provenance(): package version, git
  commit, JAX version, devices).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import threading
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from doi_jax.errors import UserError
from doi_jax.fileio import atomic_path

PROVENANCE_KEY = "provenance"
IGNORED_ON_RESUME = (PROVENANCE_KEY,)
"""Record keys that may differ between a run and its resumption (another machine, a later commit)."""


def restore_target(tree: Any) -> Any:
  """`tree` as an orbax restore target placed on this process's first device: every jax.ShapeDtypeStruct leaf
  without a sharding (jax.eval_shape's results) gets a single-device one. Without it orbax places each array where
  it was saved, so a checkpoint written on a GPU (device cuda:0) would not restore on a CPU, nor the reverse."""
  import jax
  device = jax.local_devices()[0]

  def leaf(x):
    if isinstance(x, jax.ShapeDtypeStruct) and getattr(x, "sharding", None) is None:
      return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=jax.sharding.SingleDeviceSharding(device))
    return x
  return jax.tree_util.tree_map(leaf, tree)


# ------------------------------------------------------------------------------- checkpoints
class Checkpoints:
  """orbax CheckpointManager over `path` (synchronous: a returned save is on disk).

  read_only: for looking and restoring; creates and changes nothing (the folder must exist).
  """

  def __init__(self, path: Path, keep: int | None = None, read_only: bool = False):
    import orbax.checkpoint as ocp
    self.ocp = ocp
    absl = logging.getLogger("absl")  # read_only makes orbax log two warnings that mean nothing here
    level = absl.level
    absl.setLevel(max(level, logging.ERROR) if read_only else level)
    try:
      if read_only:
        options = ocp.CheckpointManagerOptions(read_only=True, create=False)
      else:
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=False, create=True)
      self.mngr = ocp.CheckpointManager(Path(path).resolve(), options=options)
    finally:
      absl.setLevel(level)

  def latest(self) -> int | None:
    return self.mngr.latest_step()

  def save(self, step: int, tree: Any) -> None:
    self.mngr.save(step, args=self.ocp.args.StandardSave(tree), force=True)
    self.mngr.wait_until_finished()

  def restore(self, step: int, target: Any) -> Any:
    return self.mngr.restore(step, args=self.ocp.args.StandardRestore(restore_target(target)))

  def close(self) -> None:
    self.mngr.close()

  def __enter__(self) -> "Checkpoints":
    return self

  def __exit__(self, *exc) -> None:
    self.close()


# orbax refuses zero-size arrays, which env states hold (mjx.Data of a model without actuator states); a whole
# training state is therefore stored as its non-empty leaves, keyed by their index in the flattened tree.
def nonempty_leaves(tree: Any) -> dict:
  """{"00000": leaf, ...} of the leaves of `tree` that hold data (what a checkpoint of the whole state saves);
  arrays or their abstract values (`jax.ShapeDtypeStruct`, as restore targets)."""
  import jax
  return {f"{i:05d}": x for i, x in enumerate(jax.tree.leaves(tree)) if np.prod(x.shape)}


def from_nonempty_leaves(abstract: Any, got: Mapping[str, Any], empty=None) -> Any:
  """The tree of `abstract`'s structure from `got` (`nonempty_leaves` of a restored checkpoint); its zero-size
  leaves are made by `empty(abstract_leaf)` (default: zeros of that shape and dtype)."""
  import jax
  import jax.numpy as jnp
  leaves, treedef = jax.tree.flatten(abstract)
  empty = empty or (lambda x: jnp.zeros(x.shape, x.dtype))
  return jax.tree.unflatten(treedef, [got[f"{i:05d}"] if np.prod(x.shape) else empty(x)
                                      for i, x in enumerate(leaves)])


def latest_checkpoint(path: Path, hint: str = "use a fresh --out folder") -> int | None:
  """The last finished step saved in `path`, None if there is none (or no `path`). Reads only.

  UserError if `path` exists but is not a folder (`hint` says what to do)."""
  path = Path(path)
  if not os.path.lexists(path):
    return None
  if not path.is_dir():
    raise UserError(f"{path}: not a folder; {hint}")
  with Checkpoints(path, read_only=True) as ckpt:
    return ckpt.latest()


@contextlib.contextmanager
def deferred_interrupt():
  """Holds back Ctrl-C (SIGINT) while the block runs — a checkpoint being written — and raises KeyboardInterrupt
  after it, so that an interrupt never leaves a half-written checkpoint or an orbax traceback. Outside the main
  thread (where no handler can be installed) the block runs as it is."""
  if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    yield  # no handler can be installed, or Ctrl-C is ignored anyway (a background job)
    return
  got = []
  previous = signal.signal(signal.SIGINT, lambda *_: got.append(True))
  try:
    yield
  finally:
    signal.signal(signal.SIGINT, previous)
  if got:
    raise KeyboardInterrupt


# ------------------------------------------------------------------------------- metrics logs
def truncate_log(path: Path, key: str, last: int) -> None:
  """Drops the records of the JSON-lines log `path` whose `key` is beyond `last` (logged after the checkpoint that
  a resumed run restarts from), and a line that does not parse (torn by a kill while it was written). Atomic; the
  file is left alone when nothing goes."""
  path = Path(path)
  if not path.exists():
    return
  lines = [line for line in path.read_text().splitlines() if line.strip()]
  keep = []
  for line in lines:
    try:
      rec = json.loads(line)
    except json.JSONDecodeError:
      continue
    if isinstance(rec, dict) and rec.get(key, 0) <= last:
      keep.append(line)
  if len(keep) != len(lines):
    with atomic_path(path) as tmp:
      tmp.write_text("".join(line + "\n" for line in keep))


def tb_writer(path: Path, resumed_at: int | None):
  """tensorboardX's SummaryWriter on `path` for a run that starts afresh (`resumed_at` None or 0) or resumes after
  step `resumed_at`. It marks the new event file so that TensorBoard hides what earlier sessions logged after that
  step (metrics.jsonl is truncated there too): a resumed curve then shows each step once, not the steps between
  the last checkpoint and the interruption twice."""
  from tensorboardX import SummaryWriter
  return SummaryWriter(str(path), purge_step=int(resumed_at) + 1 if resumed_at else 0)


def json_floats(x) -> Any:
  """An array or number as JSON numbers (float64 lists), non-finite values (NaN, ±inf) as None: strict JSON."""
  arr = np.asarray(x, np.float64)
  if arr.ndim == 0:
    return float(arr) if np.isfinite(arr) else None
  return np.where(np.isfinite(arr), arr, None).tolist()


# ------------------------------------------------------------------------------- records
DADS_COMMAND = "doi dads train"
"""The `command` field of a `doi dads train` run's config.json."""


def is_train_record(rec: Any) -> bool:
  """Whether a run folder's config.json record was written by `doi train` (DOI): its `config` and its `dataset`."""
  return isinstance(rec, dict) and isinstance(rec.get("config"), dict) and "dataset" in rec


def is_dads_record(rec: Any) -> bool:
  """Whether a run folder's config.json record was written by `doi dads train`."""
  return isinstance(rec, dict) and rec.get("command") == DADS_COMMAND and isinstance(rec.get("config"), dict)


def comparable(record: Mapping[str, Any], ignore: tuple[str, ...] = IGNORED_ON_RESUME) -> dict:
  """`record` without the keys that a resume ignores."""
  return {k: v for k, v in record.items() if k not in ignore}


def config_diff(now: Any, before: Any, where: str = "RUN", prefix: str = "") -> list[str]:
  """'field: BEFORE in WHERE, NOW now' for every (nested, dotted) field in which two JSON records differ."""
  if isinstance(now, Mapping) and isinstance(before, Mapping):
    out = []
    for k in sorted(set(now) | set(before)):
      out += config_diff(now.get(k, "<absent>"), before.get(k, "<absent>"), where, f"{prefix}{k}.")
    return out
  return [] if now == before else [f"{prefix[:-1]}: {before!r} in {where}, {now!r} now"]


def with_provenance(record: Mapping[str, Any]) -> dict:
  """`record` plus `provenance`: where and with what it was made (ignored when a run resumes)."""
  from doi_jax.provenance import provenance
  return {**record, PROVENANCE_KEY: provenance()}
