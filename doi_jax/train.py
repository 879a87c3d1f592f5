"""`doi train`: train DOI skills offline from a dataset folder, and `load_run` to use them.

    doi train --data DIR --config default|paper --out RUN [--epsilon 0 1 2 4]
              [--fixed-sigma 0.2 0.5 ...] [--variant doi|smodice-dagger] [--FIELD VALUE ...]

The ε (or fixed-σ) sweep trains as one program (jax.vmap). RUN/ holds config.json,
precompute.json, metrics.jsonl (one record per outer step), tb/ (TensorBoard), checkpoints/
(orbax; the observation statistics are part of it) and, at the end, ratios.npz. Every option and
the dataset are checked, and the pre-compute (classifier, V_E, π_E) runs, before anything is
written. Running the same command again resumes from the last checkpoint; once RUN holds a
checkpoint, a different config is refused (a RUN with config.json but no checkpoint holds no
finished step: it starts afresh and its config.json is overwritten).

Multi-host: set JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID (or run under a
launcher that jax.distributed.initialize() auto-detects, e.g. SLURM, and set DOI_DISTRIBUTED=1)
on every host, give every host the same --data and --out (a shared file system). Each host
loads the dataset, the mesh spans all devices of all hosts, process 0 writes the logs, and
orbax writes the checkpoints from all processes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from doi_jax import configs
from doi_jax.doi.config import NAMED, DOIConfig
from doi_jax.errors import UserError
from doi_jax.fileio import JsonlWriter, atomic_path, write_json

DESCRIPTION = ("Train DOI skills offline (pre-compute the SMODICE expert, then the DOI loop). Required: "
               "--data DIR (with offline.hdf5, expert.hdf5) and --out RUN (the run folder). Optional: "
               "--config NAME (default | paper); the fields below override it. The same command again "
               "resumes the run.")


def maybe_initialize_distributed() -> None:
  """jax.distributed.initialize() when the environment describes a multi-process run."""
  import jax
  if os.environ.get("JAX_COORDINATOR_ADDRESS") or os.environ.get("DOI_DISTRIBUTED") == "1":
    jax.distributed.initialize()


def parse_args(argv: list[str]) -> tuple[str | None, str | None, str, DOIConfig]:
  pre = argparse.ArgumentParser(add_help=False)
  pre.add_argument("--data")
  pre.add_argument("--out")
  pre.add_argument("--config", default="default")
  known, rest = pre.parse_known_args(argv)
  cfg = configs.override(configs.pick(NAMED, known.config), rest, prog="doi train",
                         description=DESCRIPTION)
  return known.data, known.out, known.config, cfg


def _dataset_summary(offline) -> dict:
  return {"num_rows": int(offline.num_rows), "obs_dim": int(offline.obs_dim),
          "act_dim": int(offline.act_dim), "projection": [int(i) for i in offline.projection],
          "env": offline.env_name, "num_episodes": int(offline.init_mask.sum())}


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
  if isinstance(a, dict) and isinstance(b, dict):
    out = []
    for k in sorted(set(a) | set(b)):
      out += _diff(a.get(k, "<absent>"), b.get(k, "<absent>"), f"{prefix}{k}.")
    return out
  return [] if a == b else [f"{prefix[:-1]}: {b!r} in RUN, {a!r} now"]


def _json_floats(x) -> list:
  """NaN -> None, so metrics.jsonl is strict JSON."""
  arr = np.asarray(x, np.float64)
  return np.where(np.isnan(arr), None, arr).tolist() if arr.ndim else (None if np.isnan(arr) else float(arr))


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else list(argv)
  try:
    data_dir, out, config_name, cfg = parse_args(argv)
  except SystemExit as e:  # --help, or tyro's own usage error
    return int(e.code or 0)
  if not data_dir:
    raise UserError("--data DIR is required (a folder with offline.hdf5 and expert.hdf5)")
  if not out:
    raise UserError("--out RUN is required (the run folder)")
  cfg.validate()
  check_out_folder(out)  # before the dataset is read: a path through a file fails at once
  maybe_initialize_distributed()
  from doi_jax.dataset import load_pair
  offline, expert = load_pair(data_dir)
  fit(cfg, offline, expert, Path(out), config_name=config_name, data_dir=data_dir)
  return 0


def run_record(cfg: DOIConfig, offline, config_name: str | None, data_dir: str | None) -> dict:
  return {"config": configs.to_dict(cfg), "dataset": _dataset_summary(offline),
          "config_name": config_name, "data": str(Path(data_dir).resolve()) if data_dir else None,
          "format_version": 1}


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
    return False
  if not cfg_path.exists():
    raise UserError(f"--out {str(run_dir)!r} has checkpoints but no config.json; use a fresh folder")
  try:
    old = json.loads(cfg_path.read_text())
    if not isinstance(old, dict):
      raise ValueError("not a JSON object")
  except (OSError, ValueError) as e:
    raise UserError(f"{cfg_path}: unreadable ({e}); use a fresh --out folder") from None
  diffs = _diff({"config": record["config"], "dataset": record["dataset"]},
                {"config": old.get("config"), "dataset": old.get("dataset")})
  if diffs:
    raise UserError(f"--out {str(run_dir)!r} holds another run (config.json differs: "
                    + "; ".join(diffs[:8]) + "); choose another --out or repeat that run's options")
  return True


class _Checkpoints:
  """orbax CheckpointManager over RUN/checkpoints (synchronous: a returned save is on disk).

  read_only: for looking and restoring; creates and changes nothing (the folder must exist).
  """

  def __init__(self, path: Path, keep: int, read_only: bool = False):
    import logging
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
      self.mngr = ocp.CheckpointManager(path.resolve(), options=options)
    finally:
      absl.setLevel(level)

  def latest(self) -> int | None:
    return self.mngr.latest_step()

  def save(self, step: int, tree: Any) -> None:
    self.mngr.save(step, args=self.ocp.args.StandardSave(tree), force=True)
    self.mngr.wait_until_finished()

  def restore(self, step: int, target: Any) -> Any:
    return self.mngr.restore(step, args=self.ocp.args.StandardRestore(target))

  def close(self) -> None:
    self.mngr.close()


def _latest_checkpoint(path: Path) -> int | None:
  """The last finished step saved in `path` (RUN/checkpoints), None if there is none. Reads only."""
  if not os.path.lexists(path):
    return None
  if not path.is_dir():
    raise UserError(f"{path}: not a folder; use a fresh --out folder")
  ckpt = _Checkpoints(path, 1, read_only=True)
  try:
    return ckpt.latest()
  finally:
    ckpt.close()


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
        stop_after: int | None = None, progress: bool = True) -> dict:
  """Trains (or resumes) a run in `run_dir`. Returns {"outer_step", "log_eta", ...} of the end.

  stop_after: stop (as if killed) once this many outer steps are checkpointed (tests).
  """
  import jax
  import jax.numpy as jnp
  jax.config.update("jax_default_matmul_precision", cfg.matmul_precision)
  from doi_jax.doi.trainer import Normalizer, get_trainer, make_mesh, put_data, stack

  cfg.validate()
  if cfg.batch_size > offline.num_rows:
    raise UserError(f"--batch-size {cfg.batch_size}: larger than the dataset ({offline.num_rows} rows in "
                    f"{offline.path})")
  record = run_record(cfg, offline, config_name, data_dir)
  resume = check_run_dir(run_dir, record)
  eps, fsig = cfg.sweep()
  eps_arr, fs_arr = np.asarray(eps, np.float32), np.asarray(fsig, np.float32)
  num_e = len(eps)

  mesh = make_mesh(num_devices)
  norm = Normalizer.fit(offline.observations)
  data = put_data(offline, expert, offline.projection, norm, mesh)
  tr = get_trainer(cfg, offline.obs_dim, offline.act_dim, len(offline.projection), offline.num_rows, mesh)
  is_main = jax.process_index() == 0
  seed_key = jax.random.PRNGKey(cfg.seed)
  pre_key, init_key, run_key = (jax.random.fold_in(seed_key, i) for i in range(3))

  def target():
    return {"expert": tr.init_expert(pre_key), "doi": stack(tr.init_doi(init_key), num_e),
            "outer_step": jnp.int32(0), "obs_mean": jnp.asarray(norm.mean), "obs_std": jnp.asarray(norm.std)}

  t0 = time.time()
  if resume:
    ckpt = _Checkpoints(run_dir / "checkpoints", cfg.keep_checkpoints)
    latest = ckpt.latest()
    tree = ckpt.restore(latest, target())
    expert_state, states, step = tree["expert"], tree["doi"], int(tree["outer_step"])
    log_eta_e = tr.expert_log_ratios_jit(expert_state, data)
    _truncate_metrics(run_dir / "metrics.jsonl", step)
  else:
    expert_state, pre_metrics, log_eta_e = tr.precompute_jit(pre_key, data)
    pre_metrics = _to_host(pre_metrics)
    bad = _first_nonfinite_precompute(pre_metrics)
    if bad:
      raise UserError(f"training diverged: non-finite {bad[1]} at pre-compute step {bad[0]}; "
                      f"nothing was written (try smaller learning rates)")
    states, step = stack(tr.init_doi(init_key), num_e), 0
    # Everything is validated and the pre-compute went well: from here on, outputs are written. A
    # folder without a checkpoint starts afresh: what an earlier attempt logged there goes.
    try:
      run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
      raise UserError(f"--out {str(run_dir)!r}: cannot create the folder ({e.strerror or e})") from None
    if is_main:
      for stale in ("metrics.jsonl", "ratios.npz"):
        (run_dir / stale).unlink(missing_ok=True)
      write_json(run_dir / "config.json", record)
      write_json(run_dir / "precompute.json", {
          "seconds": time.time() - t0,
          **{k: {"first": float(v[0]), "last": float(v[-1]),
                 "last_10pct_mean": float(v[-max(1, len(v) // 10):].mean())} for k, v in pre_metrics.items()}})
    ckpt = _Checkpoints(run_dir / "checkpoints", cfg.keep_checkpoints)
    ckpt.save(0, {"expert": expert_state, "doi": states, "outer_step": jnp.int32(0),
                  "obs_mean": jnp.asarray(norm.mean), "obs_std": jnp.asarray(norm.std)})

  eps_j, fs_j = jnp.asarray(eps_arr), jnp.asarray(fs_arr)
  writer = JsonlWriter(run_dir / "metrics.jsonl") if is_main else None
  tb = _tb(run_dir / "tb") if is_main else None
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
        rec = {"outer_step": step + i + 1, "epsilon": _json_floats(eps_arr),
               "fixed_sigma": _json_floats(fs_arr), "time_s": time.time() - t0}
        rec.update({k: _json_floats(v[:, i]) for k, v in m.items()})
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


def _truncate_metrics(path: Path, step: int) -> None:
  """Drops records logged after the checkpoint we resume from (a kill between log and save)."""
  if not path.exists():
    return
  lines = [l for l in path.read_text().splitlines() if l.strip()]
  keep = [l for l in lines if json.loads(l).get("outer_step", 0) <= step]
  if len(keep) != len(lines):
    with atomic_path(path) as tmp:
      tmp.write_text("".join(l + "\n" for l in keep))


def _tb(path: Path):
  try:
    from tensorboardX import SummaryWriter
  except ImportError:  # pragma: no cover - pinned dependency
    return None
  return SummaryWriter(str(path))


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
  """Loads RUN/config.json and the latest checkpoint; UserError if either is missing."""
  import jax
  import jax.numpy as jnp
  from doi_jax.doi.networks import tanh_gaussian_sample
  from doi_jax.doi.trainer import Trainer, make_mesh, stack

  run_dir = Path(run_dir)
  cfg_path = run_dir / "config.json"
  if not cfg_path.is_file():
    raise UserError(f"{cfg_path}: missing; is {str(run_dir)!r} a `doi train` run folder?")
  try:
    record = json.loads(cfg_path.read_text())
    cfg = configs.from_dict(DOIConfig, record["config"])
    ds = record["dataset"]
    for key in ("obs_dim", "act_dim", "num_rows", "projection"):
      ds[key]  # noqa: B018 - KeyError (reported below) if the record lacks it
  except (OSError, ValueError, KeyError, TypeError) as e:
    raise UserError(f"{cfg_path}: unreadable ({type(e).__name__}: {e})") from None
  if _latest_checkpoint(run_dir / "checkpoints") is None:
    raise UserError(f"{run_dir / 'checkpoints'}: no checkpoint yet; run `doi train` first")
  ckpt = _Checkpoints(run_dir / "checkpoints", cfg.keep_checkpoints, read_only=True)
  latest = ckpt.latest()
  eps, fs = cfg.sweep()
  tr = Trainer(dataclasses.replace(cfg, batch_size=1), ds["obs_dim"], ds["act_dim"],
               len(ds["projection"]), ds["num_rows"], make_mesh(1))
  k = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0)
  target = {"expert": tr.init_expert(k), "doi": stack(tr.init_doi(k), len(eps)),
            "outer_step": jnp.int32(0), "obs_mean": jnp.zeros(ds["obs_dim"]),
            "obs_std": jnp.ones(ds["obs_dim"])}
  tree = ckpt.restore(latest, target)
  ckpt.close()
  mean, std = tree["obs_mean"], tree["obs_std"]
  pol_params, exp_params = tree["doi"].policy.params, tree["expert"].policy.params
  net, z = tr.policy_net, cfg.num_skills

  def policy_apply(obs, eps_index, skill, key=None):
    obs = jnp.asarray(obs, jnp.float32)
    params = jax.tree.map(lambda x: x[eps_index], pol_params)
    onehot = jnp.broadcast_to(jax.nn.one_hot(skill, z, dtype=obs.dtype), obs.shape[:-1] + (z,))
    m, s = net.apply(params, (obs - mean) / std, onehot)
    return tanh_gaussian_sample(m, s, key)

  def expert_apply(obs, key=None):
    obs = jnp.asarray(obs, jnp.float32)
    m, s = net.apply(exp_params, (obs - mean) / std, jnp.ones(obs.shape[:-1] + (1,), obs.dtype))
    return tanh_gaussian_sample(m, s, key)

  return TrainedRun(run_dir=run_dir, config=cfg, epsilons=np.asarray(eps, np.float32),
                    fixed_sigma=np.asarray(fs, np.float32), num_skills=z, obs_dim=ds["obs_dim"],
                    act_dim=ds["act_dim"], env_name=ds.get("env"),
                    projection=np.asarray(ds["projection"]), outer_step=int(tree["outer_step"]),
                    obs_mean=np.asarray(mean), obs_std=np.asarray(std), policy_apply=policy_apply,
                    expert_apply=expert_apply, params=tree)


if __name__ == "__main__":
  from doi_jax.cli import main as cli_main
  sys.exit(cli_main(["train", *sys.argv[1:]]))
