"""`evaluate_run`: everything `doi eval` measures on one training run — the offline η metrics and, when its data
names a simulator (any env of the registry, `envs.names()`), the MJX Monte Carlo and, for Solo12, the obstacle
test — as a `RunResult`. What the Monte Carlo reports per env beyond the return (behaviour statistic, φ of ψ) is in
`evaluation.behaviour`; the normalised score needs the data's reference returns (`inputs.reference_returns`)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from doi_jax.errors import UserError
from doi_jax.evaluation import behaviour as B
from doi_jax.evaluation.inputs import (LOCOMOTION_ENV, OBSTACLE_ENV, check_fingerprint, check_run_dir, env_settings,
                                       load_ratios, log, read_config, read_precompute, read_training_log,
                                       reference_returns, simulated_envs, sweep_of, train_command)
from doi_jax.evaluation.rollouts import make_env, make_rollout, policy_table
from doi_jax.evaluation.summaries import data_expert_return, offline_metrics, summarise_obstacle, summarise_online

if TYPE_CHECKING:
  from doi_jax.evaluation.command import EvalConfig


@dataclasses.dataclass
class RunResult:
  """Everything measured on one training run (JSON-ready `summary`, plus arrays for figures and videos)."""
  path: Path
  summary: dict
  ratios: dict[str, np.ndarray]
  log: list[dict]
  qpos: np.ndarray | None = None            # [P, T, nq] of the locomotion rollout
  obstacle_qpos: dict[float, np.ndarray] = dataclasses.field(default_factory=dict)  # by box width
  obstacle_scene: dict[float, dict] = dataclasses.field(default_factory=dict)  # box geometry, for rendering
  video_fps: float = 50.0                   # 1 / the env's control step (Solo12: 50 Hz)


def evaluate_run(run: Path, cfg: EvalConfig, data_dir: Path | None) -> RunResult:
  """Offline metrics, and (when the data names a simulator) the MJX Monte Carlo and obstacle test, of one run."""
  run = check_run_dir(run)
  ratios = load_ratios(run)
  config = read_config(run)
  training_log = read_training_log(run)
  e_count, z_count = ratios["eta"].shape[:2]

  offline = expert_states = None
  if data_dir is not None:
    from doi_jax.dataset import load_offline
    offline = load_offline(data_dir / "offline.hdf5")
    if offline.num_rows != ratios["eta"].shape[2]:
      raise UserError(f"{run / 'ratios.npz'} has {ratios['eta'].shape[2]} rows but {offline.path} has "
                      f"{offline.num_rows}: --data is not the dataset this run was trained on")
    check_fingerprint(offline, config, str(offline.path),
                      ": it has as many rows, but other contents; pass --data with the run's data folder")
    if "is_expert" in offline.infos and (data_dir / "expert.hdf5").exists():  # for the Π ceiling
      from doi_jax.dataset import load_expert
      expert_states = load_expert(data_dir / "expert.hdf5", offline)
    if config.get("projection_option"):  # the run's Π (`doi train --projection`), not the file's
      from doi_jax.train import with_projection
      offline = with_projection(offline, config["projection_option"])

  sweep = sweep_of(ratios, config)
  log(f"{run}: offline metrics over {ratios['eta'].shape[2]} transitions, {', '.join(sweep['labels'])}, "
       f"{z_count} skills")
  summary: dict[str, Any] = {
      "run": str(run), "data": None if data_dir is None else str(data_dir), "epsilon": sweep["epsilon"],
      "sweep": sweep, "num_skills": int(z_count), "train_command": train_command(run, config),
      "offline": offline_metrics(ratios, offline, expert_states), "online": None, "obstacle": None, "notes": [],
      "precompute": read_precompute(run),
  }
  if data_dir is None:
    summary["notes"].append("no dataset folder (neither --data nor a readable RUN/config.json `data`): no data "
                            "expert return and no per-behaviour η shares")

  env_name = (config.get("dataset") or {}).get("env") or (offline.env_name if offline is not None else None)
  summary["env"] = env_name
  result = RunResult(path=run, summary=summary, ratios=ratios, log=training_log)
  known = simulated_envs()
  if env_name not in known:
    # The policies are only needed to act in a simulator: an offline-only evaluation does not load them.
    summary["notes"].append(
        f"dataset env {env_name!r} has no simulator in this project (known: {', '.join(known)}): offline "
        "metrics and figures only, no Monte Carlo, obstacle test or videos")
    return result

  from doi_jax.train import load_run
  trained = load_run(run)
  if len(trained.epsilons) != e_count or int(trained.num_skills) != z_count:
    raise UserError(f"{run}: checkpoint has {len(trained.epsilons)} sweep entries × {trained.num_skills} skills but "
                    f"ratios.npz has {e_count} × {z_count}")

  import jax
  sim_name = LOCOMOTION_ENV.get(env_name, env_name)
  settings = env_settings(offline, data_dir, sim_name)
  env = make_env(sim_name, settings, cfg.episode_length)
  if env.observation_size != trained.obs_dim or env.action_size != trained.act_dim:
    raise UserError(f"{run}: policies take {trained.obs_dim} observations / give {trained.act_dim} actions but env "
                    f"{env_name} has {env.observation_size} / {env.action_size}")
  num_steps = int(cfg.episode_length or getattr(getattr(env, "config", None), "episode_length", 250))
  summary["env_settings"] = dict(settings)
  summary["episode_length"] = num_steps
  summary["gamma"] = cfg.gamma
  if getattr(env, "dt", None) is not None:
    result.video_fps = 1.0 / float(env.dt)
  beh = B.of(env_name)
  reference = reference_returns(offline, data_dir)

  t0 = time.time()
  act, p_count = policy_table(trained, cfg.episodes)
  traced: dict = {}
  roll = make_rollout(env, act, p_count, cfg.episodes, num_steps, cfg.gamma, behaviour=beh, trace_info=traced)
  res = jax.device_get(roll(jax.random.PRNGKey(cfg.seed)))
  log(f"{run}: {p_count} policies × {cfg.episodes} episodes × {num_steps} steps in {time.time() - t0:.1f} s "
       f"(compile included)")
  summary["online"] = summarise_online(res, e_count, z_count, data_expert_return(offline), cfg.bootstrap, cfg.seed,
                                       reference=reference, behaviour=beh)
  if beh is not None and beh.describe:
    src = traced.get("psi_source")
    summary["online"]["psi_features"] = {"from": None if src is None else f"info[{src!r}]",
                                         "names": B.phi_names(sim_name) if src == "phi" else None}
    if reference is None:
      summary["notes"].append("the data records no reference returns (DATA/collect.json or the dataset attr "
                              "`reference_returns`, {random, expert}): no normalised score")
  result.qpos = np.asarray(res["qpos"])

  obstacle_env = OBSTACLE_ENV.get(env_name)
  if cfg.obstacle and cfg.obstacle_widths and obstacle_env is None:
    summary["notes"].append(f"env {env_name!r} has no obstacle variant: no obstacle test")
  if cfg.obstacle and cfg.obstacle_widths and obstacle_env is not None:
    obs_eps = cfg.obstacle_episodes or cfg.episodes
    summary["obstacle"] = {"widths": [float(w) for w in cfg.obstacle_widths], "height": float(cfg.obstacle_height),
                           "threshold": cfg.robust_threshold, "results": {}}
    note_short_episodes(summary, env, num_steps, settings, 1.0 / result.video_fps)
    for w in cfg.obstacle_widths:
      t0 = time.time()
      env_o = make_env(obstacle_env, settings, cfg.episode_length, obstacle_height=cfg.obstacle_height,
                       obstacle_width=w)
      act_o, _ = policy_table(trained, obs_eps)
      roll_o = make_rollout(env_o, act_o, p_count, obs_eps, num_steps, cfg.gamma, behaviour=beh)
      res_o = jax.device_get(roll_o(jax.random.PRNGKey(cfg.seed + 1)))
      summary["obstacle"]["results"][f"{w:g}"] = summarise_obstacle(res_o, e_count, z_count, cfg.robust_threshold)
      result.obstacle_qpos[float(w)] = np.asarray(res_o["qpos"])
      ocfg = getattr(env_o, "config", None)
      result.obstacle_scene[float(w)] = {k: getattr(ocfg, k) for k in ("obstacle_height", "obstacle_width",
                                                                       "obstacle_distance", "obstacle_depth")
                                         if hasattr(ocfg, k)} or {"obstacle_height": float(cfg.obstacle_height),
                                                                  "obstacle_width": float(w)}
      log(f"{run}: obstacle {w:g} m wide × {cfg.obstacle_height:g} m high, {obs_eps} episodes per policy, in "
          f"{time.time() - t0:.1f} s")
  return result


def note_short_episodes(summary: dict, env, num_steps: int, settings: dict, dt: float) -> None:
  """A note in `summary` when an episode at the commanded forward speed (× 1.5) ends before it could reach the far
  edge of the obstacle (`dt`: the control step, s): every success rate would then be 0 by construction, not for the
  policies' failing."""
  ocfg = getattr(env, "config", None)
  cmd = settings.get("fixed_command")
  if ocfg is None or not cmd or not hasattr(ocfg, "obstacle_distance"):
    return
  far = float(ocfg.obstacle_distance + ocfg.obstacle_depth)
  reach = 1.5 * abs(float(cmd[0])) * num_steps * float(dt)
  if reach < far:
    summary["notes"].append(
        f"obstacle: {num_steps}-step episodes ({num_steps * float(dt):g} s) at the commanded {float(cmd[0]):g} m/s "
        f"(× 1.5) reach x = {reach:.2f} m, short of the box's far edge at {far:g} m: every success rate is 0 by "
        "construction (use a longer --episode-length)")
