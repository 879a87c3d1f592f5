"""What `doi eval` reads: the run folder written by `doi train` (ratios.npz, config.json, metrics.jsonl), the sweep it
ran, the seed runs to aggregate with it, its dataset folder and the env settings that reproduce the data.

config.json is `doi train`'s record (doi_jax/train.py `run_record`): {"config": the DOIConfig fields, "dataset":
{"env", "num_rows", "fingerprint", ...}, "expert": {"num_states", "fingerprint", "path", "share"} (D_E and how it was
given), "config_name", "data": the dataset folder, "format_version"}.
"""

from __future__ import annotations

import json
import os
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from doi_jax import configs
from doi_jax.errors import UserError

DEFAULT_ENV = "solo12_locomotion"
DEFAULT_COMMAND = (1.0, 0.0, 0.0)
# The env a data env's policies walk in, and its obstacle variant (the obstacle test runs only where there is one)
LOCOMOTION_ENV = {"solo12_obstacle": "solo12_locomotion"}
OBSTACLE_ENV = {"solo12_locomotion": "solo12_obstacle", "solo12_obstacle": "solo12_obstacle"}


def simulated_envs() -> tuple[str, ...]:
  """The envs `doi eval` can simulate: every env of the registry (`envs.names()`, user-registered ones too)."""
  import envs  # cheap: the env modules load only when an env is made
  return envs.names()


def __getattr__(attr: str):
  if attr == "SIMULATED_ENVS":  # kept as an attribute; computed, so that it includes envs registered later
    return simulated_envs()
  raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")


def log(msg: str) -> None:
  print(f"[doi eval] {msg}", flush=True)


def other_command_folder(run: Path) -> str | None:
  """What `run` is when another command wrote it (a `doi dads train` run, a `doi collect` data folder), as the end
  of a refusal; None otherwise."""
  if (run / "collect.json").is_file() or (run / "offline.hdf5").is_file():
    return "a data folder (of `doi collect`): pass it as --data, and --run the --out folder of `doi train`"
  try:
    rec = json.loads((run / "config.json").read_text())
  except (OSError, ValueError):
    return None
  from doi_jax.runs import is_dads_record
  if is_dads_record(rec):
    return f"a `doi dads train` run: evaluate it with `doi dads eval --run {run}`"
  return None


def check_fingerprint(offline, config: dict, what: str, after: str = "") -> None:
  """UserError when `offline` is not the dataset the run (RUN/config.json as `config`) was trained on, by the
  fingerprint `doi train` recorded (a run recorded without one passes). `what` names the data in the message."""
  recorded = (config.get("dataset") or {}).get("fingerprint")
  if not recorded:
    return
  from doi_jax.train import _dataset_summary  # the fingerprint `doi train` records
  now = _dataset_summary(offline)["fingerprint"]
  if now != recorded:
    raise UserError(f"{what} is not the dataset this run was trained on (fingerprint {now} against the run's "
                    f"{recorded}){after}")


def check_run_dir(run: str | os.PathLike) -> Path:
  run = Path(run)
  if not run.is_dir():
    raise UserError(f"run folder {str(run)!r} does not exist (expected the --out folder of `doi train`)")
  if (what := other_command_folder(run)) is not None:
    raise UserError(f"{str(run)!r} is not a `doi train` run folder but {what}")
  if not (run / "config.json").is_file():
    raise UserError(f"{str(run)!r} is not a `doi train` run folder (no config.json in it)")
  if not (run / "ratios.npz").is_file():
    raise UserError(f"{run / 'ratios.npz'}: missing — this run has not finished training "
                    f"(`doi train` writes ratios.npz at the end)")
  return run


def load_ratios(run: Path) -> dict[str, np.ndarray]:
  """RUN/ratios.npz, validated: `epsilon [E]`, `eta_expert [N]`, `eta [E, Z, N]` (and `fixed_sigma [E]`)."""
  path = run / "ratios.npz"
  try:
    with np.load(path) as f:
      r = {k: np.asarray(f[k]) for k in f.files}
  except Exception as e:  # corrupt/truncated zip
    raise UserError(f"{path}: cannot be read ({e})") from e
  for k in ("epsilon", "eta_expert", "eta"):
    if k not in r:
      raise UserError(f"{path}: missing array {k!r} (has {sorted(r)})")
  eps, eta, eta_e = r["epsilon"].astype(np.float64), r["eta"], r["eta_expert"]
  if eps.ndim != 1 or eta.ndim != 3 or eta_e.ndim != 1:
    raise UserError(f"{path}: expected epsilon [E], eta [E, Z, N], eta_expert [N]; got {eps.shape}, {eta.shape}, "
                    f"{eta_e.shape}")
  if eta.shape[0] != eps.shape[0] or eta.shape[2] != eta_e.shape[0]:
    raise UserError(f"{path}: shapes disagree: epsilon {eps.shape}, eta {eta.shape}, eta_expert {eta_e.shape}")
  if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(eta_e))):
    raise UserError(f"{path}: eta / eta_expert contain non-finite values")
  out = {"epsilon": eps, "eta": eta, "eta_expert": eta_e}
  if "fixed_sigma" in r and r["fixed_sigma"].shape == eps.shape:
    out["fixed_sigma"] = r["fixed_sigma"].astype(np.float64)
  return out


def read_config(run: Path) -> dict:
  """RUN/config.json, or {} when there is none."""
  path = run / "config.json"
  if not path.is_file():
    return {}
  try:
    return json.loads(path.read_text())
  except json.JSONDecodeError as e:
    raise UserError(f"{path}: not valid JSON ({e})") from e


def read_training_log(run: Path) -> list[dict]:
  """RUN/metrics.jsonl records that carry σ(μ) and φ (a torn last line from a killed run is skipped)."""
  path = run / "metrics.jsonl"
  if not path.is_file():
    return []
  out = []
  for line in path.read_text().splitlines():
    try:
      rec = json.loads(line)
    except json.JSONDecodeError:
      continue
    if "sigma_mu" in rec and "phi_kl" in rec and "outer_step" in rec:
      out.append(rec)
  return out


PRECOMPUTE_KEYS = ("classifier/accuracy", "expert_reward/kappa", "expert_reward/start_gap", "expert_ratio/ess_share")


def read_precompute(run: Path) -> dict[str, float]:
  """The pre-compute's results from RUN/precompute.json: κ of R_E, the start gap of R_E in nats and η_E's effective
  sample share (their final values), and the classifier's accuracy (the mean of its last 10 % of steps, as noisy
  per batch): {key: value} for those it holds ({} for a run without the file)."""
  path = run / "precompute.json"
  try:
    rec = json.loads(path.read_text())
  except (OSError, json.JSONDecodeError):
    return {}
  out = {}
  for k in PRECOMPUTE_KEYS:
    v = rec.get(k)
    if isinstance(v, dict) and isinstance(v.get("last"), (int, float)):
      out[k] = float(v["last_10pct_mean"] if k == "classifier/accuracy" else v["last"])
  return out


def train_command(run: Path, config: dict) -> str | None:
  """The `doi train` command that reproduces RUN: its named config plus every field that differs from it."""
  if not isinstance(config.get("config"), dict):
    return None
  from doi_jax.doi.config import NAMED, with_recorded_defaults
  name = config.get("config_name") or "default"
  parts = ["doi train"]
  if config.get("data"):
    parts.append(f"--data {shlex.quote(str(config['data']))}")
  expert = config.get("expert") if isinstance(config.get("expert"), dict) else {}
  if expert.get("path"):
    parts.append(f"--expert {shlex.quote(str(expert['path']))}")
  if expert.get("share") is not None:
    parts.append(f"--expert-share {expert['share']:g}")
  if config.get("projection_option"):
    parts.append("--projection " + ",".join(str(i) for i in config["projection_option"]))
  dataset = config.get("dataset") if isinstance(config.get("dataset"), dict) else {}
  # the discriminator's columns: given again only where --disc-projection chose them (a record without the source
  # predates names: then the option or the data's attribute did; the option also gives the attribute's columns)
  source = config.get("disc_projection_source", "option")
  doi_variant = config["config"].get("variant", "doi") == "doi"
  if (disc := dataset.get("disc_projection")) and source == "option" and doi_variant:
    parts.append("--disc-projection " + ",".join(str(i) for i in disc))
  parts += [f"--config {shlex.quote(name)}", f"--out {shlex.quote(str(run))}"]
  base = configs.to_dict(NAMED[name]) if name in NAMED else {}
  for k, v in with_recorded_defaults(config["config"]).items():
    if k in base and base[k] != v:
      vals = v if isinstance(v, list) else [v]
      parts.append(f"--{k.replace('_', '-')} " + " ".join(shlex.quote(str(x)) for x in vals))
  return " ".join(parts)


def sweep_of(ratios: dict[str, np.ndarray], config: dict) -> dict:
  """What the run's sweep entries vary: the KL bound ε (DOI), or a fixed σ(μ_z) (Supplementary D, `--fixed-sigma`).

  ratios.npz's `fixed_sigma` is NaN for a learned σ(μ_z); `--variant smodice-dagger` pins σ to 1 but is no fixed-σ
  sweep. Returns {axis: "epsilon" | "fixed_sigma", values [E], labels [E] (short, for legends/tables), xlabel,
  epsilon [E]}.
  """
  eps = np.asarray(ratios["epsilon"], np.float64)
  fs = ratios.get("fixed_sigma")
  variant = (config.get("config") or {}).get("variant")
  if fs is not None and np.all(np.isfinite(fs)) and variant != "smodice-dagger":
    return {"axis": "fixed_sigma", "values": fs.tolist(), "epsilon": eps.tolist(), "xlabel": "fixed σ(μ_z)",
            "labels": [f"σ={x:g}" for x in fs]}
  if not np.all(np.isfinite(eps)):
    raise UserError(f"ratios.npz: epsilon has non-finite entries {eps.tolist()} and the run records no fixed σ")
  return {"axis": "epsilon", "values": eps.tolist(), "epsilon": eps.tolist(), "xlabel": "KL bound ε",
          "labels": [f"ε={x:g}" for x in eps]}


def resolve_seed_runs(run: Path, seeds: tuple[str, ...]) -> list[Path]:
  """The other training runs to aggregate with `run`: the folders given, or for one number N the N − 1 siblings
  RUN-seed1 … RUN-seed{N−1}."""
  if not seeds:
    return []
  if len(seeds) == 1 and seeds[0].isdigit():
    n = int(seeds[0])
    if n < 1:
      raise UserError(f"--seeds {n}: need at least 1")
    out = []
    for k in range(1, n):
      sibling = Path(f"{run}-seed{k}")
      if not sibling.is_dir():
        raise UserError(f"--seeds {n}: no run folder for seed {k}; looked for {sibling}")
      out.append(sibling)
    return out
  return [Path(s) for s in seeds]


def data_dir_of(data: str | None, config: dict) -> Path | None:
  """The dataset folder: `--data` (checked), else the one RUN/config.json records when it still holds offline.hdf5."""
  if data:
    d = Path(data)
    if not (d / "offline.hdf5").is_file():
      raise UserError(f"--data {data}: no offline.hdf5 in that folder")
    return d
  v = config.get("data")
  if isinstance(v, str) and v and (Path(v) / "offline.hdf5").is_file():
    return Path(v)
  return None


def env_settings(offline, data_dir: Path | None, env_name: str | None = None) -> dict:
  """The env config overrides that reproduce the data's env: the collector's command and episode length (DATA/
  collect.json, overridden by the dataset attrs `command`, `episode_length`), domain randomisation on; without a
  record, the paper's fixed forward command (1, 0, 0) m/s.

  With `env_name`, only the overrides that env takes (`envs.config_fields`): a D4RL env has an episode length but no
  command and no domain randomisation; an env whose fields are not known in advance gets the episode length only.
  """
  rec: dict[str, Any] = {}
  c = _collect_record(data_dir)
  rec.update({k: c[k] for k in ("command", "episode_length", "heading_deg") if k in c})
  if offline is not None:
    for k in ("command", "episode_length", "heading_deg"):
      v = offline.attrs.get(k)
      if isinstance(v, (str, bytes)):  # `doi collect` writes the command as a JSON list
        try:
          v = json.loads(v)
        except json.JSONDecodeError:
          continue
      if v is not None:
        rec[k] = v
  out: dict[str, Any] = {"randomize": True}
  if "episode_length" in rec:
    out["episode_length"] = int(rec["episode_length"])
  if rec.get("heading_deg"):  # an ant collected for another direction of travel: its reward
    out["heading_deg"] = float(rec["heading_deg"])
  cmd = rec.get("command")
  out["fixed_command"] = DEFAULT_COMMAND if cmd is None else tuple(float(x) for x in cmd)
  if env_name is not None:
    import envs
    fields = envs.config_fields(env_name)
    out = {k: v for k, v in out.items() if (k in fields if fields is not None else k == "episode_length")}
  return out


def _collect_record(data_dir: Path | None) -> dict:
  """DATA/collect.json, or {} when there is none or it cannot be read."""
  if data_dir is None or not (data_dir / "collect.json").is_file():
    return {}
  try:
    c = json.loads((data_dir / "collect.json").read_text())
  except (OSError, json.JSONDecodeError):
    return {}
  return c if isinstance(c, dict) else {}


def reference_returns(offline, data_dir: Path | None) -> dict | None:
  """The data's reference returns for D4RL's normalised score 100·(R − R_random)/(R_expert − R_random):
  {"random", "expert", "source"}, or None when the data records none (or unusable ones).

  Read from DATA/collect.json (`reference_returns` at the top or under `results`, as the D4RL collection writes it),
  overridden by the dataset attr `reference_returns` (a JSON object or a dict), as the env settings are. Each value
  is a number or a summary with a `mean`; the two must be finite and differ.
  """
  found = None
  c = _collect_record(data_dir)
  for where, v in (("collect.json", c.get("reference_returns")),
                   ("collect.json results", (c.get("results") or {}).get("reference_returns")
                    if isinstance(c.get("results"), dict) else None)):
    ref = _reference(v)
    if ref is not None:
      found = {**ref, "source": where}
      break
  if offline is not None:
    v = offline.attrs.get("reference_returns")
    if isinstance(v, (str, bytes)):
      try:
        v = json.loads(v)
      except json.JSONDecodeError:
        v = None
    ref = _reference(v)
    if ref is not None:
      found = {**ref, "source": "offline.hdf5 attr reference_returns"}
  return found


def _reference(v) -> dict | None:
  if not isinstance(v, dict):
    return None
  out = {}
  for k in ("random", "expert"):
    x = v.get(k)
    if isinstance(x, dict):
      x = x.get("mean")
    try:
      x = float(x)
    except (TypeError, ValueError):
      return None
    if not np.isfinite(x):
      return None
    out[k] = x
  return out if out["expert"] != out["random"] else None
