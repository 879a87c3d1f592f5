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

The formats are read by `d4rl.read_d4rl` and `minari.read_minari`; the docstrings of doi_jax/external_data/d4rl.py
and minari.py say what is derived and dropped.

Every converted row carries `infos/episode` (the episode's index in the source) and `infos/timestep` (the step
within the episode) unless the source has infos of these names.

The expert states D_E: a second D4RL file or Minari folder (e.g. D4RL's `-expert-v2` file next to a `-medium-v2`
or `-random-v2` D_O), or `--expert-share F` (`expert_share`): the states of the fraction F of D_O's episodes with
the highest return (undiscounted sum of `rewards`), which stay in D_O, marked by `infos/is_expert`.

The projection Π(s) (the `projection` attribute): `--projection` when given, else the source's own `projection`
attribute, else the env registry's projection of the source's env (`envs.projection(name)`, when the registry
has one; D4RL files name no env, Minari's metadata does: its env_spec id), else all observation columns
(identity). The columns the discriminator sees (the `disc_projection` attribute): the source's own, else the env
registry's (`envs.disc_projection(name)`), else Π(s)'s. What was chosen is printed as a note.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from doi_jax import dataset
from doi_jax.errors import UserError
from doi_jax.external_data._source import _EPISODE, Source, is_minari_folder
from doi_jax.external_data.d4rl import read_d4rl
from doi_jax.external_data.minari import read_minari

__all__ = [
    "FORMATS", "PROG", "Source", "check_share", "choose_projection", "convert", "detect", "expert_share",
    "is_minari_folder", "load_expert", "load_offline", "main", "parse_projection", "read_d4rl", "read_minari",
    "read_source", "registry_projection", "single_source_message", "validate"]

PROG = "doi convert"
FORMATS = ("d4rl", "minari")


# ------------------------------------------------------------------ recognising a format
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


def _is_hdf5(path: Path) -> bool:
  import h5py
  try:
    return bool(h5py.is_hdf5(path))
  except OSError:
    return False


def single_source_message(path: str) -> str:
  fmt = detect(path)
  what = {"d4rl": "a D4RL HDF5 file", "minari": "a Minari dataset folder"}.get(fmt, "an HDF5 file")
  return (f"data {path!r} is {what}, not a data folder: DOI also needs the expert states D_E. Put it (or a symlink "
          f"to it) at DIR/offline.hdf5 and the expert data (e.g. D4RL's -expert-v2 file, or a Minari folder) at "
          f"DIR/expert.hdf5, then `doi train --data DIR`; or convert once: `doi convert {path} --out DIR --expert "
          f"EXPERT` (or `--expert-share F`: the states of the top fraction F of its episodes by return)")


# ------------------------------------------------------------------ projection, validation, D_E
def registry_projection(env: str | None, which: str = "projection") -> list[int] | None:
  """The env registry's projection of `env` (`envs.projection(name)`; `which="disc_projection"`: the
  discriminator's, `envs.disc_projection(name)`), or None when it has none."""
  if not env:
    return None
  try:
    import envs
    fn = getattr(envs, which, None)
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
                     f"columns (choose with `--projection i,j,k` of `doi train` or `doi convert`)")
  if "disc_projection" not in src.attrs and (disc := registry_projection(env, "disc_projection")) is not None:
    src.attrs["disc_projection"] = disc
    src.notes.append(f"{src.path}: the discriminator sees columns {disc} (env {env!r} in the env registry)")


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


def load_offline(path: str | Path, fmt: str | None = None,
                 projection: Sequence[int] | None = None) -> dataset.OfflineData:
  """D_O from a D4RL file or Minari folder, validated as a native file; the conversion's notes go to stderr."""
  src = read_source(path, fmt, projection)
  offline = validate(src)
  dataset.print_notes(src.notes)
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


def check_share(share: Any) -> float:
  """`share` (a Python or NumPy number) as a float in (0, 1]; UserError naming --expert-share otherwise (a bool is
  no fraction)."""
  number = isinstance(share, (int, float, np.integer, np.floating)) and not isinstance(share, (bool, np.bool_))
  if not (number and 0.0 < float(share) <= 1.0):
    raise UserError(f"--expert-share {share!r}: must be a fraction in (0, 1]" + (
        " (a number, not a boolean)" if isinstance(share, (bool, np.bool_)) else ""))
  return float(share)


def expert_share(offline: dataset.OfflineData, share: float) -> tuple[dataset.OfflineData, dataset.ExpertData]:
  """D_E = the states of the ceil(share · episodes) episodes of D_O with the highest return (sum of `rewards`).

  They stay in D_O, marked by infos/is_expert (which `doi eval` reads). Returns (D_O, D_E)."""
  share = check_share(share)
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
  dataset.print_notes([
      f"{offline.path}: D_E = the states of the {k} of {returns.size} episodes with the highest return "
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
  if not src_path.exists():
    raise UserError(f"SRC {str(src_path)!r} does not exist")
  if src_path.is_file() and not _is_hdf5(src_path):
    raise UserError(f"SRC {str(src_path)!r} is not an HDF5 file: give a D4RL .hdf5 file or a Minari dataset folder")
  found = detect(src_path)
  if found == "native":
    raise UserError(f"SRC {str(src_path)!r} is already in this project's format: `doi train --data` reads it as "
                    f"it is")
  if fmt not in (None, "auto") and fmt != found:
    raise UserError(f"--from {fmt}: SRC {str(src_path)!r} is a {found} dataset")
  if (expert is None) == (share is None):
    raise UserError("give the expert states D_E: --expert SRC2 (a D4RL file, e.g. the -expert-v2 one, or a Minari "
                    "folder) or --expert-share F (the states of the fraction F of SRC's episodes with the highest "
                    "return)")
  if isinstance(projection, str):
    projection = parse_projection(projection)
  elif projection is not None:
    dataset.check_not_mask(projection, "--projection")
  s = read_source(src_path, found, projection=projection, env=env)
  if projection is not None:
    parse_projection(",".join(map(str, projection)), s.obs_dim)  # the range, now that obs_dim is known
  offline = validate(s)
  if share is not None:
    offline, ex = expert_share(offline, share)
  else:
    ex = dataset.load_expert(expert, offline)
  dataset.print_notes(s.notes)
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
      "`doi_jax/external_data/` (d4rl.py, minari.py) for what is derived and dropped.")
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
