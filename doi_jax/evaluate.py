"""`doi eval`: evaluate a trained DOI run offline (ratios) and online (Monte Carlo in MJX); write figures and a report.

    doi eval --run runs/default [--data data/default] [--episodes 32] [--seeds RUN2 RUN3 | --seeds N] [--no-video]

What it measures (the paper's Figs. 2–4 and the obstacle experiment):
- Offline, from RUN/ratios.npz: the distribution of η_z over D_O per skill and ε, and the mean pairwise E_{D_O}|η_zi − η_zj|.
- Online, when the run's dataset names a simulator (dataset attr `env`): every (ε, skill) policy and the SMODICE expert
  π_E walk `--episodes` episodes with the data's domain randomisation and command, all in ONE jitted `lax.scan` rollout
  vmapped over ε × skills × episodes. Per skill: return (also as % of the SMODICE expert and of the data's expert
  episodes), velocity-tracking error |vx − command|, mean base height, fall rate, successor representation
  ψ_z = E[Σ_t γ^t φ(s_t)] from the initial state; per ε: mean pairwise ‖ψ_zi − ψ_zj‖₂ and the std over skills of the
  mean base height. Every number comes with its episode count and a 95% confidence interval.
- Obstacle: the same policies walk at a box of each `--obstacle-heights` (env solo12_obstacle); success rates, robust skills.
- Seeds: other training runs of the same sweep are evaluated the same way and aggregated (mean and std across runs).
- Training dynamics from RUN/metrics.jsonl: σ(μ_z) and φ_z − ε over outer steps (Fig. 4).

Writes RUN/eval.json, RUN/figures/*.png, RUN/videos/*.mp4, RUN/report.md (each atomically). Runs whose data has no
simulator (e.g. the synthetic point mass) get the offline metrics and figures only; report.md says so.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from doi_jax import configs, metrics
from doi_jax.errors import UserError
from doi_jax.fileio import atomic_path, write_json

SIMULATED_ENVS = ("solo12_locomotion", "solo12_obstacle")
DEFAULT_ENV = "solo12_locomotion"
DEFAULT_COMMAND = (1.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class EvalConfig:
  """Options of `doi eval` (any field: `--field value`)."""
  run: str = ""
  """Run folder written by `doi train` (holds config.json, ratios.npz, checkpoints/, metrics.jsonl)."""
  data: str | None = None
  """Dataset folder with offline.hdf5 (default: the one recorded in RUN/config.json). Needed for the data expert's
  return and the per-behaviour η shares; evaluation goes on without it."""
  out: str | None = None
  """Where to write eval.json, figures/, videos/, report.md (default: RUN)."""
  episodes: int = 32
  """Monte Carlo episodes per policy (each ε × skill, and the SMODICE expert)."""
  seeds: tuple[str, ...] = ()
  """Other training runs (seeds) of the same ε sweep to aggregate with RUN: run folders, or one number N meaning
  RUN plus the N − 1 sibling runs RUN-seed1 … RUN-seed{N−1} (also accepted: RUN_seed1 …, RUN/../seed1 …)."""
  fixed_sigma_run: str | None = None
  """A companion run trained with `--fixed-sigma ...` (Supplementary D): evaluated the same way, its figures
  (S1, S2) and tables go into this report."""
  episode_length: int = 0
  """Steps per episode; 0 = the env's (as the data)."""
  gamma: float = 0.99
  """Discount of the successor representation ψ_z (SMODICE default)."""
  obstacle_heights: tuple[float, ...] = (0.3, 0.6)
  """Box heights (m) of the obstacle experiment."""
  obstacle_episodes: int = 0
  """Episodes per policy and box height; 0 = `episodes`."""
  no_obstacle: bool = False
  """Skip the obstacle experiment."""
  robust_threshold: float = 0.5
  """A skill counts as robust at a box height when its success rate is at least this."""
  no_video: bool = False
  """Skip rendering videos."""
  video_steps: int = 150
  """Frames per video (50 fps: 150 = 3 s)."""
  video_epsilons: str = "max"
  """Which ε get per-skill videos: "max" (the most diverse), "all", or comma-separated ε values."""
  video_format: str = "mp4"
  """mp4 or gif."""
  render_height: int = 240
  """Video frame height (px)."""
  render_width: int = 320
  """Video frame width (px)."""
  bootstrap: int = 200
  """Bootstrap resamples for the CIs of the across-skill statistics (SR distance, base-height std)."""
  seed: int = 0
  """PRNG seed of the rollouts (resets, domain randomisation, noise)."""


def parse(argv: list[str]) -> EvalConfig:
  cfg = configs.override(EvalConfig(), list(argv), prog="doi eval",
                         description="Evaluate a trained DOI run: offline ratio metrics, MJX Monte Carlo, obstacle "
                                     "test, figures, videos, report.md.")
  if not cfg.run:
    raise UserError("--run is required: the folder written by `doi train`")
  if cfg.episodes < 1:
    raise UserError(f"--episodes must be at least 1, got {cfg.episodes}")
  if cfg.video_format not in ("mp4", "gif"):
    raise UserError(f"--video-format must be mp4 or gif, got {cfg.video_format!r}")
  if cfg.out:  # here, not after the whole simulation, when the first figure is written
    from doi_jax.train import check_out_folder
    check_out_folder(cfg.out, "--out")
  return cfg


# ---------------------------------------------------------------------------------------------
# Inputs


def _check_run_dir(run: str | os.PathLike) -> Path:
  run = Path(run)
  if not run.is_dir():
    raise UserError(f"run folder {str(run)!r} does not exist (expected the --out folder of `doi train`)")
  if not (run / "ratios.npz").is_file():
    raise UserError(f"{run / 'ratios.npz'}: missing — this run has not finished training "
                    f"(`doi train` writes ratios.npz at the end)")
  return run


def load_ratios(run: Path) -> dict[str, np.ndarray]:
  """RUN/ratios.npz, validated: `epsilon [E]`, `eta_expert [N]`, `eta [E, Z, N]`."""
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
  path = run / "config.json"
  if not path.is_file():
    return {}
  try:
    return json.loads(path.read_text())
  except json.JSONDecodeError as e:
    raise UserError(f"{path}: not valid JSON ({e})") from e


def _find(d: Any, keys: tuple[str, ...]) -> Any:
  """First value of any of `keys` in a nested dict (config.json layouts vary by section)."""
  if isinstance(d, dict):
    for k in keys:
      if k in d and d[k] not in (None, ""):
        return d[k]
    for v in d.values():
      found = _find(v, keys)
      if found is not None:
        return found
  return None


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


def train_command(run: Path, config: dict) -> str | None:
  """The `doi train` command that reproduces RUN: its named config plus every field that differs from it."""
  if isinstance(config.get("command"), str):
    return config["command"]
  if not isinstance(config.get("config"), dict):
    return None
  name = config.get("config_name") or "default"
  parts = ["doi train"]
  if config.get("data"):
    parts.append(f"--data {shlex.quote(str(config['data']))}")
  parts += [f"--config {shlex.quote(name)}", f"--out {shlex.quote(str(run))}"]
  try:
    from doi_jax.doi.config import NAMED
    base = configs.to_dict(NAMED[name]) if name in NAMED else {}
  except ImportError:
    base = {}
  for k, v in config["config"].items():
    if k in base and base[k] != v:
      vals = v if isinstance(v, list) else [v]
      parts.append(f"--{k.replace('_', '-')} " + " ".join(shlex.quote(str(x)) for x in vals))
  return " ".join(parts)


def sweep_of(ratios: dict[str, np.ndarray], config: dict) -> dict:
  """What the run's sweep entries vary: the KL bound ε (DOI), or a fixed σ(μ_z) (Supplementary D, `--fixed-sigma`).

  Returns {axis: "epsilon" | "fixed_sigma", values [E], labels [E] (short, for legends/tables), xlabel, epsilon [E]}.
  """
  eps = np.asarray(ratios["epsilon"], np.float64)
  fs = ratios.get("fixed_sigma")
  if fs is None:
    v = _find(config, ("fixed_sigma",))
    if isinstance(v, (list, tuple)) and len(v) == len(eps) and all(isinstance(x, (int, float)) for x in v):
      fs = np.asarray(v, np.float64)
    elif isinstance(v, (int, float)):
      fs = np.full(len(eps), float(v))
  variant = _find(config, ("variant",))
  if fs is not None and np.all(np.isfinite(fs)) and variant != "smodice-dagger":
    return {"axis": "fixed_sigma", "values": fs.tolist(), "epsilon": eps.tolist(), "xlabel": "fixed σ(μ_z)",
            "labels": [f"σ={x:g}" for x in fs]}
  if not np.all(np.isfinite(eps)):
    raise UserError(f"ratios.npz: epsilon has non-finite entries {eps.tolist()} and the run records no fixed σ")
  return {"axis": "epsilon", "values": eps.tolist(), "epsilon": eps.tolist(), "xlabel": "KL bound ε",
          "labels": [f"ε={x:g}" for x in eps]}


def resolve_seed_runs(run: Path, seeds: tuple[str, ...]) -> list[Path]:
  """The other training runs to aggregate with `run` (see EvalConfig.seeds)."""
  if not seeds:
    return []
  if len(seeds) == 1 and seeds[0].isdigit():
    n = int(seeds[0])
    if n < 1:
      raise UserError(f"--seeds {n}: need at least 1")
    out = []
    for k in range(1, n):
      cands = [Path(f"{run}-seed{k}"), Path(f"{run}_seed{k}"), run.parent / f"seed{k}"]
      hit = next((c for c in cands if c.is_dir()), None)
      if hit is None:
        raise UserError(f"--seeds {n}: no run folder for seed {k}; looked for " + ", ".join(map(str, cands)))
      out.append(hit)
    return out
  return [Path(s) for s in seeds]


def data_dir_of(cfg: EvalConfig, config: dict) -> Path | None:
  if cfg.data:
    d = Path(cfg.data)
    if not (d / "offline.hdf5").is_file():
      raise UserError(f"--data {cfg.data}: no offline.hdf5 in that folder")
    return d
  v = _find(config, ("data", "data_dir", "dataset"))
  if isinstance(v, str) and (Path(v) / "offline.hdf5").is_file():
    return Path(v)
  return None


def env_settings(offline, data_dir: Path | None) -> dict:
  """The env config overrides that reproduce the data's env: the collector's command and episode length (dataset
  attrs `command`, `episode_length`, or DATA/collect.json), any recorded `env_config` fields, domain randomisation
  on; without a record, the paper's fixed forward command (1, 0, 0) m/s."""
  rec: dict[str, Any] = {}
  if data_dir is not None and (data_dir / "collect.json").is_file():
    try:
      c = json.loads((data_dir / "collect.json").read_text())
      rec.update({k: c[k] for k in ("command", "episode_length") if k in c})
      if isinstance(c.get("env_config"), dict):
        rec.update(c["env_config"])
    except (OSError, json.JSONDecodeError):
      pass
  if offline is not None:
    attrs = offline.attrs
    for k in ("command", "episode_length", "env_config"):
      v = attrs.get(k)
      if isinstance(v, (str, bytes)):
        try:
          v = json.loads(v)
        except json.JSONDecodeError:
          continue
      if v is None:
        continue
      if k == "env_config" and isinstance(v, dict):
        rec.update(v)
      elif k != "env_config":
        rec[k] = v
  if "command" in rec and "fixed_command" not in rec:
    rec["fixed_command"] = rec.pop("command")
  try:
    from envs.solo12 import LocomotionConfig
    fields = {f.name for f in dataclasses.fields(LocomotionConfig)}
  except ImportError:
    fields = {"fixed_command", "episode_length", "randomize"}
  out: dict[str, Any] = {"randomize": True}
  for k, v in rec.items():
    if k in fields and k != "obstacle_height":
      out[k] = tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
  if out.get("fixed_command") is None:
    out["fixed_command"] = DEFAULT_COMMAND
  else:
    out["fixed_command"] = tuple(float(x) for x in out["fixed_command"])
  if "episode_length" in out:
    out["episode_length"] = int(out["episode_length"])
  return out


# ---------------------------------------------------------------------------------------------
# Offline metrics


PI_CEILING_K = 64  # neighbours of the k-NN Π ceiling in eval.json


def offline_metrics(ratios: dict[str, np.ndarray], offline=None, expert_data=None) -> dict:
  """η summaries per (ε, skill), the expert's, the pairwise ℓ1 per ε, and (when the data labels its behaviours in
  infos/skill) the share of each skill's ratio mass on each data behaviour. With `expert_data` (D_E's states) and
  infos/is_expert, also the Π ceiling of η_E's share on the expert rows (doi_jax/doi/diagnostics.py)."""
  eta, eps = ratios["eta"], ratios["epsilon"]
  out = {
      "epsilon": eps.tolist(),
      "num_rows": int(eta.shape[2]),
      "l1_pairwise": metrics.pairwise_l1_per_epsilon(eta).tolist(),
      "eta_per_skill": [[metrics.quantiles(eta[e, z]) for z in range(eta.shape[1])] for e in range(eta.shape[0])],
      "eta_expert": metrics.quantiles(ratios["eta_expert"]),
      "behaviour_share": None,
  }
  if offline is not None and offline.num_rows == eta.shape[2]:
    shares = []
    for key in ("skill", "checkpoint", "is_expert"):
      if key in offline.infos and offline.infos[key].ndim == 1:
        lab = np.asarray(offline.infos[key]).astype(np.int64)
        labels = np.unique(lab)
        if len(labels) > 64:  # not a categorical label
          continue
        share = np.stack([eta[:, :, lab == b].sum(axis=2) for b in labels], axis=-1) / eta.shape[2]
        expert = np.array([ratios["eta_expert"][lab == b].sum() for b in labels]) / eta.shape[2]
        rows = np.array([np.mean(lab == b) for b in labels])
        shares.append({"by": f"infos/{key}", "labels": labels.tolist(), "share": share.tolist(),
                       "expert_share": expert.tolist(), "row_share": rows.tolist()})
    out["behaviour_share"] = shares or None
    if expert_data is not None and "is_expert" in offline.infos and offline.infos["is_expert"].ndim == 1:
      from doi_jax.doi.diagnostics import expert_row_ceiling, projected
      is_exp = np.asarray(offline.infos["is_expert"]).astype(bool)
      p_off, p_ex = projected(offline, expert_data)
      out["expert_pi_ceiling"] = {
          "k": PI_CEILING_K, "expert_rows_eta_share": float(ratios["eta_expert"][is_exp].sum() / eta.shape[2]),
          "share": expert_row_ceiling(p_off, is_exp, p_ex, k=PI_CEILING_K)}
  return out


def data_expert_return(offline) -> dict | None:
  """Mean undiscounted return of the data's expert episodes (rows with infos/is_expert), with its CI."""
  if offline is None or offline.rewards is None or "is_expert" not in offline.infos:
    return None
  rets = metrics.episode_returns(offline.rewards, offline.init_mask)
  is_exp = np.asarray(offline.infos["is_expert"]).astype(bool)[offline.init_mask]
  if is_exp.shape[0] != rets.shape[0] or not is_exp.any():
    return None
  return metrics.mean_ci95(rets[is_exp])


# ---------------------------------------------------------------------------------------------
# Online: Monte Carlo in MJX


def make_rollout(env, act_fn: Callable, num_policies: int, episodes: int, num_steps: int, gamma: float):
  """One jitted `key -> summaries` that runs `num_policies × episodes` episodes of `num_steps` in one `lax.scan`.

  `act_fn(obs [P·B, D], key) -> actions [P·B, A]` acts for every env at once, rows grouped by policy (policy p owns
  rows p·B … p·B + B − 1); `key` is a fresh PRNG key each step (for sampled actions). The env has no auto-reset: an
  episode
  that is done is frozen (its state stops changing), and every statistic is masked by `alive` from then on.
  Returns per-episode arrays `[P, B, ...]`: return, length, vel_err, base_height, fell, success, psi `[P, B, F]`,
  and qpos `[P, T, nq]` of episode 0 of each policy (for the videos).
  """
  import jax
  import jax.numpy as jnp

  p_count, b_count = num_policies, episodes

  def rollout(key):
    keys = jax.random.split(key, p_count * b_count)
    k_act = jax.random.fold_in(key, 1)
    state = jax.vmap(env.reset)(keys)

    def step(state, k):
      action = act_fn(state.obs, k)
      nxt = jax.vmap(env.step)(state, action)
      finished = state.done > 0
      # Freeze finished episodes: the env keeps stepping a fallen robot (no auto-reset), which could go non-finite.
      nxt = jax.tree.map(lambda n, o: jnp.where(finished.reshape(finished.shape + (1,) * (n.ndim - 1)), o, n),
                         nxt, state)
      rec = {
          "phi": state.info["phi"],
          "done": nxt.done,
          "reward": nxt.reward,
          "fell": nxt.done * (1.0 - nxt.info["truncation"]),
          "vel_err": jnp.abs(nxt.info["projection"][:, 0] - nxt.info["command"][:, 0]),
          "base_height": nxt.info["base_height"],
          "success": nxt.info["obstacle_success"],
          "qpos": state.info["qpos"].reshape(p_count, b_count, -1)[:, 0],
      }
      return nxt, rec

    _, tr = jax.lax.scan(step, state, jax.random.split(k_act, num_steps))
    alive = metrics.alive_mask(tr["done"])  # [T, PB]
    out = {
        "return": jnp.sum(alive * tr["reward"], axis=0),
        "length": jnp.sum(alive, axis=0),
        "vel_err": metrics.masked_time_mean(tr["vel_err"], alive),
        "base_height": metrics.masked_time_mean(tr["base_height"], alive),
        "fell": (jnp.sum(alive * tr["fell"], axis=0) > 0).astype(jnp.float32),
        "success": jnp.max(alive * tr["success"], axis=0),
        "psi": metrics.successor_representation(tr["phi"], tr["done"], gamma),
    }
    out = {k: v.reshape((p_count, b_count) + v.shape[1:]) for k, v in out.items()}
    out["qpos"] = jnp.swapaxes(tr["qpos"], 0, 1)
    return out

  return jax.jit(rollout)


def policy_table(trained, episodes: int) -> tuple[Callable, int]:
  """`act_fn(obs [P·B, D]) -> actions [P·B, A]` for all DOI (ε, skill) policies (policy p = e·Z + z) and the SMODICE
  expert (p = E·Z), each acting on its own B = `episodes` rows. Deterministic actions (tanh of the mean).

  The DOI policies are evaluated as one batched network per ε (vmap over ε, skills as a [Z, B] one-hot grid), not per
  env: a per-env gather of the parameters would copy the network P·B times every step.
  """
  import jax
  import jax.numpy as jnp
  e_count, z_count, b = len(trained.epsilons), int(trained.num_skills), int(episodes)
  p_count = e_count * z_count + 1
  skills = jnp.broadcast_to(jnp.arange(z_count)[:, None], (z_count, b))

  def act(obs, key=None):
    del key  # deterministic
    o = obs.reshape((p_count, b) + obs.shape[1:])
    doi = o[:-1].reshape((e_count, z_count, b) + obs.shape[1:])
    a_doi = jax.vmap(lambda oe, e: trained.policy_apply(oe, e, skills))(doi, jnp.arange(e_count))
    a_exp = trained.expert_apply(o[-1])
    return jnp.concatenate([a_doi.reshape((-1,) + a_doi.shape[3:]), a_exp], axis=0)

  return act, p_count


def make_env(name: str, settings: dict, episode_length: int, obstacle_height: float | None = None):
  import envs
  kw = dict(settings)
  if episode_length:
    kw["episode_length"] = episode_length
  if obstacle_height is not None:
    kw["obstacle_height"] = float(obstacle_height)
  try:
    return envs.make(name, **kw)
  except UserError:
    raise
  except Exception as e:
    raise UserError(f"cannot make env {name!r} with {kw}: {type(e).__name__}: {e}") from e


def summarise_online(res: dict, e_count: int, z_count: int, data_expert: dict | None, bootstrap: int,
                     seed: int) -> dict:
  """Per-skill statistics with 95% CIs from the rollout's per-episode arrays (host side)."""
  res = {k: np.asarray(v) for k, v in res.items()}
  ex = e_count * z_count

  def stats_of(p: int) -> dict:
    return {"return": metrics.mean_ci95(res["return"][p]),
            "episode_length": metrics.mean_ci95(res["length"][p]),
            "vel_err": metrics.mean_ci95(res["vel_err"][p]),
            "base_height": metrics.mean_ci95(res["base_height"][p]),
            "fall_rate": metrics.rate_ci95(res["fell"][p])}

  expert = stats_of(ex)
  exp_ret = expert["return"]["mean"]
  data_ret = data_expert["mean"] if data_expert else None

  def pct(x: dict, ref: float | None) -> dict | None:
    if ref is None or not np.isfinite(ref) or abs(ref) < 1e-12:
      return None
    return {"mean": 100.0 * x["mean"] / ref, "ci95": sorted(100.0 * c / ref for c in x["ci95"]), "n": x["n"]}

  skills, sr_dist, h_std, ret_pct_mean = [], [], [], []
  for e in range(e_count):
    row = []
    for z in range(z_count):
      p = e * z_count + z
      s = stats_of(p)
      s["return_pct_expert"] = pct(s["return"], exp_ret)
      s["return_pct_data_expert"] = pct(s["return"], data_ret)
      s["psi"] = res["psi"][p].mean(axis=0).tolist()
      row.append(s)
    skills.append(row)
    ids = slice(e * z_count, (e + 1) * z_count)
    sr_dist.append(metrics.bootstrap_ci95(metrics.mean_pairwise_l2, res["psi"][ids], bootstrap, seed))
    h_std.append(metrics.bootstrap_ci95(lambda m: float(np.std(m)), res["base_height"][ids], bootstrap, seed))
    ret_pct_mean.append(float(np.mean([r["return_pct_expert"]["mean"] if r["return_pct_expert"] else np.nan
                                       for r in row])))
  expert["psi"] = res["psi"][ex].mean(axis=0).tolist()
  return {"episodes": int(res["return"].shape[1]), "expert": expert, "data_expert_return": data_expert,
          "skills": skills, "sr_distance": sr_dist, "base_height_std": h_std, "return_pct_expert_mean": ret_pct_mean}


def summarise_obstacle(res: dict, e_count: int, z_count: int, threshold: float) -> dict:
  succ = np.asarray(res["success"])
  ex = e_count * z_count
  skills = [[metrics.rate_ci95(succ[e * z_count + z]) for z in range(z_count)] for e in range(e_count)]
  robust = [[e, z] for e in range(e_count) for z in range(z_count) if skills[e][z]["mean"] >= threshold]
  return {"expert": metrics.rate_ci95(succ[ex]), "skills": skills, "robust": robust,
          "episodes": int(succ.shape[1])}


# ---------------------------------------------------------------------------------------------
# One run


@dataclasses.dataclass
class RunResult:
  """Everything measured on one training run (JSON-ready `summary`, plus arrays for figures and videos)."""
  path: Path
  summary: dict
  ratios: dict[str, np.ndarray]
  log: list[dict]
  qpos: np.ndarray | None = None            # [P, T, nq] of the locomotion rollout
  obstacle_qpos: dict[float, np.ndarray] = dataclasses.field(default_factory=dict)
  obstacle_scene: dict[float, dict] = dataclasses.field(default_factory=dict)  # box geometry, for rendering


def _log(msg: str) -> None:
  print(f"[doi eval] {msg}", flush=True)


def evaluate_run(run: Path, cfg: EvalConfig, data_dir: Path | None) -> RunResult:
  """Offline metrics, and (when the data names a simulator) the MJX Monte Carlo and obstacle test, of one run."""
  run = _check_run_dir(run)
  ratios = load_ratios(run)
  config = read_config(run)
  log = read_training_log(run)
  e_count, z_count = ratios["eta"].shape[:2]

  offline = expert_states = None
  if data_dir is not None:
    from doi_jax.dataset import load_offline
    offline = load_offline(data_dir / "offline.hdf5")
    if offline.num_rows != ratios["eta"].shape[2]:
      raise UserError(f"{run / 'ratios.npz'} has {ratios['eta'].shape[2]} rows but {offline.path} has "
                      f"{offline.num_rows}: --data is not the dataset this run was trained on")
    if "is_expert" in offline.infos and (data_dir / "expert.hdf5").exists():  # for the Π ceiling
      from doi_jax.dataset import load_expert
      expert_states = load_expert(data_dir / "expert.hdf5", offline)

  sweep = sweep_of(ratios, config)
  _log(f"{run}: offline metrics over {ratios['eta'].shape[2]} transitions, {', '.join(sweep['labels'])}, "
       f"{z_count} skills")
  summary: dict[str, Any] = {
      "run": str(run), "data": None if data_dir is None else str(data_dir), "epsilon": sweep["epsilon"],
      "sweep": sweep, "num_skills": int(z_count), "train_command": train_command(run, config),
      "offline": offline_metrics(ratios, offline, expert_states), "online": None, "obstacle": None, "notes": [],
  }
  if data_dir is None:
    summary["notes"].append("no dataset folder (neither --data nor a readable RUN/config.json `data`): no data "
                            "expert return and no per-behaviour η shares")

  env_name = _find(config.get("dataset", {}), ("env",)) or (offline.env_name if offline is not None else None)
  summary["env"] = env_name
  result = RunResult(path=run, summary=summary, ratios=ratios, log=log)
  if env_name not in SIMULATED_ENVS:
    # The policies are only needed to act in a simulator: an offline-only evaluation does not load them.
    summary["notes"].append(
        f"dataset env {env_name!r} has no simulator in this project (known: {', '.join(SIMULATED_ENVS)}): offline "
        "metrics and figures only, no Monte Carlo, obstacle test or videos")
    return result

  from doi_jax.train import load_run
  trained = load_run(run)
  if len(trained.epsilons) != e_count or int(trained.num_skills) != z_count:
    raise UserError(f"{run}: checkpoint has {len(trained.epsilons)} sweep entries × {trained.num_skills} skills but "
                    f"ratios.npz has {e_count} × {z_count}")

  import jax
  settings = env_settings(offline, data_dir)
  env = make_env(DEFAULT_ENV if env_name == "solo12_obstacle" else env_name, settings, cfg.episode_length)
  if env.observation_size != trained.obs_dim or env.action_size != trained.act_dim:
    raise UserError(f"{run}: policies take {trained.obs_dim} observations / give {trained.act_dim} actions but env "
                    f"{env_name} has {env.observation_size} / {env.action_size}")
  num_steps = int(cfg.episode_length or getattr(getattr(env, "config", None), "episode_length", 250))
  summary["env_settings"] = dict(settings)
  summary["episode_length"] = num_steps
  summary["gamma"] = cfg.gamma

  t0 = time.time()
  act, p_count = policy_table(trained, cfg.episodes)
  roll = make_rollout(env, act, p_count, cfg.episodes, num_steps, cfg.gamma)
  res = jax.device_get(roll(jax.random.PRNGKey(cfg.seed)))
  _log(f"{run}: {p_count} policies × {cfg.episodes} episodes × {num_steps} steps in {time.time() - t0:.1f} s "
       f"(compile included)")
  summary["online"] = summarise_online(res, e_count, z_count, data_expert_return(offline), cfg.bootstrap, cfg.seed)
  result.qpos = np.asarray(res["qpos"])

  if not cfg.no_obstacle and cfg.obstacle_heights:
    obs_eps = cfg.obstacle_episodes or cfg.episodes
    summary["obstacle"] = {"heights": [float(h) for h in cfg.obstacle_heights], "threshold": cfg.robust_threshold,
                           "results": {}}
    for h in cfg.obstacle_heights:
      t0 = time.time()
      env_o = make_env("solo12_obstacle", settings, cfg.episode_length, obstacle_height=h)
      act_o, _ = policy_table(trained, obs_eps)
      roll_o = make_rollout(env_o, act_o, p_count, obs_eps, num_steps, cfg.gamma)
      res_o = jax.device_get(roll_o(jax.random.PRNGKey(cfg.seed + 1)))
      summary["obstacle"]["results"][f"{h:g}"] = summarise_obstacle(res_o, e_count, z_count, cfg.robust_threshold)
      result.obstacle_qpos[float(h)] = np.asarray(res_o["qpos"])
      ocfg = getattr(env_o, "config", None)
      result.obstacle_scene[float(h)] = {k: getattr(ocfg, k) for k in ("obstacle_height", "obstacle_width",
                                                                       "obstacle_distance", "obstacle_depth")
                                         if hasattr(ocfg, k)} or {"obstacle_height": float(h)}
      _log(f"{run}: obstacle {h:g} m, {obs_eps} episodes per policy, in {time.time() - t0:.1f} s")
  return result


# ---------------------------------------------------------------------------------------------
# Seeds, figures, videos, report


SEED_KEYS = ("l1_pairwise", "sr_distance", "return_pct_expert_mean", "base_height_std")


def per_entry_curves(r: RunResult) -> dict[str, np.ndarray]:
  """The four per-sweep-entry curves of one run (Figs. 2b, 3a, 3b) as arrays [E] (absent ones omitted)."""
  s = r.summary
  out = {"l1_pairwise": np.asarray(s["offline"]["l1_pairwise"])}
  if s["online"]:
    on = s["online"]
    out["sr_distance"] = np.asarray([x["value"] for x in on["sr_distance"]])
    out["return_pct_expert_mean"] = np.asarray(on["return_pct_expert_mean"])
    out["base_height_std"] = np.asarray([x["value"] for x in on["base_height_std"]])
  return out


def aggregate(results: list[RunResult]) -> dict:
  """Mean and std across training runs (seeds) of the per-entry curves; the runs must share the sweep."""
  v0 = results[0].summary["sweep"]
  for r in results[1:]:
    v = r.summary["sweep"]
    if v["axis"] != v0["axis"] or not np.allclose(v["values"], v0["values"]):
      raise UserError(f"seed run {r.path} sweeps {v['axis']} = {v['values']} but {results[0].path} sweeps "
                      f"{v0['axis']} = {v0['values']}: seeds must share the sweep")
    if r.summary["num_skills"] != results[0].summary["num_skills"]:
      raise UserError(f"seed run {r.path} has {r.summary['num_skills']} skills, {results[0].path} "
                      f"{results[0].summary['num_skills']}")
  curves = [per_entry_curves(r) for r in results]
  out: dict[str, Any] = {"runs": [str(r.path) for r in results], "axis": v0["axis"], "values": v0["values"]}
  for k in SEED_KEYS:
    if all(k in c for c in curves):
      out[k] = metrics.aggregate_seeds([c[k] for c in curves])
  return out


def _series(agg: dict, key: str, single: list[dict] | None) -> dict:
  """Mean ± std across seeds when there are several, else the run's own 95% CI (if any)."""
  a = agg[key]
  m = np.asarray(a["mean"])
  if a["n"] > 1:
    sd = np.asarray(a["std"])
    return {"mean": m, "lo": m - sd, "hi": m + sd}
  if single is not None:
    return {"mean": m, "lo": np.asarray([x["ci95"][0] for x in single]),
            "hi": np.asarray([x["ci95"][1] for x in single])}
  return {"mean": m}


def _return_pct(on: dict) -> np.ndarray:
  return np.asarray([[s["return_pct_expert"]["mean"] if s["return_pct_expert"] else np.nan for s in row]
                     for row in on["skills"]])


def make_figures(res: RunResult, agg: dict, fig_dir: Path, prefix: str = "") -> dict[str, str]:
  """Writes one run's figures; returns figure key → file name (relative to fig_dir).

  An ε sweep gives Figs. 2a, 2b, 3a, 3b, 4a, 4b (+ obstacle table); a fixed-σ sweep (Supplementary D) gives the
  same quantities against σ as Figs. S1 (diversity) and S2 (return, base-height std), plus 2a and φ over training.
  `prefix` is prepended to file names (a companion fixed-σ run's figures sit beside the main run's).
  """
  from doi_jax import figures
  sw = res.summary["sweep"]
  x, labels, fixed = np.asarray(sw["values"]), sw["labels"], sw["axis"] == "fixed_sigma"
  eps = np.asarray(sw["epsilon"], np.float64)
  e_count = len(x)
  n_seeds = agg["l1_pairwise"]["n"]
  seeds_note = f", mean ± std over {n_seeds} seeds" if n_seeds > 1 else ""
  on = res.summary["online"]
  made: dict[str, str] = {}

  def fname(key: str, stem: str) -> Path:
    made[key] = f"{prefix}{stem}.png"
    return fig_dir / made[key]

  def panel_title(i: int) -> str:
    if fixed:
      return f"fixed σ(μ_z) = {x[i]:g}"
    return figures.eps_label(x[i])

  lo_i, hi_i = int(np.argmin(x)), int(np.argmax(x))
  panels = {panel_title(lo_i): res.ratios["eta"][lo_i]}
  if hi_i != lo_i:
    panels[panel_title(hi_i)] = res.ratios["eta"][hi_i]
  figures.eta_distributions(fname("fig2a", "fig2a_eta_distributions"), panels, res.ratios["eta_expert"])

  l1 = {"offline, ratios η_z" + seeds_note: _series(agg, "l1_pairwise", None)}
  l1_y, l1_t = "mean over skill pairs of E_{D_O}|η_zi − η_zj|", "Offline diversity: ℓ1 distance between skills' ratios"
  sr_y = "mean over skill pairs of ‖ψ_zi − ψ_zj‖₂"
  sr_t = "Online diversity: distance between successor representations ψ_z (MJX)"
  if not fixed:
    figures.versus_epsilon(fname("fig2b", "fig2b_l1_distance"), x, l1, l1_y, l1_t, xlabel=sw["xlabel"])
    if on is not None:
      figures.versus_epsilon(fname("fig3a", "fig3a_sr_distance"), x,
                             {"DOI" + (seeds_note or ", 95% bootstrap CI"):
                              _series(agg, "sr_distance", on["sr_distance"])}, sr_y, sr_t, xlabel=sw["xlabel"])
  else:
    pan = [(l1_y, l1_t, l1)]
    if on is not None:
      pan.append((sr_y, "Online diversity: SR distance (MJX)",
                  {"fixed σ" + (seeds_note or ", 95% bootstrap CI"): _series(agg, "sr_distance", on["sr_distance"])}))
    figures.panels(fname("figS1", "figS1_fixed_sigma_diversity"), x, pan, sw["xlabel"],
                   "Supplementary D: diversity with a fixed multiplier σ(μ_z)")
  if on is not None:
    spread = (np.asarray(agg["return_pct_expert_mean"]["std"]) if agg["return_pct_expert_mean"]["n"] > 1 else None)
    key, stem = ("figS2", "figS2_fixed_sigma_return") if fixed else ("fig3b", "fig3b_return_and_height_std")
    figures.return_and_height_std(fname(key, stem), x, _return_pct(on),
                                  _series(agg, "base_height_std", on["base_height_std"]), spread, xlabel=sw["xlabel"],
                                  title_suffix=" (fixed σ)" if fixed else "")

  if res.log:
    steps = np.asarray([r["outer_step"] for r in res.log])
    sig, phi = _float_array([r["sigma_mu"] for r in res.log]), _float_array([r["phi_kl"] for r in res.log])
    titles = [panel_title(i) for i in range(e_count)]
    if not fixed and sig.ndim == 3 and sig.shape[1] == e_count:
      figures.over_training(fname("fig4a", "fig4a_sigma_mu"), steps, sig, titles, "σ(μ_z) (weight on imitation)",
                            "Lagrange multipliers σ(μ_z) over training", hline=1.0)
    if phi.ndim == 3 and phi.shape[1] == e_count:
      if np.all(np.isfinite(eps)):
        figures.over_training(fname("fig4b", "fig4b_phi_minus_eps"), steps, phi - eps[None, :, None], titles,
                              "φ_z − ε (KL to expert minus bound)",
                              "Constraint slack φ_z − ε over training (> 0: violated)", hline=0.0)
      else:
        figures.over_training(fname("fig4b", "fig4b_phi"), steps, phi, titles, "φ_z (KL to expert)",
                              "KL estimate φ_z = E[η_z log(η_z/η_E)] over training")

  if res.summary["obstacle"]:
    header, rows = obstacle_rows(res.summary)
    figures.table(fname("obstacle", "obstacle_table"), header, rows,
                  "Obstacle: success rate (episodes passing the box), 95% Wilson CI")
  return made


def _float_array(x) -> np.ndarray:
  """Nested lists from metrics.jsonl (None = NaN there) → float array."""
  try:
    return np.asarray(x, np.float64)
  except TypeError:
    return np.asarray(np.vectorize(lambda v: np.nan if v is None else v, otypes=[np.float64])(
        np.asarray(x, dtype=object)), np.float64)


def obstacle_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
  obst = summary["obstacle"]
  hs = list(obst["results"])
  header = ["policy"] + [f"box {h} m" for h in hs]
  fmt = lambda r: f"{100 * r['mean']:.0f}% [{100 * r['ci95'][0]:.0f}, {100 * r['ci95'][1]:.0f}]"
  rows = [["SMODICE expert"] + [fmt(obst["results"][h]["expert"]) for h in hs]]
  for e, lab in enumerate(summary["sweep"]["labels"]):
    for z in range(summary["num_skills"]):
      rows.append([f"{lab} skill {z}"] + [fmt(obst["results"][h]["skills"][e][z]) for h in hs])
  return header, rows


def video_entry_indices(spec: str, values: np.ndarray) -> list[int]:
  """Sweep entries that get per-skill videos (see EvalConfig.video_epsilons)."""
  if spec == "max":
    return [int(np.argmax(values))]
  if spec == "all":
    return list(range(len(values)))
  try:
    want = [float(v) for v in spec.split(",") if v.strip()]
  except ValueError as e:
    raise UserError(f"--video-epsilons {spec!r}: expected max, all or comma-separated numbers") from e
  out = []
  for w in want:
    hit = np.flatnonzero(np.isclose(values, w))
    if not hit.size:
      raise UserError(f"--video-epsilons: {w:g} is not in this run's sweep {np.asarray(values).tolist()}")
    out.append(int(hit[0]))
  return out


def _file_label(label: str) -> str:
  return label.replace("ε=", "eps").replace("σ=", "sigma")


def make_videos(res: RunResult, cfg: EvalConfig, vid_dir: Path) -> list[str]:
  """Per-skill clips for the chosen sweep entries, the SMODICE expert, a strip tiling expert + skills, and an
  obstacle strip per box height (most diverse entry). Frames are the rollout's episode 0 of each policy."""
  from doi_jax import video
  sw = res.summary["sweep"]
  values, labels = np.asarray(sw["values"]), sw["labels"]
  z_count = res.summary["num_skills"]
  ex = len(values) * z_count
  steps = min(cfg.video_steps, res.qpos.shape[1])
  ext = cfg.video_format
  made = []

  def clips_for(qpos, ids, names, scene=None):
    raw = video.render_clips(qpos[ids, :steps], cfg.render_height, cfg.render_width, **(scene or {}))
    return [video.label(c, n) for c, n in zip(raw, names)]

  def write(name, frames):
    video.write_video(vid_dir / name, frames)
    made.append(name)

  exp_clip = clips_for(res.qpos, [ex], ["SMODICE expert"])[0]
  write(f"expert.{ext}", exp_clip)
  for e in video_entry_indices(cfg.video_epsilons, values):
    ids = [e * z_count + z for z in range(z_count)]
    clips = clips_for(res.qpos, ids, [f"{labels[e]} skill {z}" for z in range(z_count)])
    for z, c in enumerate(clips):
      write(f"{_file_label(labels[e])}_skill{z}.{ext}", c)
    write(f"{_file_label(labels[e])}_all_skills.{ext}", video.tile([exp_clip] + clips))
  e_max = int(np.argmax(values))
  for h, qpos in res.obstacle_qpos.items():
    ids = [ex] + [e_max * z_count + z for z in range(z_count)]
    names = ["SMODICE expert"] + [f"{labels[e_max]} skill {z}" for z in range(z_count)]
    write(f"obstacle{h:g}_all_skills.{ext}", video.tile(clips_for(qpos, ids, names, res.obstacle_scene.get(h))))
  return made


def _ci(x: dict | None, scale: float = 1.0, digits: int = 2) -> str:
  if not x:
    return "–"
  m = x.get("mean", x.get("value"))
  lo, hi = x["ci95"]
  return f"{scale * m:.{digits}f} [{scale * lo:.{digits}f}, {scale * hi:.{digits}f}]"


def _fig(figs: dict[str, str], key: str, caption: str) -> list[str]:
  return ["", f"![{caption}](figures/{figs[key]})", "", f"*{caption}*"] if key in figs else []


def report_sections(s: dict, agg: dict, figs: dict[str, str]) -> list[str]:
  """Markdown tables and figures of one evaluated run (offline, online, obstacle, training dynamics)."""
  sw = s["sweep"]
  labels, z_count = sw["labels"], s["num_skills"]
  L = ["", "### Offline diversity (ratios η_z over D_O)", "",
       "| entry | mean pairwise E\\|η_zi − η_zj\\| | " + " | ".join(f"median η, skill {z}" for z in range(z_count))
       + " |", "|---|---|" + "---|" * z_count]
  l1 = agg["l1_pairwise"]
  for e, lab in enumerate(labels):
    l1s = f"{l1['mean'][e]:.3f}" + (f" ± {l1['std'][e]:.3f}" if l1["n"] > 1 else "")
    L.append(f"| {lab} | {l1s} | " + " | ".join(f"{q['q50']:.3g}" for q in s["offline"]["eta_per_skill"][e]) + " |")
  q = s["offline"]["eta_expert"]
  L.append(f"\nExpert ratios η_E: median {q['q50']:.3g}, 5–95% [{q['q05']:.3g}, {q['q95']:.3g}], max {q['max']:.3g}.")
  for bs in s["offline"].get("behaviour_share") or []:
    key = bs["by"].split("/")[1]
    L += ["", f"Share of each skill's ratio mass on the data's rows by {bs['by']} (each row sums to 1; which part "
          "of D_O the skill imitates):", "",
          "| entry | skill | " + " | ".join(f"data {key} {b}" for b in bs["labels"]) + " |",
          "|---|---|" + "---|" * len(bs["labels"])]
    if "expert_share" in bs:
      L.append("| share of rows | — | " + " | ".join(f"{v:.4f}" for v in bs["row_share"]) + " |")
      L.append("| η_E (SMODICE) | — | " + " | ".join(f"{v:.2f}" for v in bs["expert_share"]) + " |")
    for e, lab in enumerate(labels):
      for z in range(z_count):
        L.append(f"| {lab} | {z} | " + " | ".join(f"{v:.2f}" for v in bs["share"][e][z]) + " |")
    c = s["offline"].get("expert_pi_ceiling")
    if key == "is_expert" and c:
      L.append(f"\nη_E puts {c['expert_rows_eta_share']:.1%} of its mass on the expert rows; a perfect state "
               f"classifier on Π(s) would put {c['share']:.1%} there (η_E = d_E(Π)/d_O(Π), no dynamics; k-NN "
               f"estimate, k = {c['k']}). A low ceiling means the data's other behaviours share the expert's projected "
               "states, so no reward on Π(s) can single the expert rows out; η_E far below it means the classifier "
               "is the limit.")
  L += _fig(figs, "fig2a", "Fig. 2a — distribution of η_z over D_O per skill (smallest vs largest sweep entry)")
  L += _fig(figs, "fig2b", "Fig. 2b — mean pairwise ℓ1 distance of the skills' ratios vs ε")
  L += _fig(figs, "figS1", "Fig. S1 — diversity (ℓ1 of η, SR distance) vs fixed σ(μ_z)")

  on = s["online"]
  if on:
    ex = on["expert"]
    L += ["", "### Online (Monte Carlo in MJX; 95% CIs in brackets)", "",
          f"SMODICE expert π_E: return {_ci(ex['return'])}, |vx − command| {_ci(ex['vel_err'], digits=3)} m/s, base "
          f"height {_ci(ex['base_height'], digits=3)} m, fall rate {_ci(ex['fall_rate'], 100, 0)} % "
          f"({ex['return']['n']} episodes)."]
    if on["data_expert_return"]:
      d = on["data_expert_return"]
      L.append(f"\nData expert (episodes of D_O with infos/is_expert): return {_ci(d)} ({d['n']} episodes).")
    L += ["", "| entry | skill | return | % SMODICE expert | % data expert | \\|vx − cmd\\| (m/s) | base height (m) | "
          "fall rate (%) |", "|---|---|---|---|---|---|---|---|"]
    for e, lab in enumerate(labels):
      for z, r in enumerate(on["skills"][e]):
        L.append(f"| {lab} | {z} | {_ci(r['return'])} | {_ci(r['return_pct_expert'], digits=0)} | "
                 f"{_ci(r['return_pct_data_expert'], digits=0)} | {_ci(r['vel_err'], digits=3)} | "
                 f"{_ci(r['base_height'], digits=3)} | {_ci(r['fall_rate'], 100, 0)} |")
    L += ["", "| entry | mean pairwise ‖ψ_zi − ψ_zj‖₂ | std over skills of mean base height (m) | "
          "mean over skills of return % expert |", "|---|---|---|---|"]
    for e, lab in enumerate(labels):
      L.append(f"| {lab} | {_ci(on['sr_distance'][e], digits=3)} | {_ci(on['base_height_std'][e], digits=4)} | "
               f"{on['return_pct_expert_mean'][e]:.0f} |")
    if agg["l1_pairwise"]["n"] > 1 and "sr_distance" in agg:
      L += ["", f"Across {agg['l1_pairwise']['n']} seeds (mean ± std):", "",
            "| entry | ℓ1 of η | SR distance | return % expert | base-height std (m) |", "|---|---|---|---|---|"]
      for e, lab in enumerate(labels):
        c = [f"{agg[k]['mean'][e]:.3g} ± {agg[k]['std'][e]:.2g}" for k in SEED_KEYS]
        L.append(f"| {lab} | " + " | ".join(c) + " |")
    L += _fig(figs, "fig3a", "Fig. 3a — mean pairwise distance of successor representations ψ_z vs ε")
    L += _fig(figs, "fig3b", "Fig. 3b — return as % of the SMODICE expert, and std over skills of mean base height")
    L += _fig(figs, "figS2", "Fig. S2 — return % and base-height std vs fixed σ(μ_z)")

  if s["obstacle"]:
    header, rows = obstacle_rows(s)
    L += ["", "### Obstacle (success rate, 95% Wilson CI)", "", "| " + " | ".join(header) + " |",
          "|" + "---|" * len(header)]
    L += ["| " + " | ".join(r) + " |" for r in rows]
    for h, r in s["obstacle"]["results"].items():
      rb = ", ".join(f"{labels[e]} skill {z}" for e, z in r["robust"]) or "none"
      L.append(f"\nRobust at {h} m (success ≥ {100 * s['obstacle']['threshold']:.0f}%): {rb}. SMODICE expert: "
               f"{100 * r['expert']['mean']:.0f}%.")
    L += _fig(figs, "obstacle", "Obstacle success table")

  L += ["", "### Training dynamics"]
  if "fig4a" in figs or "fig4b" in figs:
    L += _fig(figs, "fig4a", "Fig. 4a — σ(μ_z) over training, per ε (ε = 0 should pin σ → 1)")
    L += _fig(figs, "fig4b", "Fig. 4b — φ_z − ε over training (ε ∈ {1, 2}: φ_z should hover near ε)")
  else:
    L += ["", "metrics.jsonl has no σ(μ)/φ records: no Fig. 4."]
  return L


def write_report(path: Path, main: RunResult, agg: dict, figs: dict[str, str], videos: list[str], argv: list[str],
                 fs: tuple[RunResult, dict, dict[str, str]] | None = None) -> None:
  """RUN/report.md: setup, the commands, every table and figure, the videos."""
  s = main.summary
  sw = s["sweep"]
  L = [f"# Evaluation of `{s['run']}`", ""]
  L.append(f"- sweep: {', '.join(sw['labels'])}; {s['num_skills']} skills; {s['offline']['num_rows']} offline "
           f"transitions; dataset env `{s.get('env')}`" + (f"; data `{s['data']}`" if s.get("data") else ""))
  if s["online"]:
    L.append(f"- Monte Carlo in MJX: {s['online']['episodes']} episodes × {s['episode_length']} steps per policy "
             f"(every sweep entry × skill, and the SMODICE expert), γ = {s['gamma']} for ψ_z, env settings "
             f"`{json.dumps(s['env_settings'])}`")
  for n in s["notes"]:
    L.append(("- **No simulation**: " if "simulator" in n else "- note: ") + n)
  if agg["l1_pairwise"]["n"] > 1:
    L.append(f"- seeds aggregated (mean ± std): {', '.join(f'`{r}`' for r in agg['runs'])}")
  L += ["", "## Commands", "", "```"]
  for r in [main] + ([fs[0]] if fs else []):
    tc = r.summary.get("train_command")
    if tc:
      L.append(tc if isinstance(tc, str) else "doi train " + " ".join(shlex.quote(str(a)) for a in tc))
  L.append("doi eval " + " ".join(shlex.quote(a) for a in argv))
  L += ["```", "", "## Results"]
  L += report_sections(s, agg, figs)
  if fs:
    L += ["", f"## Fixed σ(μ_z) companion run `{fs[0].summary['run']}` (Supplementary D)"]
    L += report_sections(fs[0].summary, fs[1], fs[2])
  if videos:
    L += ["", "## Videos", "", "Episode 0 of each policy in the Monte Carlo rollout (50 fps); `*_all_skills` tiles the "
          "SMODICE expert and every skill side by side.", ""] + [f"- [{v}](videos/{v})" for v in videos]
  L += ["", "All numbers: [eval.json](eval.json)", ""]
  with atomic_path(path, suffix=".md") as tmp:
    tmp.write_text("\n".join(L))


def _json_clean(x: Any) -> Any:
  """NaN/inf → None, so eval.json is strict JSON."""
  if isinstance(x, float):
    return x if np.isfinite(x) else None
  if isinstance(x, dict):
    return {k: _json_clean(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [_json_clean(v) for v in x]
  if isinstance(x, np.ndarray):
    return _json_clean(x.tolist())
  if isinstance(x, np.generic):
    return _json_clean(x.item())
  return x


def _set_gl_backend(video: bool = True) -> None:
  """Chooses MUJOCO_GL before anything imports mujoco (it reads the variable once, at import).

  A backend whose library is missing makes `import mujoco` itself fail, not just rendering, so each candidate is
  tried in a separate Python first (`video.choose_gl_backend`): egl first with a GPU, osmesa (software) first
  without; if neither renders, MUJOCO_GL=disabled and the numbers are still computed (no videos; the notes say what
  to install). A MUJOCO_GL set by the user is kept when it works here. `video=False` (--no-video) needs no GL at
  all: rendering is switched off without trying anything."""
  if "mujoco" in sys.modules:  # too late to choose: this process has its backend already
    return
  from doi_jax import video as _video
  if not video:
    os.environ["MUJOCO_GL"] = "disabled"
    return
  asked = os.environ.get("MUJOCO_GL", "").strip()
  if asked and asked.lower() in _video.GL_OFF:
    return
  if asked:
    err = _video.gl_error(asked)
    if err is None:
      return
    _log(f"MUJOCO_GL={asked} does not render here ({err}); MUJOCO_GL=disabled, no videos")
    os.environ["MUJOCO_GL"] = "disabled"
    return
  try:
    import jax
    gpu = jax.default_backend() == "gpu"
  except Exception:
    gpu = False
  backend = _video.choose_gl_backend(("egl", "osmesa") if gpu else ("osmesa", "egl"))
  os.environ["MUJOCO_GL"] = backend
  if backend in _video.GL_BACKENDS:
    os.environ["PYOPENGL_PLATFORM"] = backend  # mujoco refuses a PYOPENGL_PLATFORM that differs from MUJOCO_GL
  else:
    _log(f"{_video.GL_HINT}; MUJOCO_GL=disabled, no videos")


def _evaluate_group(run: Path, seeds: list[Path], cfg: EvalConfig, data_dir: Path | None
                    ) -> tuple[RunResult, list[RunResult], dict]:
  main = evaluate_run(run, cfg, data_dir)
  results = [main]
  for s in seeds:
    s_data = data_dir if cfg.data else (data_dir_of(cfg, read_config(s)) or data_dir)
    results.append(evaluate_run(s, dataclasses.replace(cfg, no_video=True), s_data))
  return main, results, aggregate(results)


def main(argv: list[str] | None = None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  try:
    cfg = parse(argv)
  except SystemExit as e:  # --help, or tyro's own usage message
    return int(e.code or 0)
  run = _check_run_dir(cfg.run)
  out_dir = Path(cfg.out) if cfg.out else run
  _set_gl_backend()
  data_dir = data_dir_of(cfg, read_config(run))
  seed_runs = resolve_seed_runs(run, cfg.seeds)
  for s in seed_runs:
    _check_run_dir(s)
  fs_run = None
  if cfg.fixed_sigma_run:
    fs_run = _check_run_dir(cfg.fixed_sigma_run)
    if sweep_of(load_ratios(fs_run), read_config(fs_run))["axis"] != "fixed_sigma":
      raise UserError(f"--fixed-sigma-run {fs_run}: that run sweeps ε, not a fixed σ(μ_z) (train it with "
                      "--fixed-sigma ...)")

  main_res, results, agg = _evaluate_group(run, seed_runs, cfg, data_dir)
  fig_dir = out_dir / "figures"
  figs = make_figures(main_res, agg, fig_dir)
  fs = None
  if fs_run is not None:
    fs_data = data_dir if cfg.data else (data_dir_of(cfg, read_config(fs_run)) or data_dir)
    fs_res, _, fs_agg = _evaluate_group(fs_run, [], dataclasses.replace(cfg, no_video=True), fs_data)
    fs = (fs_res, fs_agg, make_figures(fs_res, fs_agg, fig_dir, prefix="fixed_sigma_"))

  videos: list[str] = []
  if not cfg.no_video and main_res.qpos is not None:
    t0 = time.time()
    try:
      videos = make_videos(main_res, cfg, out_dir / "videos")
      _log(f"{len(videos)} videos in {time.time() - t0:.1f} s")
    except Exception as e:  # a missing GL backend must not cost the numbers: report it and write the rest
      hint = ("" if any(k in str(e) for k in ("OpenGL", "imageio-ffmpeg"))  # those errors say what to install
              else "for videos install libosmesa6 or use MUJOCO_GL=egl on a GPU; ")
      msg = (f"videos failed ({type(e).__name__}: {e}); MUJOCO_GL={os.environ.get('MUJOCO_GL')} — {hint}"
             "--no-video skips them")
      _log(msg)
      main_res.summary["notes"].append(msg)

  report = {
      **main_res.summary,
      "seeds": {"runs": [r.summary for r in results[1:]], "aggregate": agg},
      "fixed_sigma_run": None if fs is None else {**fs[0].summary, "figures": fs[2]},
      "figures": figs, "videos": videos,
      "eval_config": configs.to_dict(cfg), "command": "doi eval " + " ".join(shlex.quote(a) for a in argv),
  }
  write_json(out_dir / "eval.json", _json_clean(report))
  write_report(out_dir / "report.md", main_res, agg, figs, videos, argv, fs)
  n_figs = len(figs) + (len(fs[2]) if fs else 0)
  _log(f"wrote {out_dir / 'eval.json'}, {n_figs} figures, {len(videos)} videos, {out_dir / 'report.md'}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
