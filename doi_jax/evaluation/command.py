"""The `doi eval` command: its options (`EvalConfig`), `parse`, and `main`, which evaluates the run (and its seeds and
fixed-σ companion) and writes eval.json, figures/, videos/ and report.md. See doi_jax/evaluation/__init__.py."""

from __future__ import annotations

import dataclasses
import math
import os
import shlex
import shutil
import sys
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from doi_jax import configs
from doi_jax.errors import UserError
from doi_jax.evaluation.inputs import (check_run_dir, data_dir_of, load_ratios, log, read_config, resolve_seed_runs,
                                       sweep_of)
from doi_jax.evaluation.report import make_figures, make_videos, write_report
from doi_jax.evaluation.run import RunResult, evaluate_run
from doi_jax.evaluation.summaries import aggregate, json_clean
from doi_jax.fileio import replace_folder, write_json


@dataclasses.dataclass(frozen=True)
class EvalConfig:
  """Options of `doi eval` (any field: `--field value`)."""
  run: Annotated[str, tyro.conf.arg(metavar="RUN", help_behavior_hint="(required)")] = ""
  """Run folder written by `doi train` (holds config.json, ratios.npz, checkpoints/, metrics.jsonl)."""
  data: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
  """Dataset folder with offline.hdf5; unset = the one recorded in RUN/config.json. Needed for the data
  expert's return and the per-behaviour η shares; evaluation goes on without it."""
  out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
  """Where to write eval.json, figures/, videos/, report.md; unset = RUN. Its figures/ and videos/ are replaced
  whole (with --no-video, videos/ is removed: it would show other rollouts)."""
  episodes: int = 32
  """Monte Carlo episodes per policy (each ε × skill, and the SMODICE expert)."""
  seeds: tuple[str, ...] = ()
  """Other training runs (seeds) of the same ε sweep to aggregate with RUN: run folders, or one number N meaning
  RUN plus the N − 1 sibling runs RUN-seed1 … RUN-seed{N−1}."""
  fixed_sigma_run: Annotated[str | None, tyro.conf.arg(metavar="RUN")] = None
  """A companion run trained with `--fixed-sigma ...` (Supplementary D): evaluated the same way, its figures
  (S1, S2) and tables go into this report."""
  episode_length: int = 0
  """Steps per episode; 0 = the env's (as the data)."""
  gamma: float = 0.99
  """Discount of the successor representation ψ_z (SMODICE default)."""
  obstacle_widths: tuple[float, ...] = (0.3, 0.6)
  """Widths (m) of the boxes of the obstacle experiment, one test per box (the paper names boxes of 0.3 and 0.6 m;
  here those are the widths): the box lies across the path 1 m ahead, centred on it, --obstacle-height high."""
  obstacle_height: float = 0.05
  """Height (m) of the boxes: a step, low enough to walk over. No policy that walks straight passes a box 0.3 m high,
  taller than Solo12's 0.25 m base, at any width, and at 0.1 m × 0.6 m no behaviour in the paper-recipe data does
  (its last DOMINO checkpoint's skills 0-5 %), so no skill imitating it can; at 0.05 m the data's skills pass the
  0.6 m box in 8-86 % of the episodes against its expert's 36 %, so a skill can beat π_E there
  (experiments/obstacle_geometry.py). The wider box is the harder one."""
  obstacle_episodes: int = 0
  """Episodes per policy and box; 0 = `episodes`."""
  obstacle: bool = True
  """Run the obstacle experiment (--no-obstacle skips it)."""
  robust_threshold: float = 0.5
  """A skill counts as robust at a box when its success rate is at least this."""
  video: bool = True
  """Render videos of the skills (--no-video skips them and needs no OpenGL)."""
  video_steps: int = 150
  """Frames per video, one per control step (Solo12 50 fps: 150 = 3 s)."""
  video_epsilons: str = "max"
  """Which ε get per-skill videos: "max" (the most diverse), "all", or comma-separated ε values."""
  video_format: str = "mp4"
  """mp4 or gif."""
  render_height: int = 240
  """Video frame height (px)."""
  render_width: int = 320
  """Video frame width (px)."""
  camera: str = "track"
  """Camera of the videos: "track" follows the robot (the gait), "fixed" is a still view from above that keeps every
  clip of a strip in view, one view for all (how far each skill goes, and the obstacle strip's detours)."""
  bootstrap: int = 200
  """Bootstrap resamples for the CIs of the across-skill statistics (SR distance, base-height std)."""
  seed: int = 0
  """PRNG seed of the rollouts (resets, domain randomisation, noise)."""


def parse(argv: list[str]) -> EvalConfig:
  """`doi eval`'s options from the command line; UserError for values no evaluation can use."""
  cfg = configs.override(EvalConfig(), list(argv), prog="doi eval",
                         description="Evaluate a trained DOI run: offline ratio metrics, MJX Monte Carlo, obstacle "
                                     "test, figures, videos, report.md.")
  if not cfg.run:
    raise UserError("--run is required: the folder written by `doi train`")
  if cfg.episodes < 1:
    raise UserError(f"--episodes must be at least 1, got {cfg.episodes}")
  if cfg.obstacle_episodes < 0:
    raise UserError(f"--obstacle-episodes must be ≥ 0 (0 = --episodes), got {cfg.obstacle_episodes}")
  if not (math.isfinite(cfg.obstacle_height) and cfg.obstacle_height > 0):
    raise UserError(f"--obstacle-height must be a finite number > 0 m, got {cfg.obstacle_height}")
  bad = [w for w in cfg.obstacle_widths if not (math.isfinite(w) and w > 0)]
  if bad:
    raise UserError(f"--obstacle-widths must all be finite numbers > 0 m, got {bad[0]}")
  if cfg.obstacle and not cfg.obstacle_widths:
    raise UserError("--obstacle-widths needs at least one width (--no-obstacle skips the obstacle test)")
  if len({f"{w:g}" for w in cfg.obstacle_widths}) < len(cfg.obstacle_widths):
    raise UserError(f"--obstacle-widths: each width once, got {' '.join(f'{w:g}' for w in cfg.obstacle_widths)}")
  if cfg.episode_length < 0:
    raise UserError(f"--episode-length must be ≥ 0 (0 = the env's), got {cfg.episode_length}")
  if not (math.isfinite(cfg.gamma) and 0 < cfg.gamma < 1):
    raise UserError(f"--gamma must lie in (0, 1) (the successor representation's discount), got {cfg.gamma}")
  if not (math.isfinite(cfg.robust_threshold) and 0 <= cfg.robust_threshold <= 1):
    raise UserError(f"--robust-threshold must lie in [0, 1] (a success rate), got {cfg.robust_threshold}")
  if cfg.bootstrap < 1:
    raise UserError(f"--bootstrap must be at least 1 (resamples for the intervals), got {cfg.bootstrap}")
  if cfg.video_steps < 1:
    raise UserError(f"--video-steps must be at least 1 (frames per video), got {cfg.video_steps}")
  for name in ("render_height", "render_width"):
    if not 16 <= getattr(cfg, name) <= 4096:
      raise UserError(f"--{name.replace('_', '-')} must be 16–4096 px, got {getattr(cfg, name)}")
  if cfg.video_format not in ("mp4", "gif"):
    raise UserError(f"--video-format must be mp4 or gif, got {cfg.video_format!r}")
  if cfg.camera not in ("track", "fixed"):
    raise UserError(f"--camera must be track or fixed, got {cfg.camera!r}")
  if cfg.out:  # here, not after the whole simulation, when the first figure is written
    from doi_jax.train import check_out_folder
    check_out_folder(cfg.out, "--out")
  return cfg


def _set_gl_backend() -> None:
  """MUJOCO_GL for this process, chosen before anything imports mujoco (`video.set_gl_backend`). Also with
  --no-video: a process may run several evaluations (the tests do)."""
  from doi_jax import video
  video.set_gl_backend(log)


STAGE = ".eval-partial"


def _evaluate_group(run: Path, seeds: list[Path], cfg: EvalConfig, data_dir: Path | None
                    ) -> tuple[RunResult, list[RunResult], dict]:
  """`run` and its seed runs (no videos; each on its own recorded dataset unless --data is given), aggregated."""
  main = evaluate_run(run, cfg, data_dir)
  results = [main]
  for s in seeds:
    s_data = data_dir if cfg.data else (data_dir_of(None, read_config(s)) or data_dir)
    results.append(evaluate_run(s, dataclasses.replace(cfg, video=False), s_data))
  return main, results, aggregate(results)


def main(argv: list[str] | None = None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  try:
    cfg = parse(argv)
  except SystemExit as e:  # --help, or tyro's own usage message
    return int(e.code or 0)
  run = check_run_dir(cfg.run)
  out_dir = Path(cfg.out) if cfg.out else run
  _set_gl_backend()
  from doi_jax.cli import import_mjx_quietly
  import_mjx_quietly()
  data_dir = data_dir_of(cfg.data, read_config(run))
  seed_runs = resolve_seed_runs(run, cfg.seeds)
  ratios = load_ratios(run)
  sweep, shape = sweep_of(ratios, read_config(run)), ratios["eta"].shape[:2]
  del ratios
  for s in seed_runs:  # aggregated entry by entry and skill by skill: the same sweep, refused before the rollouts
    check_run_dir(s)
    other_ratios = load_ratios(s)
    other, other_shape = sweep_of(other_ratios, read_config(s)), other_ratios["eta"].shape[:2]
    del other_ratios
    if (other["axis"] != sweep["axis"] or shape != other_shape
        or not np.allclose(other["values"], sweep["values"], equal_nan=True)):
      raise UserError(f"--seeds {s}: another sweep ({other['xlabel']} {other['values']}, {other_shape[1]} skills) "
                      f"than RUN's ({sweep['xlabel']} {sweep['values']}, {shape[1]} skills); the seeds of one "
                      "aggregate must share it")
  if cfg.video:  # a --video-epsilons value not in the sweep: refused now, not after the whole simulation
    from doi_jax.evaluation.report import video_entry_indices
    video_entry_indices(cfg.video_epsilons, np.asarray(sweep["values"]))
  fs_run = None
  if cfg.fixed_sigma_run:
    fs_run = check_run_dir(cfg.fixed_sigma_run)
    if sweep_of(load_ratios(fs_run), read_config(fs_run))["axis"] != "fixed_sigma":
      raise UserError(f"--fixed-sigma-run {fs_run}: that run sweeps ε, not a fixed σ(μ_z) (train it with "
                      "--fixed-sigma ...)")

  main_res, results, agg = _evaluate_group(run, seed_runs, cfg, data_dir)
  for n in main_res.summary["notes"]:  # what was skipped, and why: on the console too, not only in eval.json
    log(f"note: {n}")
  # Figures and videos go to a staging folder first and replace the earlier ones only once eval.json and report.md
  # can follow: an interrupted evaluation leaves the earlier one whole, not new figures beside an old report.
  stage = out_dir / STAGE
  shutil.rmtree(stage, ignore_errors=True)
  fig_dir = stage / "figures"
  try:
    figs = make_figures(main_res, agg, fig_dir)
    fs = None
    if fs_run is not None:
      fs_data = data_dir if cfg.data else (data_dir_of(None, read_config(fs_run)) or data_dir)
      fs_res, _, fs_agg = _evaluate_group(fs_run, [], dataclasses.replace(cfg, video=False), fs_data)
      fs = (fs_res, fs_agg, make_figures(fs_res, fs_agg, fig_dir, prefix="fixed_sigma_"))

    videos: list[str] = []
    if cfg.video and main_res.qpos is not None:
      t0 = time.time()
      try:
        videos = make_videos(main_res, cfg, stage / "videos")
        log(f"{len(videos)} videos in {time.time() - t0:.1f} s")
      except UserError:
        raise
      except Exception as e:  # a missing GL backend must not cost the numbers: report it and write the rest
        shutil.rmtree(stage / "videos", ignore_errors=True)  # what was rendered before the failure: not kept
        hint = ("" if any(k in str(e) for k in ("OpenGL", "imageio-ffmpeg", "no renderer"))  # they say what to do
                else "for videos install libosmesa6 or use MUJOCO_GL=egl on a GPU; ")
        msg = (f"videos failed ({type(e).__name__}: {e}); MUJOCO_GL={os.environ.get('MUJOCO_GL')} — {hint}"
               "--no-video skips them")
        log(msg)
        main_res.summary["notes"].append(msg)

    report = {
        **main_res.summary,
        "seeds": {"runs": [r.summary for r in results[1:]], "aggregate": agg},
        "fixed_sigma_run": None if fs is None else {**fs[0].summary, "figures": fs[2]},
        "figures": figs, "videos": videos,
        "eval_config": configs.to_dict(cfg), "command": "doi eval " + " ".join(shlex.quote(a) for a in argv),
    }
    report = json_clean(report)
    if fig_dir.is_dir():
      replace_folder(fig_dir, out_dir / "figures")
    # The videos of an earlier evaluation show other rollouts than this eval.json's: they go with --no-video or a
    # failed render, as the figures are replaced.
    if (stage / "videos").is_dir():
      replace_folder(stage / "videos", out_dir / "videos")
    elif (out_dir / "videos").is_dir():
      shutil.rmtree(out_dir / "videos")
  finally:
    shutil.rmtree(stage, ignore_errors=True)
  write_json(out_dir / "eval.json", report)
  write_report(out_dir / "report.md", main_res, agg, figs, videos, argv, fs)
  n_figs = len(figs) + (len(fs[2]) if fs else 0)
  log(f"wrote {out_dir / 'eval.json'}, {n_figs} figures, {len(videos)} videos, {out_dir / 'report.md'}")
  return 0
