"""`doi train`: train DOI skills offline from a dataset folder; `fit_dataset` and `load_run` for Python.

    doi train --data DIR --config default|paper --out RUN [--epsilon 0 1 2 4]
              [--fixed-sigma 0.2 0.5 ...] [--variant doi|smodice-dagger] [--projection i,j,k] [--FIELD VALUE ...]

    from doi_jax import fit, load_run           # fit = fit_dataset
    fit("data/default", "runs/mine", "default", outer_steps=100, epsilon=(0, 1))
    run = load_run("runs/mine"); run.policy_apply(obs, eps_index, skill)

The ε (or fixed-σ) sweep trains as one program (jax.vmap). RUN/ holds config.json (the config, the
dataset's summary and the provenance of the run), precompute.json, metrics.jsonl (one record per
outer step), tb/ (TensorBoard), checkpoints/ (orbax; the observation statistics are part of it)
and, at the end, ratios.npz. Every option and the dataset are checked, and the pre-compute
(classifier, V_E, π_E) runs, before anything is written. Running the same command again resumes
from the last checkpoint; once RUN holds a checkpoint, a different config is refused (a RUN with
config.json but no checkpoint holds no finished step: it starts afresh and its config.json is
overwritten). The provenance (machine, versions, commit) may differ: a run resumes elsewhere.

The config's `matmul_precision` holds for the device work of the run only
(`jax.default_matmul_precision` around it): JAX's global setting is left as it was.

Multi-host: set JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID (or run under a
launcher that jax.distributed.initialize() auto-detects, e.g. SLURM, and set DOI_DISTRIBUTED=1)
on every host, give every host the same --data and --out (a shared file system). Each host
loads the dataset, the mesh spans all devices of all hosts, process 0 writes the logs, and
orbax writes the checkpoints from all processes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

import numpy as np
import tyro

from doi_jax import configs, runs
from doi_jax.doi.config import BEFORE_FIELD, NAMED, DOIConfig, with_recorded_defaults
from doi_jax.errors import UserError
from doi_jax.fileio import JsonlWriter, atomic_path, write_json

PROG = "doi train"
DESCRIPTION = ("Train DOI skills offline: pre-compute the SMODICE expert, then the DOI loop over the ε sweep "
               "(one program). --config NAME picks the defaults of the config fields below (shown for the "
               "chosen one); any field overrides them. The same command again resumes the run.")


@dataclasses.dataclass(frozen=True)
class TrainCommand:
  """The options of `doi train` (`--config NAME` picks the defaults of `cfg`; see doi_jax/configs.py)."""

  data: Annotated[str | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="(required)")] = None
  """Dataset folder holding offline.hdf5 and expert.hdf5 (D4RL layout, e.g. made by `doi collect`)."""
  out: Annotated[str | None, tyro.conf.arg(metavar="RUN", help_behavior_hint="(required)")] = None
  """Run folder: config.json, metrics.jsonl, tb/, checkpoints/, ratios.npz. An existing run resumes."""
  expert: Annotated[str | None, tyro.conf.arg(metavar="PATH")] = None
  """Expert states D_E from this file or folder (this project's, D4RL or Minari) instead of DIR/expert.hdf5; with
  it, --data may be one D4RL file or Minari folder (D_O)."""
  expert_share: Annotated[float | None, tyro.conf.arg(metavar="F")] = None
  """D_E = the states of the fraction F of D_O's episodes with the highest return (instead of an expert file)."""
  projection: Annotated[str | None, tyro.conf.arg(metavar="i,j,k")] = None
  """Observation columns of Π(s), what the state classifier and (unless --disc-projection, --disc-observations or
  the dataset's `disc_projection` attribute) the discriminator see. None: the dataset's `projection` attribute (e.g. 0,1,5 for
  Solo12's vx, vy, ωz; the whole observation for the D4RL envs). Recorded in RUN/config.json."""
  disc_projection: Annotated[str | None, tyro.conf.arg(metavar="i,j,k")] = None
  """Observation columns the discriminator sees, for skills that differ in something other than Π(s).
  The classifier (η_E and the KL budget) keeps Π(s). E.g. 9,10,11,12,13,14,15,16,17,18,19,20: Solo12's joint angles.
  None: the columns named by --disc-observations (`paper`: joint_pos), else the dataset's `disc_projection`
  attribute (the D4RL envs': x velocity, torso height and pitch), else Π(s)'s columns. Recorded in RUN/config.json."""
  config: Literal[tuple(NAMED)] = "default"  # type: ignore[valid-type]
  """Named config whose values are the defaults of the fields below (`default`: 2 CPU cores; `paper`: the paper's scale on a GPU;
  `d4rl_cpu` / `d4rl`: the same for the D4RL envs, see doi_jax/doi/config.py)."""
  progress: bool = True
  """Show a progress bar (`--no-progress`: none)."""
  cfg: Annotated[DOIConfig, tyro.conf.arg(name="")] = NAMED["default"]
  """DOI hyper-parameters."""

  def validate(self) -> None:
    """UserError naming the first missing option or bad field."""
    if not self.data:
      raise UserError("--data DIR is required (a folder with offline.hdf5 and expert.hdf5)")
    if not self.out:
      raise UserError("--out RUN is required (the run folder)")
    self.cfg.validate()


def maybe_initialize_distributed() -> None:
  """jax.distributed.initialize() when the environment describes a multi-process run."""
  import jax
  if os.environ.get("JAX_COORDINATOR_ADDRESS") or os.environ.get("DOI_DISTRIBUTED") == "1":
    jax.distributed.initialize()


def parse_command(argv: list[str]) -> TrainCommand:
  """`doi train`'s command line (not validated; SystemExit for --help or a malformed option)."""
  return configs.parse_command(TrainCommand, NAMED, argv, prog=PROG, description=DESCRIPTION)


def parse_args(argv: list[str]) -> tuple[str | None, str | None, str, DOIConfig]:
  """(data, out, config name, config) of a command line (`parse_command`'s fields)."""
  cmd = parse_command(argv)
  return cmd.data, cmd.out, cmd.config, cmd.cfg


def _dataset_summary(offline) -> dict:
  from doi_jax.dataset import fingerprint
  return {"num_rows": int(offline.num_rows), "obs_dim": int(offline.obs_dim),
          "act_dim": int(offline.act_dim), "projection": [int(i) for i in offline.projection],
          **({} if (d := disc_projection_of(offline)) is None else {"disc_projection": [int(i) for i in d]}),
          "env": offline.env_name, "num_episodes": int(offline.init_mask.sum()),
          "fingerprint": fingerprint(offline.observations, offline.actions, offline.next_observations,
                                     offline.terminals, offline.timeouts)}


def _expert_summary(expert, source: dict | None) -> dict:
  """What D_E was (the states' count and contents) and how it was given (`--expert` / `--expert-share`)."""
  from doi_jax.dataset import fingerprint
  source = source or {}
  path = source.get("expert")
  return {"num_states": int(expert.observations.shape[0]), "fingerprint": fingerprint(expert.observations),
          "path": str(Path(path).resolve()) if path is not None else None,
          "share": None if source.get("expert_share") is None else float(source["expert_share"])}


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else list(argv)
  try:
    cmd = parse_command(argv)
  except SystemExit as e:  # --help, or tyro's own usage error
    return int(e.code or 0)
  cmd.validate()
  t0 = time.time()
  res = fit_dataset(cmd.data, cmd.out, cmd.cfg, config_name=cmd.config, progress=cmd.progress, expert=cmd.expert,
                    expert_share=cmd.expert_share, projection=cmd.projection,
                    disc_projection=cmd.disc_projection)
  eps, _ = cmd.cfg.sweep()
  print(f"{PROG}: wrote {cmd.out}/ratios.npz ({len(eps)} sweep entries × {cmd.cfg.num_skills} skills, outer step "
        f"{res['outer_step']}) in {time.time() - t0:.0f} s\nnext: doi eval --run {cmd.out}")
  return 0


def fit_dataset(data: str | os.PathLike, out: str | os.PathLike, config: str | DOIConfig = "default", *,
                config_name: str | None = None, progress: bool = True, num_devices: int | None = None,
                stop_after: int | None = None, expert: str | os.PathLike | None = None,
                expert_share: float | None = None, projection: str | int | Sequence[int] | None = None,
                disc_projection: str | int | Sequence[int] | None = None, **overrides) -> dict:
  """Trains (or resumes) DOI on the dataset folder `data` into the run folder `out`: `doi train` from Python.

  config: a named config (`"default"`, `"paper"`) or a DOIConfig; `overrides` replace its fields
  (`fit_dataset("data/default", "runs/x", "paper", epsilon=(0, 1), outer_steps=50)`). Everything is checked
  first (UserError, nothing written); a run folder holding another run is refused, the same run resumes.
  `config_name` records the name when `config` is an instance. `expert` / `expert_share`: D_E from another file
  or folder, or from D_O's best episodes (see `dataset.load_pair`). `projection`: Π(s)'s observation columns
  ("0,1,5", [0, 1, 5], an integer array or one integer; not a boolean mask) instead of the dataset's `projection`
  attribute; `disc_projection`: the columns the discriminator sees instead of Π(s)'s. Returns {"outer_step",
  "log_eta" [E, Z, N], "log_eta_expert" [N], "states"} of the end (`stop_after`: stop once that many outer steps
  are saved).
  """
  name, cfg = configs.resolve(NAMED, config, overrides)
  cfg.validate()
  if disc_projection is not None and cfg.variant != "doi":
    raise UserError(f"--disc-projection: --variant {cfg.variant} has no discriminator; leave the option out")
  for value, option in ((projection, "--projection"), (disc_projection, "--disc-projection")):
    if value is not None:  # the form (not yet the range) before the dataset is read
      from doi_jax.external_data import parse_projection
      parse_projection(_column_text(value, option), what=option)
  if expert_share is not None:
    from doi_jax.external_data import check_share
    check_share(expert_share)
  check_out_folder(out)  # before the dataset is read: a path through a file fails at once
  maybe_initialize_distributed()
  from doi_jax.dataset import load_pair
  offline, expert_data = load_pair(data, expert=expert, expert_share=expert_share)
  if projection is not None:
    offline = with_projection(offline, projection)
  if disc_projection is not None:
    offline = with_disc_projection(offline, disc_projection)
  return fit(cfg, offline, expert_data, Path(out), config_name=name or config_name, data_dir=str(data),
             num_devices=num_devices, stop_after=stop_after, progress=progress,
             expert_source={"expert": None if expert is None else str(expert), "expert_share": expert_share})


def _column_text(columns: str | int | Sequence[int], option: str) -> str:
  """Observation columns given as "0,1,5", one integer or a sequence (array) of integers, as "0,1,5"; UserError
  naming `option` for anything else (a boolean mask, floats, strings)."""
  from doi_jax.dataset import check_not_mask
  if isinstance(columns, str):
    return columns
  check_not_mask(columns, option)
  try:
    arr = np.asarray(columns)
  except (TypeError, ValueError):
    arr = np.asarray(None)
  if arr.ndim == 0 and arr.dtype.kind in "iu":
    arr = arr[None]
  if arr.ndim != 1 or arr.dtype.kind not in "iu":
    raise UserError(f"{option} {columns!r}: expected observation column indices, as \"0,1,5\" or a list of "
                    f"integers")
  return ",".join(str(int(i)) for i in arr)


def _columns(offline, columns: str | int | Sequence[int], option: str) -> list[int]:
  """Observation columns given as "0,1,5" or a sequence, checked against `offline`; UserError naming `option`."""
  from doi_jax.external_data import parse_projection
  return parse_projection(_column_text(columns, option), offline.obs_dim, what=option)


def with_projection(offline, projection: str | Sequence[int]):
  """`offline` with Π(s) = these observation columns ("0,1,5" or a sequence); UserError naming --projection."""
  proj = _columns(offline, projection, "--projection")
  attrs = {**offline.attrs, "projection_option": proj}
  return dataclasses.replace(offline, projection=np.asarray(proj, np.int32), attrs=attrs)


def with_disc_projection(offline, columns: str | Sequence[int], source: str = "option"):
  """`offline` whose discriminator sees these observation columns (attrs["disc_projection_option"]); UserError naming
  --disc-projection. `source`: who chose them, recorded in config.json (`option` = --disc-projection,
  `disc_observations` = the config's names)."""
  cols = _columns(offline, columns, "--disc-projection")
  return dataclasses.replace(offline, attrs={**offline.attrs, "disc_projection_option": cols,
                                             "disc_projection_source": source})


def disc_projection_source(offline) -> str | None:
  """Who chose the discriminator's columns: `option`, `disc_observations`, `attribute` (the dataset's), or None
  (Π(s)'s)."""
  if disc_projection_of(offline) is None:
    return None
  return offline.attrs.get("disc_projection_source", "option") if "disc_projection_option" in offline.attrs \
      else "attribute"


def named_disc_columns(offline, names: Sequence[str]) -> list[int] | None:
  """The observation columns of `offline` named by `names` (DOIConfig.disc_observations): a column whose name in
  the dataset's `obs_names` attribute equals one of them or starts with one of them and `_`; None if the data
  name none (no `obs_names`, or no match)."""
  obs_names = offline.attrs.get("obs_names")
  if not names or obs_names is None or len(obs_names) != offline.obs_dim:
    return None
  cols = [i for i, n in enumerate(str(n) for n in obs_names)
          if any(n == p or n.startswith(p + "_") for p in names)]
  return cols or None


def with_config_disc_columns(cfg: DOIConfig, offline, announce=None):
  """`offline` whose discriminator sees the columns of cfg.disc_observations, unless `--disc-projection` chose
  (attrs["disc_projection_option"]), the variant has no discriminator, or the data name no such column (then the
  dataset's `disc_projection` attribute / Π(s) stay, and `announce` says so)."""
  if not cfg.disc_observations or cfg.variant != "doi" or "disc_projection_option" in offline.attrs:
    return offline
  cols = named_disc_columns(offline, cfg.disc_observations)
  wanted = " ".join(cfg.disc_observations)
  say = announce or (lambda m: print(m, file=sys.stderr))
  if cols is not None:
    unmatched = [n for n in cfg.disc_observations if not named_disc_columns(offline, (n,))]
    if unmatched:
      say(f"note: {offline.path}: no observation is named {' '.join(unmatched)} (--disc-observations); the "
          f"discriminator sees the columns of the others")
  if cols is None:
    from doi_jax.dataset import disc_projection_attr
    kept = ("the dataset's disc_projection attribute" if disc_projection_attr(offline) is not None
            else "Π(s)")
    say(f"note: {offline.path}: no observation is named {wanted} (the obs_names attribute), so the "
        f"discriminator sees {kept}; --disc-observations or --disc-projection choose otherwise")
    return offline
  names = [str(offline.attrs["obs_names"][i]) for i in cols]
  say(f"discriminator: --disc-observations {wanted} → observation columns {_ranges(cols)} "
      f"({names[0]} … {names[-1]})" if len(names) > 1 else
      f"discriminator: --disc-observations {wanted} → observation column {cols[0]} ({names[0]})")
  return with_disc_projection(offline, cols, source="disc_observations")


def _ranges(cols: Sequence[int]) -> str:
  """[9, 10, 11, 20] -> "9-11, 20"."""
  out, start = [], None
  for i, c in enumerate(cols):
    start = c if start is None else start
    if i + 1 == len(cols) or cols[i + 1] != c + 1:
      out.append(f"{start}" if start == c else f"{start}-{c}")
      start = None
  return ", ".join(out)


def disc_projection_of(offline) -> np.ndarray | None:
  """The discriminator's observation columns when they are not Π(s)'s, else None: `with_disc_projection`'s
  (`--disc-projection`), else the dataset's `disc_projection` attribute."""
  from doi_jax.dataset import disc_projection_attr
  cols = offline.attrs.get("disc_projection_option")
  return disc_projection_attr(offline) if cols is None else np.asarray(cols, np.int32)


def run_record(cfg: DOIConfig, offline, config_name: str | None, data_dir: str | None, expert=None,
               expert_source: dict | None = None) -> dict:
  """config.json without its provenance: what a resume compares is `config`, `dataset` and `expert` (the data by
  their contents, not their paths: a moved data folder still resumes, other data of the same shape do not)."""
  rec = {"config": configs.to_dict(cfg), "dataset": _dataset_summary(offline),
         "config_name": config_name, "data": str(Path(data_dir).resolve()) if data_dir else None,
         "format_version": 1}
  if "projection_option" in offline.attrs:  # `--projection` (not compared on resume: dataset.projection is)
    rec["projection_option"] = [int(i) for i in offline.attrs["projection_option"]]
  if (source := disc_projection_source(offline)) is not None:  # not compared on resume (dataset.disc_projection is)
    rec["disc_projection_source"] = source
  if expert is not None:
    rec["expert"] = _expert_summary(expert, expert_source)
  return rec


def check_out_folder(path: str | os.PathLike, option: str = "--out") -> Path:
  """`path` as a Path; UserError unless it is a folder or can be made one (no part of it is a file).

  Reads only: nothing is created.
  """
  p = Path(path)
  for part in (p, *p.parents):
    if os.path.lexists(part):
      if not part.is_dir():
        what = "a file" if part.exists() else "a broken link"
        if part == p:
          raise UserError(f"{option} {str(p)!r} is {what}, not a folder")
        raise UserError(f"{option} {str(p)!r}: {str(part)!r} is {what}, not a folder")
      break
  return p


START_ONLY_FIELDS = ("skill_policy_init", "skill_value_init")
"""Config fields that act only before a run's first checkpoint (a resumed run is past them)."""


RUN_OUTPUTS = frozenset({"config.json", "precompute.json", "metrics.jsonl", "ratios.npz", "checkpoints", "tb"})
"""What `doi train` writes into its --out before its first checkpoint is saved."""


def _check_fresh_run_dir(run_dir: Path, cfg_path: Path) -> None:
  """UserError unless RUN (no checkpoint yet) is absent, empty, or an earlier attempt of a `doi train` run.

  A fresh run removes an earlier attempt's metrics.jsonl and ratios.npz, so a folder that holds something else
  (another command's outputs, a user's files) is refused rather than written into. An earlier attempt is a folder
  with a config.json that is a `doi train` record, or one that holds nothing but what `doi train` writes.
  """
  if not run_dir.is_dir():
    return
  names = {p.name for p in run_dir.iterdir()}
  if not names or (names <= RUN_OUTPUTS and "config.json" in names):
    return
  try:
    old = json.loads(cfg_path.read_text()) if cfg_path.is_file() else None
  except (OSError, ValueError):
    old = None
  if not runs.is_train_record(old):
    shown = ", ".join(sorted(names)[:5]) + (", …" if len(names) > 5 else "")
    raise UserError(f"--out {str(run_dir)!r} is not empty ({shown}) and holds no doi train run (no config.json "
                    f"of one); choose an empty or new folder")


def check_run_dir(run_dir: Path, record: dict) -> bool:
  """True if RUN already holds this run (resume); UserError if it holds another one.

  A run "holds" the folder once it has a finished checkpoint. A folder with a config.json but no
  checkpoint (a run stopped or refused before its first step was saved) starts afresh: its
  config.json is overwritten.
  """
  check_out_folder(run_dir)
  cfg_path = run_dir / "config.json"
  if os.path.lexists(cfg_path) and not cfg_path.is_file():
    raise UserError(f"{cfg_path}: not a file; use a fresh --out folder")
  if _latest_checkpoint(run_dir / "checkpoints") is None:
    _check_fresh_run_dir(run_dir, cfg_path)
    return False
  if not cfg_path.exists():
    raise UserError(f"--out {str(run_dir)!r} has checkpoints but no config.json; use a fresh folder")
  try:
    old = json.loads(cfg_path.read_text())
    if not isinstance(old, dict):
      raise ValueError("not a JSON object")
  except (OSError, ValueError) as e:
    raise UserError(f"{cfg_path}: unreadable ({e}); use a fresh --out folder") from None
  raw = old.get("config") if isinstance(old.get("config"), dict) else {}
  if raw:  # fields added since the run was recorded: the values it ran under (doi_jax/doi/config.py BEFORE_FIELD)
    old = {**old, "config": with_recorded_defaults(raw)}
  now, before = _compared(record), _compared(old)
  # A run written before a field was recorded (no data fingerprint, no `expert`) is compared on what it has.
  if "expert" not in before:
    now.pop("expert", None)
  # A run recorded before `skill_policy_init` existed started its skills afresh; the field acts only before the
  # first checkpoint, which a resumed run already has, so such a run resumes under either value.
  if isinstance(before.get("config"), dict) and isinstance(now.get("config"), dict):
    for k in START_ONLY_FIELDS:
      if k not in raw:
        now["config"].pop(k, None)
        before["config"].pop(k, None)
  for rec in (now, before):  # no `disc_projection` (any run before the option, or one without it): Π(s)'s columns
    if isinstance(rec.get("dataset"), dict):
      rec["dataset"].setdefault("disc_projection", None)
  for part in ("dataset", "expert"):
    if isinstance(before.get(part), dict) and isinstance(now.get(part), dict):
      now[part] = {k: v for k, v in now[part].items() if k in before[part]}
  diffs = runs.config_diff(now, before, where="RUN")
  if diffs:
    cfg_now = now.get("config") if isinstance(now.get("config"), dict) else {}
    unrecorded = [f"--{k.replace('_', '-')} {v}" for k, v in BEFORE_FIELD.items()
                  if raw and k not in raw and k not in START_ONLY_FIELDS and cfg_now.get(k) != v]
    hint = (f"; it was recorded before {', '.join(o.split()[0] for o in unrecorded)} existed: to resume it, pass "
            + " ".join(unrecorded)) if unrecorded else ""
    disc_before = (before.get("dataset") or {}).get("disc_projection")
    names_before = (before.get("config") or {}).get("disc_observations")
    names_now = (now.get("config") or {}).get("disc_observations")
    if names_before != names_now and old.get("disc_projection_source") != "option":
      hint += ("; it ran with --disc-observations " + " ".join(names_before) if names_before
               else "; it ran with --disc-observations and no names")
    elif disc_before != (now.get("dataset") or {}).get("disc_projection"):
      hint += ("; it ran with --disc-projection " + ",".join(str(i) for i in disc_before) if disc_before
               else "; it ran without --disc-projection")
    raise UserError(f"--out {str(run_dir)!r} holds another run (config.json differs: "
                    + "; ".join(diffs[:8]) + f"){hint}; choose another --out or repeat that run's options")
  return True


def _compared(record: dict) -> dict:
  """The parts of a config.json that must match for a run to resume: the config and the data's contents."""
  out = {"config": record.get("config"), "dataset": dict(record.get("dataset") or {})}
  expert = record.get("expert")
  if isinstance(expert, dict):
    out["expert"] = {k: expert.get(k) for k in ("num_states", "fingerprint", "share") if k in expert}
  return out


def _latest_checkpoint(path: Path) -> int | None:
  """The last finished step saved in `path` (RUN/checkpoints), None if there is none. Reads only."""
  return runs.latest_checkpoint(path, hint="use a fresh --out folder")


def _to_host(tree: Any) -> Any:
  """Device arrays -> numpy; on several hosts gathers arrays that this process sees only in part."""
  import jax
  from jax.experimental import multihost_utils

  def one(x):
    if getattr(x, "is_fully_addressable", True):
      return np.asarray(x)
    return np.asarray(multihost_utils.process_allgather(x, tiled=True))
  return jax.tree.map(one, tree)


_PHASE_OF = {"phase1": "Phase 1", "phase2": "Phase 2", "phase3": "Phase 3", "eta_max": "Phase 1",
             "eta_pair_l1": "Phase 1", "disdain_bonus": "Phase 2", "phi_kl": "Phase 3",
             "sigma_mu": "Phase 3"}


def _phase_of(key: str) -> str:
  return _PHASE_OF.get(key.split("/")[0], key)


def _first_nonfinite(metrics: dict[str, np.ndarray], step_axis: int) -> tuple[int, str] | None:
  """(step offset, key) of the earliest non-finite metric, or None."""
  best = None
  for k, v in metrics.items():
    v = np.asarray(v)
    bad = ~np.isfinite(v)
    if bad.any():
      t = int(np.argwhere(bad)[:, step_axis].min())
      if best is None or t < best[0]:
        best = (t, k)
  return best


_PRECOMPUTE_ORDER = ("classifier", "expert_value", "expert_policy")


def _first_nonfinite_precompute(metrics: dict[str, np.ndarray]) -> tuple[int, str] | None:
  """(step, key) of the first non-finite pre-compute metric, taking the stages in the order they ran
  (a NaN in V_E makes every step of the η_E-weighted BC after it NaN: the value net is named)."""
  rank = lambda k: _PRECOMPUTE_ORDER.index(k.split("/")[0]) if k.split("/")[0] in _PRECOMPUTE_ORDER else 99
  for r in sorted({rank(k) for k in metrics}):
    bad = _first_nonfinite({k: v for k, v in metrics.items() if rank(k) == r}, 0)
    if bad:
      return bad
  return None


def fit(cfg: DOIConfig, offline, expert, run_dir: Path, *, config_name: str | None = None,
        data_dir: str | None = None, num_devices: int | None = None,
        stop_after: int | None = None, progress: bool = True, expert_source: dict | None = None) -> dict:
  """Trains (or resumes) a run in `run_dir` on loaded datasets (`fit_dataset` reads a folder).

  Returns {"outer_step", "log_eta", ...} of the end. stop_after: stop (as if killed) once this many outer steps
  are checkpointed (tests). The device work runs under `jax.default_matmul_precision(cfg.matmul_precision)`.
  """
  import jax
  cfg.validate()
  offline = with_config_disc_columns(cfg, offline)
  with jax.default_matmul_precision(cfg.matmul_precision):
    return _fit(cfg, offline, expert, Path(run_dir), config_name=config_name, data_dir=data_dir,
                num_devices=num_devices, stop_after=stop_after, progress=progress, expert_source=expert_source)


def _fit(cfg: DOIConfig, offline, expert, run_dir: Path, *, config_name, data_dir, num_devices, stop_after,
         progress, expert_source) -> dict:
  import jax
  import jax.numpy as jnp
  from doi_jax.doi.trainer import Normalizer, get_trainer, make_mesh, put_data, stack

  if cfg.batch_size > offline.num_rows:
    raise UserError(f"--batch-size {cfg.batch_size}: larger than the dataset ({offline.num_rows} rows in "
                    f"{offline.path})")
  record = run_record(cfg, offline, config_name, data_dir, expert, expert_source)
  resume = check_run_dir(run_dir, record)
  eps, fsig = cfg.sweep()
  eps_arr, fs_arr = np.asarray(eps, np.float32), np.asarray(fsig, np.float32)
  num_e = len(eps)

  mesh = make_mesh(num_devices)
  norm = Normalizer.fit(offline.observations)
  disc = disc_projection_of(offline)
  data = put_data(offline, expert, offline.projection, norm, mesh, disc)
  tr = get_trainer(cfg, offline.obs_dim, offline.act_dim, len(offline.projection), offline.num_rows, mesh,
                   None if disc is None else len(disc))
  is_main = jax.process_index() == 0
  seed_key = jax.random.PRNGKey(cfg.seed)
  pre_key, init_key, run_key = (jax.random.fold_in(seed_key, i) for i in range(3))

  def target():
    return {"expert": tr.init_expert(pre_key), "doi": stack(tr.init_doi(init_key), num_e),
            "outer_step": jnp.int32(0), "obs_mean": jnp.asarray(norm.mean), "obs_std": jnp.asarray(norm.std)}

  t0 = time.time()
  if resume:
    ckpt = runs.Checkpoints(run_dir / "checkpoints", cfg.keep_checkpoints)
    latest = ckpt.latest()
    if is_main:
      what = ("already trained: ratios.npz is computed again from its last checkpoint" if latest >= cfg.outer_steps
              else f"resuming from outer step {latest} of {cfg.outer_steps}")
      print(f"{PROG}: {run_dir} {what} (the same config and data)", file=sys.stderr, flush=True)
    tree = ckpt.restore(latest, target())
    expert_state, states, step = tree["expert"], tree["doi"], int(tree["outer_step"])
    log_eta_e = tr.expert_log_ratios_jit(expert_state, data)
    if is_main:
      runs.truncate_log(run_dir / "metrics.jsonl", "outer_step", step)
  else:
    if progress and is_main and sys.stderr.isatty():  # one compiled program: no bar, so say what the wait is
      print(f"{PROG}: pre-compute (one compiled program, no progress bar): state classifier {cfg.classifier_steps} "
            f"steps, V_E {cfg.expert_value_steps}, π_E {cfg.expert_policy_steps}, then "
            f"{cfg.outer_steps} outer steps with a bar; an interrupt before the first checkpoint writes nothing",
            file=sys.stderr, flush=True)
    expert_state, pre_metrics, log_eta_e = tr.precompute_jit(pre_key, data)
    pre_metrics = _to_host(pre_metrics)
    if progress and is_main and sys.stderr.isatty():
      print(f"{PROG}: pre-compute done in {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    bad = _first_nonfinite_precompute(pre_metrics)
    if bad:
      raise UserError(f"training diverged: non-finite {bad[1]} at pre-compute step {bad[0]}; "
                      f"nothing was written (try smaller learning rates)")
    init = tr.init_doi(init_key)
    if cfg.skill_policy_init == "expert":
      init = init.replace(policy=tr.policy_from_expert(init.policy, expert_state.policy))
    states, step = stack(init, num_e), 0
    # Everything is validated and the pre-compute went well: from here on, outputs are written. A
    # folder without a checkpoint starts afresh: what an earlier attempt logged there goes.
    try:
      run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
      raise UserError(f"--out {str(run_dir)!r}: cannot create the folder ({e.strerror or e})") from None
    if is_main:
      for stale in ("metrics.jsonl", "ratios.npz"):
        (run_dir / stale).unlink(missing_ok=True)
      write_json(run_dir / "config.json", runs.with_provenance(record))
      write_json(run_dir / "precompute.json", {
          "seconds": time.time() - t0,
          **{k: {"first": float(v[0]), "last": float(v[-1]),
                 "last_10pct_mean": float(v[-max(1, len(v) // 10):].mean())} for k, v in pre_metrics.items()}})
    ckpt = runs.Checkpoints(run_dir / "checkpoints", cfg.keep_checkpoints)
    ckpt.save(0, {"expert": expert_state, "doi": states, "outer_step": jnp.int32(0),
                  "obs_mean": jnp.asarray(norm.mean), "obs_std": jnp.asarray(norm.std)})

  eps_j, fs_j = jnp.asarray(eps_arr), jnp.asarray(fs_arr)
  writer = JsonlWriter(run_dir / "metrics.jsonl") if is_main else None
  tb = _tb(run_dir / "tb", step) if is_main else None
  bar = _bar(cfg.outer_steps, step, progress and is_main)
  try:
    while step < cfg.outer_steps:
      n = min(cfg.checkpoint_every - step % cfg.checkpoint_every, cfg.outer_steps - step)
      new_states, m = tr.chunk_jit(n)(states, eps_j, fs_j, log_eta_e, data, jnp.int32(step), run_key)
      m = _to_host(m)
      bad = _first_nonfinite(m, 1)
      if bad:
        raise UserError(
            f"training diverged: non-finite {bad[1]} ({_phase_of(bad[1])}) at outer step "
            f"{step + bad[0] + 1}; the last good checkpoint (outer step {step}) is kept in "
            f"{run_dir / 'checkpoints'}")
      states = new_states
      for i in range(n):
        rec = {"outer_step": step + i + 1, "epsilon": runs.json_floats(eps_arr),
               "fixed_sigma": runs.json_floats(fs_arr), "time_s": time.time() - t0}
        rec.update({k: runs.json_floats(v[:, i]) for k, v in m.items()})
        if writer:
          writer.write(rec)
        if tb:
          _tb_write(tb, rec, eps_arr, fs_arr)
      step += n
      ckpt.save(step, {"expert": expert_state, "doi": states, "outer_step": jnp.int32(step),
                       "obs_mean": jnp.asarray(norm.mean), "obs_std": jnp.asarray(norm.std)})
      bar.update(n)
      bar.set_postfix_str("σ(μ) " + " ".join(f"{x:.2f}" for x in m["sigma_mu"][:, -1].mean(-1))
                          + " | φ " + " ".join(f"{x:.2f}" for x in m["phi_kl"][:, -1].mean(-1)))
      if stop_after is not None and step >= stop_after and step < cfg.outer_steps:
        return {"outer_step": step, "stopped": True}
  finally:
    bar.close()
    if writer:
      writer.close()
    if tb:
      tb.close()
    ckpt.close()

  log_eta = _to_host(tr.final_log_ratios_jit(states, eps_j, fs_j, log_eta_e, data))
  if is_main:
    with atomic_path(run_dir / "ratios.npz", suffix=".tmp.npz") as tmp:
      np.savez(tmp, epsilon=eps_arr, fixed_sigma=fs_arr, eta_expert=np.exp(_to_host(log_eta_e)),
               eta=np.exp(log_eta).astype(np.float32))
  return {"outer_step": step, "log_eta": log_eta, "log_eta_expert": _to_host(log_eta_e),
          "states": states}


def _tb(path: Path, resumed_at: int):
  try:
    import tensorboardX  # noqa: F401
  except ImportError:  # pragma: no cover - pinned dependency
    return None
  return runs.tb_writer(path, resumed_at)


def _tb_write(tb, rec: dict, eps: np.ndarray, fs: np.ndarray) -> None:
  t = rec["outer_step"]
  for k, v in rec.items():
    if k in ("outer_step", "epsilon", "fixed_sigma", "time_s"):
      continue
    for e, ve in enumerate(v):
      tag = f"eps{eps[e]:g}" if np.isnan(fs[e]) else f"sigma{fs[e]:g}"
      if isinstance(ve, list):
        for z, x in enumerate(ve):
          if x is not None:
            tb.add_scalar(f"{k}/{tag}/z{z}", x, t)
      elif ve is not None:
        tb.add_scalar(f"{k}/{tag}", ve, t)


def _bar(total: int, initial: int, enabled: bool):
  from tqdm import tqdm
  return tqdm(total=total, initial=initial, desc="doi train", unit="outer", disable=not enabled,
              dynamic_ncols=True)


# ------------------------------------------------------------------------------- load_run
@dataclasses.dataclass(frozen=True)
class TrainedRun:
  """A trained run, ready for evaluation. `policy_apply` and `expert_apply` are pure JAX."""
  run_dir: Path
  config: DOIConfig
  epsilons: np.ndarray       # [E] (NaN for a fixed-σ sweep entry without ε)
  fixed_sigma: np.ndarray    # [E] (NaN = learned σ(μ))
  num_skills: int
  obs_dim: int
  act_dim: int
  env_name: str | None
  projection: np.ndarray     # [P]
  outer_step: int
  obs_mean: np.ndarray
  obs_std: np.ndarray
  policy_apply: Callable     # (obs [..., D], eps_index, skill, key=None) -> actions [..., A]
  expert_apply: Callable     # (obs [..., D], key=None) -> actions [..., A]
  params: Any                # the restored checkpoint tree


def load_run(run_dir: str | os.PathLike) -> TrainedRun:
  """Loads RUN/config.json and the latest checkpoint; UserError if either is missing.

  The policies are `doi_jax.doi.inference`'s pure functions of the restored parameters and observation statistics
  (`make_inference_fn`); the Trainer is built only for the layout of the checkpoint it restores into.
  """
  import jax
  import jax.numpy as jnp
  from doi_jax.doi.inference import make_expert_inference_fn, make_inference_fn
  from doi_jax.doi.trainer import Trainer, make_mesh, stack

  from doi_jax.evaluation.inputs import other_command_folder
  run_dir = Path(run_dir)
  cfg_path = run_dir / "config.json"
  if run_dir.is_dir() and (what := other_command_folder(run_dir)) is not None:
    raise UserError(f"{str(run_dir)!r} is not a `doi train` run folder but {what}")
  if not cfg_path.is_file():
    raise UserError(f"{cfg_path}: missing; is {str(run_dir)!r} a `doi train` run folder?")
  try:
    record = json.loads(cfg_path.read_text())
    cfg = configs.from_dict(DOIConfig, with_recorded_defaults(record["config"]))
    ds = record["dataset"]
    for key in ("obs_dim", "act_dim", "num_rows", "projection"):
      ds[key]  # noqa: B018 - KeyError (reported below) if the record lacks it
  except (OSError, ValueError, KeyError, TypeError) as e:
    raise UserError(f"{cfg_path}: unreadable ({type(e).__name__}: {e})") from None
  if _latest_checkpoint(run_dir / "checkpoints") is None:
    raise UserError(f"{run_dir / 'checkpoints'}: no checkpoint yet; run `doi train` first")
  eps, fs = cfg.sweep()
  tr = Trainer(dataclasses.replace(cfg, batch_size=1), ds["obs_dim"], ds["act_dim"],
               len(ds["projection"]), ds["num_rows"], make_mesh(1), len(ds.get("disc_projection", ds["projection"])))
  # The checkpoint's layout only (shapes, dtypes, one device): initialising the networks and optimiser states
  # op by op, only to overwrite them, cost tens of seconds on a CPU.
  layout = jax.eval_shape(lambda k: {"expert": tr.init_expert(k), "doi": stack(tr.init_doi(k), len(eps)),
                                     "outer_step": jnp.int32(0), "obs_mean": jnp.zeros(ds["obs_dim"]),
                                     "obs_std": jnp.ones(ds["obs_dim"])}, jax.random.PRNGKey(0))
  device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
  target = jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=device), layout)
  with runs.Checkpoints(run_dir / "checkpoints", read_only=True) as ckpt:
    tree = ckpt.restore(ckpt.latest(), target)
  mean, std = tree["obs_mean"], tree["obs_std"]
  policy_apply = make_inference_fn(tree["doi"].policy.params, mean, std, act_dim=ds["act_dim"],
                                   hidden=cfg.policy_hidden, num_skills=cfg.num_skills)
  expert_apply = make_expert_inference_fn(tree["expert"].policy.params, mean, std, act_dim=ds["act_dim"],
                                          hidden=cfg.policy_hidden)
  return TrainedRun(run_dir=run_dir, config=cfg, epsilons=np.asarray(eps, np.float32),
                    fixed_sigma=np.asarray(fs, np.float32), num_skills=cfg.num_skills, obs_dim=ds["obs_dim"],
                    act_dim=ds["act_dim"], env_name=ds.get("env"),
                    projection=np.asarray(ds["projection"]), outer_step=int(tree["outer_step"]),
                    obs_mean=np.asarray(mean), obs_std=np.asarray(std), policy_apply=policy_apply,
                    expert_apply=expert_apply, params=tree)


if __name__ == "__main__":
  from doi_jax.cli import main as cli_main
  sys.exit(cli_main(["train", *sys.argv[1:]]))
