"""`doi dads`: online skill discovery with skill dynamics (off-DADS), and planning over the learnt skills.

  doi dads train --out DIR [--config default|ant|smoke] [--env NAME] [any DadsConfig field]
      trains (or resumes) into DIR, then evaluates the skills (eval.json, skills.png, videos/)
  doi dads eval --run DIR [--episodes N] [--skills K] [--prediction-steps N] [--no-video]
      eval.json, skills.png and videos/ again (other rollouts)
  doi dads plan --run DIR [--goal X Y [X Y ...]] [any PlanConfig field] [--no-video]
      MPC over the skills toward each goal, beside a prior skill per replanning: plan.json, plan.png, plan.mp4
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
from pathlib import Path
from typing import Annotated, Literal, Tuple

import numpy as np
import tyro

from doi_jax import configs
from doi_jax.dads.config import NAMED, DadsConfig, PlanConfig
from doi_jax.errors import UserError

PROG = "doi dads"
OUTPUTS = ("config.json", "metrics.jsonl", "tb", "checkpoints", "policy", "done.json", "eval.json", "skills.png",
           "videos", "plan.json", "plan.png", "plan.mp4", "plan.gif", ".eval-partial", ".plan-partial")
"""Everything `doi dads` writes into a run folder (what --force deletes, and nothing else)."""


@dataclasses.dataclass(frozen=True)
class VideoOptions:
  """Videos of the evaluated skills (videos/: one clip per skill and all_skills, every skill in one grid)."""

  video: bool = True
  """Write the videos (`--no-video`: none, and the earlier ones are removed, as they would not show these numbers).
  point2d draws its frames without OpenGL; the MuJoCo robots need an OpenGL backend (osmesa on a CPU, egl on a
  GPU), else the numbers are written and eval.json / plan.json say why there is no video."""
  video_format: Literal["mp4", "gif"] = "mp4"
  """mp4 (H.264) or gif."""
  render_height: int = 240
  """Frame height (pixels)."""
  render_width: int = 320
  """Frame width (pixels)."""
  video_stride: int = 1
  """Every k-th step becomes a frame, and the last step always does (the frame rate is divided by k)."""
  camera: Literal["fixed", "track"] = "fixed"
  """MuJoCo robots: `fixed`, a still view of the whole episode from above (where each skill goes), or `track`, the
  model's tracking camera (the gait). point2d is always seen from above."""


@dataclasses.dataclass(frozen=True)
class TrainCommand:
  """Train skills online with off-DADS (`--config NAME` picks the defaults of the fields below)."""

  out: Annotated[str | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="(required)")] = None
  """Run folder: config.json, metrics.jsonl, tb/, checkpoints/, policy/, done.json, eval.json, skills.png, videos/.
  An unfinished run of the same config resumes; a finished one is only evaluated again (eval.json, skills.png and
  videos/ are replaced)."""
  config: Literal[tuple(NAMED)] = "default"  # type: ignore[valid-type]
  """Named config (`default`: point2d on 2 CPU cores; `ant`: the papers' Ant x-y set-up on a GPU; `smoke`: tests)."""
  force: bool = False
  """Delete this command's earlier outputs in DIR and start over."""
  progress: bool = True
  """Show a progress bar (`--no-progress`: none)."""
  episodes: int = 4
  """Episodes per skill of the evaluation at the end."""
  max_seconds: Annotated[float | None, tyro.conf.arg(metavar="SECONDS")] = None
  """Stop training after about this many seconds (checked between chunks of iterations) and evaluate what was
  learnt so far: done.json and eval.json then say at which of dads.num_iterations it stopped, and the same command
  again (with a larger --max-seconds or without) continues the run from its checkpoint."""
  videos: Annotated[VideoOptions, tyro.conf.arg(name="")] = VideoOptions()
  cfg: Annotated[DadsConfig, tyro.conf.arg(name="")] = NAMED["default"]
  """Off-DADS hyper-parameters."""


@dataclasses.dataclass(frozen=True)
class EvalCommand:
  """Roll out a finished run's skills: eval.json (spread, displacement, skill-dynamics error), skills.png, videos/."""

  run: Annotated[str | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="(required)")] = None
  """A finished `doi dads train` folder (its eval.json, skills.png and videos/ are replaced)."""
  episodes: int = 4
  """Episodes per skill (from different reset states)."""
  skills: int = 8
  """Skills evaluated (1 to 256): for 2-D skills this many directions on the unit circle plus z = 0, else prior
  draws."""
  prediction_steps: int = 10
  """Env steps over which the skill dynamics' open-loop prediction is scored (shorter than an episode)."""
  seed: int = 0
  """Rollout seed."""
  videos: Annotated[VideoOptions, tyro.conf.arg(name="")] = VideoOptions()


@dataclasses.dataclass(frozen=True)
class PlanCommand:
  """Reach goals in the skill space by MPC over a finished run's skills (no training on the task)."""

  run: Annotated[str | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="(required)")] = None
  """A finished `doi dads train` folder."""
  goal: Annotated[Tuple[float, ...], tyro.conf.arg(metavar="X [Y ...]")] = ()
  """Goals in skill-space coordinates (absolute: the envs start near the origin), one goal after another
  (`--goal 3 0 0 3`: two 2-D goals). Without it: `--goals` goals evenly on a circle of radius `--goal-distance`
  around the origin."""
  cfg: Annotated[PlanConfig, tyro.conf.arg(name="")] = PlanConfig()
  """Planner hyper-parameters."""
  videos: Annotated[VideoOptions, tyro.conf.arg(name="")] = VideoOptions()
  """plan.mp4 (or .gif): the planned episodes toward the first 9 goals in one grid."""


def _required(value, option: str, what: str):
  if not value:
    raise UserError(f"{option} is required ({what})")
  return value


def _parse(cls, argv, sub, description):
  return tyro.cli(cls, args=list(argv), prog=f"{PROG} {sub}", description=description)


def _remove(folder: Path, names) -> list[str]:
  """Deletes `folder`/NAME for each of `names` (a folder whole, a link itself); returns the names that were there."""
  gone = []
  for name in names:
    p = folder / name
    if p.is_dir() and not p.is_symlink():
      shutil.rmtree(p)
    elif p.exists() or p.is_symlink():
      p.unlink()
    else:
      continue
    gone.append(name)
  return gone


def clear_outputs(out: Path) -> None:
  """Deletes what `doi dads` writes in `out` (OUTPUTS), nothing else."""
  _remove(out, OUTPUTS)


EVAL_STAGE, PLAN_STAGE = ".eval-partial", ".plan-partial"
PLAN_OUTPUTS = ("plan.json", "plan.png", "plan.mp4", "plan.gif", PLAN_STAGE)
"""What `doi dads plan` writes (and its staging folder): it planned with the policy of its time."""


def remove_plan_outputs(run: Path) -> list[str]:
  """Deletes `run`'s plan outputs (PLAN_OUTPUTS; training calls it before it replaces the policy they planned
  with); returns the names of those that were there."""
  return [n for n in _remove(run, PLAN_OUTPUTS) if n != PLAN_STAGE]


def check_video_options(v: VideoOptions) -> None:
  if v.render_height < 16 or v.render_width < 16 or v.render_height * v.render_width > 4096 * 4096:
    raise UserError(f"--render-height and --render-width must be >= 16 and their product <= 4096² (got "
                    f"{v.render_height}, {v.render_width})")
  if v.video_stride < 1:
    raise UserError(f"--video-stride must be >= 1 (got {v.video_stride})")


def _log(msg: str) -> None:
  print(f"{PROG}: {msg}", file=sys.stderr, flush=True)


def _no_video_note(e: Exception, what: str) -> str:
  """The note of eval.json / plan.json where a video could not be made (the error says what to install)."""
  import os
  gl = f"; MUJOCO_GL={os.environ.get('MUJOCO_GL')}" if "OpenGL" in str(e) else ""
  msg = f"no {what} ({type(e).__name__}: {str(e).splitlines()[0][:300]}{gl}); --no-video skips it"
  _log(msg)
  return msg


def _stopped_note(run: Path, cfg) -> tuple[int | None, list[str]]:
  """The iteration of the run's policy and, where training stopped early, a note saying so."""
  from doi_jax.fileio import read_json
  done = read_json(run / "done.json")
  it = done.get("iterations")
  if it is not None and it < cfg.num_iterations:
    return it, [f"training stopped at iteration {it} of {cfg.num_iterations} ({done.get('stopped_by', 'early')})"]
  return it, []


def _commit(stage: Path, run: Path, files: list[str], folders: list[str], gone: list[str], json_name: str,
            record: dict) -> None:
  """Moves the staged `files` and `folders` into `run`, deletes the outputs of an earlier call that this one
  replaces without a new file (`gone`: e.g. videos after --no-video), then writes `json_name`: all while Ctrl-C
  waits, so that the figure, the videos and the JSON always come from the same call."""
  from doi_jax import runs
  from doi_jax.fileio import replace_folder, write_json
  with runs.deferred_interrupt():
    for name in gone:
      p = run / name
      if p.is_dir():
        shutil.rmtree(p)
      else:
        p.unlink(missing_ok=True)
    for name in folders:
      replace_folder(stage / name, run / name)
    for name in files:
      (stage / name).replace(run / name)
    write_json(run / json_name, record)


def evaluate_run(run: Path, episodes: int = 4, count: int = 8, prediction_steps: int | None = 10, seed: int = 0,
                 skills=None, videos: VideoOptions | None = None) -> dict:
  """skills.png, videos/ (unless `videos.video` is off; None: none) and eval.json of a finished run, made in a
  staging folder and put in place together; returns eval.json's record. prediction_steps None: 10, or one less
  than an episode where episodes are shorter."""
  from doi_jax.dads import evaluate, trainer
  from doi_jax.runs import with_provenance

  if videos is not None:
    check_video_options(videos)
  skills = skills if skills is not None else trainer.load(run)
  T = skills.cfg.episode_length
  if prediction_steps is None:
    prediction_steps = max(1, min(10, T - 1))
  if episodes < 1 or count < 1 or prediction_steps < 1:
    raise UserError(f"--episodes, --skills and --prediction-steps must be >= 1 (got {episodes}, {count}, "
                    f"{prediction_steps})")
  if count > 256 or episodes > 1024:
    raise UserError(f"--skills must be <= 256 and --episodes <= 1024 (got {count}, {episodes})")
  if prediction_steps >= T:
    raise UserError(f"--prediction-steps {prediction_steps} must be shorter than an episode ({T} steps)")
  zs = evaluate.skill_grid(skills.cfg.skill_dim, count, seed)
  ro = evaluate.rollouts(skills, zs, episodes, seed)
  summary = evaluate.summarise(skills, zs, ro, prediction_steps)
  iterations, notes = _stopped_note(run, skills.cfg)
  stage = run / EVAL_STAGE
  shutil.rmtree(stage, ignore_errors=True)
  stage.mkdir()
  try:
    evaluate.plot(ro, zs, stage / "skills.png",
                  title=f"{skills.cfg.env}: skills (deterministic), {episodes} ep. each")
    made = []
    if videos is not None and videos.video:
      try:
        made = evaluate.make_videos(skills, zs, ro["qpos"], stage / "videos", videos.video_format,
                                    videos.render_height, videos.render_width, videos.video_stride, videos.camera)
      except Exception as e:  # no OpenGL backend, or no renderer: the numbers are still written
        notes.append(_no_video_note(e, "videos"))
        made = []
    record = with_provenance({"run": str(run), "env": skills.cfg.env, "episodes_per_skill": episodes, "seed": seed,
                              "skill_space_qpos": list(skills.cfg.skill_space), "iterations": iterations,
                              **summary, "videos": [f"videos/{m}" for m in made], "notes": notes})
    _commit(stage, run, ["skills.png"], ["videos"] if made else [], [] if made else ["videos"], "eval.json", record)
  finally:
    shutil.rmtree(stage, ignore_errors=True)
  return record


def _print_eval(rec: dict, run: Path) -> None:
  pe = rec["prediction_error"]
  vids = f", {len(rec['videos'])} videos in {run / 'videos'}" if rec.get("videos") else ""
  spread = ("one skill: no spread" if rec["spread"] is None else
            f"episodes end {rec['spread']:.2f} apart on average (random actions: {rec['spread_random_actions']:.2f})")
  print(f"{PROG}: skills of {run}: {spread}; displacement {rec['displacement']:.2f} (random actions "
        f"{rec['displacement_random_actions']:.2f}); skill dynamics explains {100 * pe['explained']:.0f} % of the "
        f"motion over {pe['horizon']} steps → {run / 'eval.json'}, {run / 'skills.png'}{vids}")


def _check_replaceable(out: Path) -> None:
  """--force replaces only a `doi dads train` run (or a folder without one)."""
  from doi_jax.dads.trainer import is_dads_record
  from doi_jax.fileio import read_json
  if (out / "config.json").exists():
    try:
      rec = read_json(out / "config.json")
    except UserError:
      rec = None
    if not is_dads_record(rec):
      raise UserError(f"--force: {out} holds the run of another command ({out / 'config.json'} is not a "
                      "`doi dads train` record); nothing was deleted; use another --out")


def _check_fits(tr, cfg) -> None:
  """Allocates the initial state once (replay buffer included), so that a config too large for the device fails
  before --force deletes the previous run."""
  import jax
  try:
    jax.block_until_ready(tr.init(jax.random.PRNGKey(cfg.seed)))
  except (jax.errors.JaxRuntimeError, MemoryError) as e:
    raise UserError(f"the initial state does not fit (dads.buffer_size={cfg.buffer_size}, dads.hidden_sizes="
                    f"{list(cfg.hidden_sizes)}): {str(e).splitlines()[0][:200]}; nothing was deleted") from None


def _done_iterations(out: Path) -> int | None:
  """The iterations in `out`'s done.json (None: no readable one)."""
  from doi_jax.fileio import read_json
  try:
    return int(read_json(out / "done.json")["iterations"]) if (out / "done.json").exists() else None
  except (UserError, KeyError, TypeError, ValueError):
    return None


def train_main(argv) -> int:
  try:
    cmd = configs.parse_command(TrainCommand, NAMED, argv, prog=f"{PROG} train",
                                description=TrainCommand.__doc__)
  except SystemExit as e:
    return int(e.code or 0)
  out = Path(_required(cmd.out, "--out DIR", "the run folder"))
  if cmd.episodes < 1:
    raise UserError(f"--episodes must be >= 1 (got {cmd.episodes})")
  check_video_options(cmd.videos)
  if cmd.max_seconds is not None and not (np.isfinite(cmd.max_seconds) and cmd.max_seconds > 0):
    raise UserError(f"--max-seconds must be a number > 0 (got {cmd.max_seconds})")
  _prepare_mujoco(cmd.cfg.env, cmd.videos)
  from doi_jax.dads import trainer
  if out.exists() and not out.is_dir():
    raise UserError(f"--out {out}: not a folder")
  # everything is checked, the env's fields too, before --force deletes anything
  trainer.validate(cmd.cfg)
  if cmd.force:
    _check_replaceable(out)
    env = trainer.make_env(cmd.cfg)
    _check_fits(trainer.Trainer(env, cmd.cfg), cmd.cfg)
    clear_outputs(out)
  before = _done_iterations(out)
  done = trainer.train(cmd.cfg, out, progress=cmd.progress, max_seconds=cmd.max_seconds)
  stopped = (f", stopped at {done['iterations']} of {cmd.cfg.num_iterations} by --max-seconds (the same command "
             "continues it)" if done["iterations"] < cmd.cfg.num_iterations else "")
  what = "already trained" if before is not None and before >= cmd.cfg.num_iterations else "trained"
  print(f"{PROG}: {what}: {done['iterations']} iterations ({done['env_steps']:,} env steps) in "
        f"{done['train_s']:.0f} s of training{stopped} → {out}")
  _print_eval(evaluate_run(out, episodes=cmd.episodes, prediction_steps=None, videos=cmd.videos), out)
  return 0


def eval_main(argv) -> int:
  try:
    cmd = _parse(EvalCommand, argv, "eval", EvalCommand.__doc__)
  except SystemExit as e:
    return int(e.code or 0)
  run = Path(_required(cmd.run, "--run DIR", "a finished `doi dads train` folder"))
  _prepare_mujoco(_env_of_run(run), cmd.videos)
  _print_eval(evaluate_run(run, cmd.episodes, cmd.skills, cmd.prediction_steps, cmd.seed, videos=cmd.videos), run)
  return 0


def goals_of(cmd: PlanCommand, size: int) -> np.ndarray:
  """The goals [G, S] of a plan command."""
  if cmd.goal:
    if len(cmd.goal) % size:
      raise UserError(f"--goal: {len(cmd.goal)} numbers do not make whole goals of the skill space's {size} "
                      "coordinates (give them one goal after another)")
    g = np.asarray(cmd.goal, np.float64).reshape(-1, size)
    if not np.all(np.isfinite(g)) or np.any(np.abs(g) > 1e6):
      raise UserError("--goal: coordinates must be finite numbers of magnitude <= 1e6")
    return g.astype(np.float32)
  if cmd.cfg.goals < 1 or not (np.isfinite(cmd.cfg.goal_distance) and 0 < cmd.cfg.goal_distance <= 1e6):
    raise UserError(f"--goals must be >= 1 and --goal-distance > 0 (got {cmd.cfg.goals}, {cmd.cfg.goal_distance})")
  ring = np.zeros((cmd.cfg.goals, size), np.float32)
  if size == 1:  # a line: the goals alternate between +goal_distance and -goal_distance
    ring[:, 0] = cmd.cfg.goal_distance * np.where(np.arange(cmd.cfg.goals) % 2, -1.0, 1.0)
    return ring
  a = np.linspace(0, 2 * np.pi, cmd.cfg.goals, endpoint=False)
  ring[:, 0] = cmd.cfg.goal_distance * np.cos(a)
  ring[:, 1] = cmd.cfg.goal_distance * np.sin(a)
  return ring


def plan_run(run: Path, pcfg: PlanConfig, goals: np.ndarray, skills=None, videos: VideoOptions | None = None) -> dict:
  """plan.png, plan.mp4|gif (unless `videos.video` is off; None: none) and plan.json of a finished run, made in a
  staging folder and put in place together; returns plan.json's record."""
  from doi_jax.dads import evaluate, planner, trainer
  from doi_jax.runs import with_provenance

  if videos is not None:
    check_video_options(videos)
  skills = skills if skills is not None else trainer.load(run)
  if not (np.isfinite(pcfg.success_radius) and pcfg.success_radius > 0):
    raise UserError(f"--success-radius must be a finite number > 0 (got {pcfg.success_radius})")
  planner.validate(pcfg, skills.cfg.episode_length)
  res = planner.run(skills, pcfg, goals)

  def stats(r):
    d = np.asarray(r["final_distance"])
    return {"final_distance": float(d.mean()), "min_distance": float(np.mean(r["min_distance"])),
            "success_rate": float(np.mean(d < pcfg.success_radius)),
            "reached_rate": float(np.mean(np.asarray(r["min_distance"]) < pcfg.success_radius)),
            "per_goal_final_distance": d.tolist()}

  iterations, notes = _stopped_note(run, skills.cfg)
  stage = run / PLAN_STAGE
  shutil.rmtree(stage, ignore_errors=True)
  stage.mkdir()
  try:
    evaluate.plot_plans(res, goals, stage / "plan.png", pcfg.success_radius)
    made = None
    if videos is not None and videos.video:
      try:
        evaluate.plan_video(skills, res, goals, stage / f"plan.{videos.video_format}", pcfg.success_radius, videos)
        made = f"plan.{videos.video_format}"
      except Exception as e:  # no OpenGL backend, or no renderer: the numbers are still written
        notes.append(_no_video_note(e, "video"))
    record = with_provenance({"run": str(run), "env": skills.cfg.env, "iterations": iterations,
                              "plan": configs.to_dict(pcfg), "goals": goals.tolist(), "planned": stats(res["planned"]),
                              "prior_skills": stats(res["prior_skills"]), "video": made, "notes": notes})
    gone = [f for f in ("plan.mp4", "plan.gif") if f != made]  # an earlier plan's video shows other episodes
    _commit(stage, run, ["plan.png"] + ([made] if made else []), [], gone, "plan.json", record)
  finally:
    shutil.rmtree(stage, ignore_errors=True)
  return record


def plan_main(argv) -> int:
  try:
    cmd = _parse(PlanCommand, argv, "plan", PlanCommand.__doc__)
  except SystemExit as e:
    return int(e.code or 0)
  run = Path(_required(cmd.run, "--run DIR", "a finished `doi dads train` folder"))
  _prepare_mujoco(_env_of_run(run), cmd.videos)
  from doi_jax.dads import trainer
  skills = trainer.load(run)
  goals = goals_of(cmd, len(skills.cfg.skill_space))
  rec = plan_run(run, cmd.cfg, goals, skills=skills, videos=cmd.videos)
  p, b = rec["planned"], rec["prior_skills"]
  print(f"{PROG}: {len(goals)} goal{'s' if len(goals) != 1 else ''}: planned episodes end {p['final_distance']:.2f} from the goal "
        f"({100 * p['success_rate']:.0f} % within {cmd.cfg.success_radius}, {100 * p['reached_rate']:.0f} % pass "
        f"within it); a prior skill per replanning ends {b['final_distance']:.2f} away "
        f"({100 * b['success_rate']:.0f} %, {100 * b['reached_rate']:.0f} %) → {run / 'plan.json'}, {run / 'plan.png'}"
        + (f", {run / rec['video']}" if rec["video"] else ""))
  return 0


def _prepare_mujoco(env: str | None, videos: VideoOptions) -> None:
  """Chooses MUJOCO_GL, where the videos need it, before mujoco is first imported (it reads the variable once),
  then imports MJX. Called once the command line is parsed: parsing imports no mujoco. env None (not known yet):
  as for a MuJoCo robot."""
  import envs
  from doi_jax.cli import import_mjx_quietly
  try:
    needs_gl = envs.spec(env).render_needs_gl if env is not None else True
  except UserError:  # an unknown env: the command itself says so
    needs_gl = True
  if videos.video and needs_gl:
    from doi_jax import video
    video.set_gl_backend(_log)
  import_mjx_quietly()


def _env_of_run(run: Path) -> str | None:
  """The env of a run folder's config.json (None where there is none readable: trainer.load says what is wrong)."""
  from doi_jax.fileio import read_json
  try:
    env = read_json(run / "config.json")["config"]["env"]
  except (OSError, UserError, KeyError, TypeError):
    return None
  return env if isinstance(env, str) else None


SUBCOMMANDS = {"train": train_main, "eval": eval_main, "plan": plan_main}


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else list(argv)
  if not argv or argv[0] in ("-h", "--help"):
    print(__doc__.strip())
    return 0
  if argv[0] not in SUBCOMMANDS:
    raise UserError(f"unknown sub-command {argv[0]!r} of `doi dads`; choose from {', '.join(SUBCOMMANDS)}")
  return SUBCOMMANDS[argv[0]](argv[1:])
