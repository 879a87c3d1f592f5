"""`doi collect --env walker2d|halfcheetah|ant --recipe random|medium|expert|mixture`: D4RL-like datasets on MJX.

    doi collect --env walker2d --recipe mixture --out data/walker2d-mixture      # trains the PPO expert (GPU)
    doi collect --env walker2d --recipe medium --out data/walker2d-medium \\
        --ppo-checkpoint data/walker2d-mixture/training                           # the same expert, no training
    doi collect --env walker2d --recipe mixture --config d4rl_smoke --out /tmp/w  # tiny (tests, CPU)

    from doi_jax import collect                                                   # from Python
    collect("data/w", "d4rl", env="walker2d", recipe="mixture")

The expert is trained by Brax's PPO on the env (doi_jax/collection/ppo_expert.py: Brax's published settings, kept
checkpoints, resumable segments). Every DIR is a DOI data folder (`doi_jax.dataset.load_pair`): offline.hdf5 is
D_O, made by the recipe; expert.hdf5 is D_E, the states of `expert_episodes` episodes of the expert (default 1, the
single expert trajectory SMODICE's code uses). Recipes (D_O, `offline_episodes` episode windows):

  random   uniform random actions in [-1, 1]                                              (D4RL "random")
  medium   the PPO checkpoint whose return is nearest `medium_fraction` (1/3) of the expert's (D4RL "medium")
  expert   the expert: by `expert_checkpoint`, the checkpoint of highest return (best), the final one (last) or a
           given one                                                                       (D4RL "expert")
  mixture  SMODICE's offline-imitation D_O: random windows and a share `expert_share` of expert windows. The
           `d4rl` config has 1000 random + 200 expert episodes (walker2d: 1000 + 100), SMODICE's counts
           (JasonMa2016/SMODICE run_oil_observations.py: num_expert_traj 200, 100 for walker2d).

Policies act stochastically (a sample of the tanh-Gaussian, as in PPO's training and as D4RL's data were made);
`--deterministic` switches to the tanh of the mean, for every policy and for the reference returns.

Rows: windows of `episode_length` (1000) steps, each from a fresh reset, episodes auto-reset inside; the window's
last row is a time-out (doi_jax/collection/rollout.py). infos/checkpoint is the PPO checkpoint's env steps (-1:
random actions), infos/is_expert marks the expert's rows; infos/qpos, qvel, base_height as in D4RL.

The expert (D_E, the expert windows of D_O and the expert reference return) is the checkpoint `expert_checkpoint`
says: `best` (default) the one of highest mean return over `eval_episodes` episodes, its reference return then
measured again on `reference_episodes` fresh episodes; `last` the final one; or one named by its env steps. PPO's
last checkpoint is not always its best (HalfCheetah: experiments/results/d4rl/README.md).

DIR/collect.json: the config, provenance, and, once done, `reference_returns` {random, expert} (mean return of the
first episode of `reference_episodes` windows of each policy: the normalised score is 100 (R - random) / (expert -
random)), every checkpoint's return, the medium and expert checkpoints and the PPO run's summary. DIR/training/ is
the PPO run (ppo_expert.py) plus evaluation.json. The same command again resumes: finished segments, files and
evaluations are kept; `--max-seconds` stops training between segments (exit status 3: run it again).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Annotated, Callable, Literal

import numpy as np
import tyro

from doi_jax import configs, runs
from doi_jax.collection.ppo_expert import OutOfTime, PPOConfig, published
from doi_jax.collection import ppo_expert
from doi_jax.errors import UserError
from doi_jax.doi.config import env_train_args

PROG = "doi collect"
DESCRIPTION = ("D4RL-like datasets for walker2d, halfcheetah, ant: train an expert with Brax's PPO on the MJX env "
               "(kept checkpoints, resumable), then write DIR/offline.hdf5 (D_O, by --recipe: random | medium | "
               "expert | mixture) and DIR/expert.hdf5 (D_E, expert states), with the random and expert reference "
               "returns in DIR/collect.json. --config NAME picks the defaults of the fields below for --env (shown "
               "for the chosen ones); any field overrides them. The same command again resumes.")
ENVS = ("walker2d", "halfcheetah", "ant")
RECIPES = ("random", "medium", "expert", "mixture")
DATA_FILES = ("offline.hdf5", "expert.hdf5")
RESULT_KEYS = ("results",)  # added to collect.json at the end; a resume ignores them
STREAM_OFFLINE, STREAM_EXPERT, STREAM_EVAL, STREAM_REFERENCE = 0, 1, 2, 3
EXPERT_RULES = ("best", "last")
LEGACY_EXPERT_CHECKPOINT = "last"  # what a collection made before the option existed used
EXIT_OUT_OF_TIME = 3


@dataclasses.dataclass(frozen=True)
class D4RLCollectConfig:
  """`doi collect --env NAME --recipe R`: a PPO expert, then D_O by the recipe and D_E."""

  env: str = "walker2d"
  """D4RL locomotion env (envs.make): walker2d, halfcheetah or ant."""
  recipe: str = "mixture"
  """D_O of offline.hdf5: random, medium, expert or mixture (random + a share `expert_share` of expert episodes)."""
  episode_length: int = 1000
  """Steps per episode (the env's time-out) and per window of rows, for training and collection."""
  offline_episodes: int = 1200
  """Windows of D_O: offline.hdf5 has offline_episodes x episode_length rows."""
  expert_share: float = 1 / 6
  """Share of D_O's windows from the expert in recipe mixture, in (0, 1) (d4rl: 1/6, 200 of 1200; walker2d 1/11)."""
  expert_episodes: int = 1
  """Windows of D_E (expert.hdf5: expert states); 1 = SMODICE's single expert trajectory."""
  deterministic: bool = False
  """Policies act with the tanh of the mean instead of sampling (data and reference returns)."""
  medium_fraction: float = 1 / 3
  """recipe medium: the checkpoint whose mean return is nearest this fraction of the expert's (D4RL: 1/3)."""
  expert_checkpoint: str = "best"
  """The expert: best (the checkpoint of highest mean return over --eval-episodes; its reference return is then measured again on --reference-episodes fresh ones), last, or a checkpoint's env steps (training/done.json's checkpoints)."""
  eval_episodes: int = 32
  """Episodes per PPO checkpoint to measure its return (picks the medium checkpoint, and the best one as the expert)."""
  reference_episodes: int = 100
  """Episodes of the random policy and of the expert for the reference returns (normalised score)."""
  collect_envs: int = 1000
  """Windows rolled out in parallel (one lax.scan + one host transfer per chunk)."""
  ppo: PPOConfig = PPOConfig()
  """Brax PPO (with ppo_checkpoint, only the network fields are used, and must match)."""
  ppo_checkpoint: str = ""
  """Re-collect from a finished PPO run instead of training: an earlier collection's training/ folder. '' trains here."""
  seed: int = 0
  """Collection seed (evaluation and rollout keys derive from it)."""
  heading_deg: float = 0.0
  """ant only: the direction (deg from +x towards +y) the expert is rewarded for running in; 0 = gym's +x."""
  extra_experts: tuple[str, ...] = ()
  # Each extra expert (that collection's own expert checkpoint, from its collect.json; the last one if it recorded
  # none) fills as many D_O windows as the expert, taken from the random part, with infos/source j + 1 and
  # infos/is_expert 0; D_E stays this collection's expert.
  """recipe mixture: other finished collections' training/ folders (same env), each filling the expert's share of D_O."""


def _d4rl(env: str) -> D4RLCollectConfig:
  # One GPU: Brax's published PPO for the env; D4RL's 1000-step episodes; SMODICE's mixture counts.
  extra = dict(offline_episodes=1100, expert_share=1 / 11) if env == "walker2d" else {}
  return D4RLCollectConfig(env=env, ppo=published(env), **extra)


def _d4rl_smoke(env: str) -> D4RLCollectConfig:
  # Tests on a CPU: ~1.3k PPO steps of tiny networks (8 training steps, 3 checkpoints), 10-step episodes.
  return D4RLCollectConfig(
      env=env, episode_length=10, offline_episodes=12, expert_share=1 / 4, expert_episodes=2, eval_episodes=4,
      reference_episodes=4, collect_envs=8,
      ppo=PPOConfig(num_timesteps=8 * 16 * 2 * 5, num_envs=16, batch_size=16, num_minibatches=2, unroll_length=5,
                    num_updates_per_batch=1, learning_rate=3e-4, entropy_cost=1e-3, discounting=0.97,
                    reward_scaling=1.0, num_checkpoints=2, segments=1, policy_hidden_sizes=(8,),
                    value_hidden_sizes=(8,)))


NAMED: dict[str, Callable[[str], D4RLCollectConfig]] = {"d4rl": _d4rl, "d4rl_smoke": _d4rl_smoke}
"""Named configs, functions of the env (`d4rl`: one GPU, Brax's PPO settings for it; `d4rl_smoke`: tests)."""


def named(name: str, env: str) -> D4RLCollectConfig:
  """The named config `name` for `env` (UserError for an unknown name or env)."""
  fn = configs.pick(NAMED, name)
  check_env(env)
  return fn(env)


def check_env(env: str) -> None:
  if env not in ENVS:
    raise UserError(f"--env {env!r} is not a D4RL locomotion env; known: {', '.join(ENVS)} (Solo12 envs: "
                    "`doi collect` without --recipe)")
  import envs
  envs.spec(env)  # registered (UserError naming the known envs otherwise)


def validate_config(cfg: D4RLCollectConfig) -> None:
  """UserError naming the first bad option."""
  check_env(cfg.env)
  if cfg.recipe not in RECIPES:
    raise UserError(f"--recipe {cfg.recipe!r} is unknown; choose from {', '.join(RECIPES)}")
  if not 0 < cfg.expert_share < 1:
    raise UserError(f"--expert-share must be in (0, 1) (the share of D_O's episodes from the expert in the mixture), "
                    f"got {cfg.expert_share}")
  for name in ("episode_length", "offline_episodes", "expert_episodes", "eval_episodes", "reference_episodes",
               "collect_envs"):
    if getattr(cfg, name) < 1:
      raise UserError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(cfg, name)}")
  if cfg.recipe == "mixture":
    n = expert_windows(cfg)
    if not 1 <= n < cfg.offline_episodes:
      raise UserError(f"--expert-share {cfg.expert_share} of --offline-episodes {cfg.offline_episodes} gives {n} "
                      "expert episodes: the mixture needs at least one expert and one random episode")
    if n * (1 + len(cfg.extra_experts)) >= cfg.offline_episodes:
      raise UserError(f"--extra-experts: {len(cfg.extra_experts)} extra expert(s) of {n} episodes each and the "
                      f"expert's {n} leave no random episode of --offline-episodes {cfg.offline_episodes}")
  elif cfg.extra_experts:
    raise UserError(f"--extra-experts adds episodes to recipe mixture's D_O; --recipe is {cfg.recipe!r}")
  if not 0 < cfg.medium_fraction < 1:
    raise UserError(f"--medium-fraction must be in (0, 1), got {cfg.medium_fraction}")
  rule = cfg.expert_checkpoint
  if rule not in EXPERT_RULES and not (rule.isascii() and rule.isdigit() and rule == str(int(rule))):
    raise UserError(f"--expert-checkpoint {rule!r}: choose best, last, or a PPO checkpoint's env steps (a whole "
                    "number without leading zeros, as in training/done.json's checkpoints)")
  if not np.isfinite(cfg.heading_deg):
    raise UserError(f"--heading-deg must be a finite angle in degrees, got {cfg.heading_deg}")
  if cfg.heading_deg != 0.0 and cfg.env != "ant":
    raise UserError(f"--heading-deg: only ant moves in the plane; {cfg.env} runs along x (leave it 0)")
  ppo_expert.validate(cfg.ppo)


def env_overrides(cfg: D4RLCollectConfig) -> dict:
  """The `envs.make` overrides of the collection's env."""
  return {"episode_length": cfg.episode_length, **heading_settings(cfg)}


def expert_windows(cfg: D4RLCollectConfig) -> int:
  return int(round(cfg.offline_episodes * cfg.expert_share))


# --- the windows of each file -----------------------------------------------------------------------------------

def plan(cfg: D4RLCollectConfig, medium: int, expert: int, extra: int = 0) -> dict[str, np.ndarray]:
  """Per-window specs (checkpoint index or -1 = random, deterministic, is_expert) of both files, given the indices
  of the medium and expert checkpoints and, with --extra-experts, the index of the first extra expert's policy (the
  others follow it). Mixture: the random windows, then the expert's, then each extra expert's."""
  det = int(cfg.deterministic)
  n = cfg.offline_episodes
  k = expert_windows(cfg)
  rand, exp = (-1, 0, 0), (expert, det, 1)
  extras = [(extra + j, det, 0) for j in range(len(cfg.extra_experts)) for _ in range(k)]
  offline = {"random": [rand] * n, "medium": [(medium, det, 0)] * n, "expert": [exp] * n,
             "mixture": [rand] * (n - k - len(extras)) + [exp] * k + extras}[cfg.recipe]
  return {"offline": np.asarray(offline, np.int32).reshape(-1, 3),
          "expert": np.asarray([exp] * cfg.expert_episodes, np.int32).reshape(-1, 3)}


def pick_expert(returns: list[float], steps: list[int], rule: str, where: str = "the PPO run") -> int:
  """Index of the expert checkpoint by `rule` (--expert-checkpoint): best = the highest mean return (of equal ones
  the later), last = the final checkpoint, digits = the checkpoint of that many env steps (UserError if none)."""
  if rule == "last":
    return len(steps) - 1
  if rule == "best":
    return max(range(len(returns)), key=lambda i: (returns[i], i))
  if int(rule) not in steps:
    raise UserError(f"--expert-checkpoint {rule}: {where} has no checkpoint at {rule} env steps; its checkpoints: "
                    f"{', '.join(map(str, steps))} (or choose best or last)")
  return steps.index(int(rule))


def pick_medium(returns: list[float], expert_return: float, fraction: float, expert: int | None = None) -> int:
  """Index of the checkpoint (the expert's, by default the last, excluded unless it is the only one) whose mean
  return is nearest `fraction` of the expert's."""
  expert = len(returns) - 1 if expert is None else expert
  candidates = [i for i in range(len(returns)) if i != expert] or [expert]
  return min(candidates, key=lambda i: (abs(returns[i] - fraction * expert_return), i))


# --- the output folder ------------------------------------------------------------------------------------------

def prepare_out(out: Path, cfg: D4RLCollectConfig, force: bool) -> None:
  """Checks DIR (empty, or this collection's own: same config) and writes DIR/collect.json (config, provenance):
  the Solo12 collection's check, with the results this one adds to collect.json ignored on resume."""
  from doi_jax import collect as solo12_collect
  ignore = runs.IGNORED_ON_RESUME + RESULT_KEYS
  meta = out / "collect.json"
  try:
    previous = json.loads(meta.read_text()) if meta.exists() and not force else None
  except (OSError, json.JSONDecodeError):
    previous = None  # the Solo12 check names the problem
  if isinstance(previous, dict):
    written = [name for name in DATA_FILES if (out / name).exists()]
    # A collection made before --expert-checkpoint existed used the last checkpoint.
    before = previous.get("expert_checkpoint", LEGACY_EXPERT_CHECKPOINT)
    if written and before != cfg.expert_checkpoint:
      rest = ignore + ("expert_checkpoint",)
      fill = {k: v for k, v in configs.to_dict(type(cfg)()).items() if k not in previous}
      if not runs.config_diff(runs.comparable(configs.to_dict(cfg), rest), runs.comparable({**fill, **previous}, rest)):
        made = (f"made with --expert-checkpoint {before!r}; this command has {cfg.expert_checkpoint!r}"
                if "expert_checkpoint" in previous else
                "made with the last PPO checkpoint as the expert (before --expert-checkpoint existed); "
                f"--expert-checkpoint is {cfg.expert_checkpoint!r}")
        raise UserError(f"{str(out)!r} holds {' and '.join(written)} {made}. Pass --expert-checkpoint {before} to "
                        f"continue it, or, for another "
                        f"expert from the same PPO run without training again, collect into a new --out with "
                        f"--ppo-checkpoint {str(out / 'training')!r} (--force would delete the PPO run too)")
    else:
      # The same expert rule, or nothing made from the expert yet (a PPO run alone, e.g. carried from another
      # machine: the expert is chosen anew and collect.json rewritten with this config).
      ignore += ("expert_checkpoint",)
  solo12_collect.prepare_out(out, cfg, force, ignore=ignore)


def check_ppo_checkpoint(cfg: D4RLCollectConfig) -> Path | None:
  """With `ppo_checkpoint`: the finished PPO folder, after checking its env, networks and heading against the
  config."""
  if not cfg.ppo_checkpoint:
    return None
  opt = f"--ppo-checkpoint {cfg.ppo_checkpoint!r}"
  src = check_training_folder(cfg, cfg.ppo_checkpoint, opt)
  if not same_heading(trained_heading(src), cfg.heading_deg):
    raise UserError(f"{opt}: its expert was rewarded for heading {trained_heading(src)!r} deg, this collection's "
                    f"--heading-deg is {cfg.heading_deg!r} (pass the same --heading-deg, or add it with "
                    "--extra-experts)")
  return src


def heading_settings(cfg: D4RLCollectConfig) -> dict:
  """The env settings that change what the expert learns, recorded with its PPO run ({} for gym's +x)."""
  return {"heading_deg": float(cfg.heading_deg)} if cfg.heading_deg else {}


def same_heading(a: float, b: float) -> bool:
  return abs((a - b + 180.0) % 360.0 - 180.0) < 1e-6


def trained_heading(training: Path) -> float:
  """The heading (deg) the PPO run in `training` was rewarded for: its done.json's env_settings, else (a run made
  before they were recorded) its collection's collect.json; 0 (gym's +x) when neither names one."""
  training = Path(training)
  for path, get in ((training / "done.json", lambda d: d.get("env_settings", {})),
                    (training.parent / "collect.json", lambda d: d)):
    try:
      record = get(json.loads(path.read_text()))
      if "heading_deg" in record:
        return float(record["heading_deg"])
    except (OSError, json.JSONDecodeError, TypeError, ValueError, AttributeError):
      continue
  return 0.0


def check_training_folder(cfg: D4RLCollectConfig, folder: str, opt: str) -> Path:
  """A finished PPO run's training/ folder (`opt` names the option in errors), checked against the config's env and
  networks."""
  src = Path(folder).expanduser()
  if not src.is_dir():
    raise UserError(f"{opt}: not a folder (give the training/ folder of an earlier D4RL collection)")
  if not (src / "done.json").is_file() and (src / "training" / "done.json").is_file():
    raise UserError(f"{opt}: a collection folder; give its PPO run, {src / 'training'}")
  if not (src / "done.json").is_file():
    raise UserError(f"{opt}: {src / 'done.json'} missing — not a finished PPO run (the training/ folder of a "
                    "`doi collect --recipe ...` output)")
  try:
    done = json.loads((src / "done.json").read_text())
    trained = done["ppo"]
  except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
    raise UserError(f"{opt}: {src / 'done.json'} is unreadable ({e})")
  if done.get("env") != cfg.env:
    raise UserError(f"{opt}: its expert was trained on env {done.get('env')!r}, this collection's --env is {cfg.env!r}")
  mine = configs.to_dict(cfg.ppo)
  for key in ("policy_hidden_sizes", "value_hidden_sizes", "normalize_observations"):
    if trained.get(key) != mine[key]:
      raise UserError(f"{opt}: its networks do not match this config's: ppo.{key} is {trained.get(key)} there, "
                      f"{mine[key]} here (pass the same --config or --ppo.{key.replace('_', '-')})")
  if not ppo_expert.policy_steps(src):
    raise UserError(f"{opt}: {src / 'policies'} holds no policy checkpoints")
  return src


def check_extra_experts(cfg: D4RLCollectConfig, out, src: Path | None) -> D4RLCollectConfig:
  """The config with --extra-experts resolved to absolute paths, each a finished run on the env with the config's
  networks, none twice and none this collection's own expert."""
  if not cfg.extra_experts:
    return cfg
  own = {(Path(out) / "training").resolve(), *([src.resolve()] if src is not None else [])}
  seen: dict[Path, str] = {}
  for folder in cfg.extra_experts:
    opt = f"--extra-experts {folder!r}"
    path = check_training_folder(cfg, folder, opt).resolve()
    if path in own:
      raise UserError(f"{opt}: this is the collection's own expert (its D_E); an extra expert must be another run")
    if path in seen:
      raise UserError(f"{opt}: the same run as {seen[path]!r}; give each extra expert once")
    seen[path] = folder
  return dataclasses.replace(cfg, extra_experts=tuple(str(p) for p in seen))


def load_extra_experts(cfg: D4RLCollectConfig, obs_size: int, action_size: int) -> tuple[list, list[dict]]:
  """--extra-experts (checked by check_extra_experts): each run's expert checkpoint (stacked, leaves [1, ...]) and
  its record."""
  stacks, records = [], []
  for j, folder in enumerate(cfg.extra_experts):
    src = Path(folder)
    done = json.loads((src / "done.json").read_text())
    trained = configs.from_dict(PPOConfig, done["ppo"])
    step = recorded_expert(src, done)
    stacks.append(ppo_expert.load_policies(src, trained, obs_size, action_size, [step]))
    records.append({"source": j + 1, "checkpoint": step, "heading_deg": trained_heading(src)})
  return stacks, records


def known_checkpoints(cfg: D4RLCollectConfig, out: Path, src: Path | None) -> tuple[list[int], str]:
  """The env steps of the PPO checkpoints the expert is chosen from, and where they come from (for messages): the
  finished run's (--ppo-checkpoint, or DIR/training's), else the ones the config's PPO run will save."""
  for folder, where in ((src, f"--ppo-checkpoint {cfg.ppo_checkpoint!r}"), (out / "training", str(out / "training"))):
    if folder is not None and (folder / "done.json").is_file():
      try:
        return [int(x) for x in json.loads((folder / "done.json").read_text())["checkpoints"]], where
      except (OSError, ValueError, KeyError, TypeError):
        pass
  plan = ppo_expert.planned_steps(cfg.ppo)
  every = plan["steps_per_segment"] // plan["checkpoints_per_segment"]
  return list(range(0, plan["total"] + 1, every)), "the PPO run this config trains (--ppo.* settings)"


def recorded_expert(training: Path, done: dict) -> int:
  """The expert checkpoint of the collection that `training` belongs to (its collect.json's results), or the run's
  last checkpoint when that collection recorded none (not finished, or a PPO run alone)."""
  try:
    step = int(json.loads((training.parent / "collect.json").read_text())["results"]["expert"]["checkpoint"])
  except (OSError, ValueError, KeyError, TypeError):
    return int(done["checkpoints"][-1])
  return step if step in done["checkpoints"] else int(done["checkpoints"][-1])


# --- the collection ---------------------------------------------------------------------------------------------

_CHUNK_FNS: dict = {}


def _chunk_fn(env, cfg: D4RLCollectConfig):
  """The compiled rollout of this env/shape, shared by every collection in the process."""
  from doi_jax.collection import rollout
  p = cfg.ppo
  key = (cfg.env, cfg.episode_length, p.policy_hidden_sizes, p.value_hidden_sizes, p.normalize_observations)
  if key not in _CHUNK_FNS:
    act = ppo_expert.make_act(p, env.observation_size, env.action_size)
    _CHUNK_FNS[key] = rollout.make_chunk_fn(env, act, cfg.episode_length)
  return _CHUNK_FNS[key]


def _evaluation(training: Path, chunk_fn, stack, steps: list[int], cfg: D4RLCollectConfig) -> dict:
  """training/evaluation.json (checkpoint and reference returns) if made with these settings, else made now."""
  from doi_jax.collection import rollout
  from doi_jax.fileio import write_json
  key = {"seed": cfg.seed, "eval_episodes": cfg.eval_episodes, "reference_episodes": cfg.reference_episodes,
         "deterministic": cfg.deterministic, "episode_length": cfg.episode_length, "collect_envs": cfg.collect_envs,
         "checkpoints": steps, **heading_settings(cfg)}
  path = training / "evaluation.json"
  if path.exists():
    try:
      cached = json.loads(path.read_text())
      if cached.get("key") == key:
        return cached
    except (OSError, json.JSONDecodeError):
      pass
  ev = rollout.evaluate(chunk_fn, stack, len(steps), eval_episodes=cfg.eval_episodes,
                        reference_episodes=cfg.reference_episodes, deterministic=cfg.deterministic,
                        num_windows=cfg.collect_envs, seed=cfg.seed, stream=STREAM_EVAL)
  ev = {"key": key, **ev}
  write_json(path, ev)
  return ev


def _expert_reference(training: Path, ev: dict, chunk_fn, stack, steps: list[int], expert: int,
                      cfg: D4RLCollectConfig) -> dict:
  """The expert's reference return: the evaluation's own (of the last checkpoint) when the expert is the last,
  else `reference_episodes` fresh episodes of the expert checkpoint, kept in evaluation.json under "experts"."""
  from doi_jax.collection import rollout
  from doi_jax.fileio import write_json
  if expert == len(steps) - 1:
    return ev["expert"]
  kept = ev.setdefault("experts", {})
  if str(steps[expert]) not in kept:
    kept[str(steps[expert])] = rollout.evaluate_policy(
        chunk_fn, stack, expert, episodes=cfg.reference_episodes, deterministic=cfg.deterministic,
        num_windows=cfg.collect_envs, seed=cfg.seed, stream=STREAM_REFERENCE)
    write_json(training / "evaluation.json", ev)
  return kept[str(steps[expert])]


def _write(path: Path, specs: np.ndarray, stream: int, chunk_fn, stack, steps, cfg, attrs: dict, progress: bool,
           interrupt: Callable[[int], None] | None, own: int | None = None) -> None:
  from tqdm import tqdm
  from doi_jax.collection import rollout
  from doi_jax.dataset import DatasetWriter
  with DatasetWriter(path, attrs=attrs) as writer, tqdm(
      total=len(specs) * cfg.episode_length, desc=path.name, unit="row", disable=not progress,
      dynamic_ncols=True) as bar:
    for rows, spec in rollout.chunks(chunk_fn, stack, specs, cfg.collect_envs, cfg.seed, stream, interrupt):
      writer.append(rollout.dataset_rows(rows, spec, steps, own=own))
      bar.update(len(spec) * cfg.episode_length)


def collect(cfg: D4RLCollectConfig, out, force: bool = False, progress: bool = True, *,
            max_seconds: float = 0.0, interrupt: Callable[[int, int], None] | None = None) -> dict:
  """Trains the PPO expert (or reuses DIR/training or --ppo-checkpoint), evaluates its checkpoints and the reference
  policies, writes DIR/offline.hdf5 and DIR/expert.hdf5 and the results into DIR/collect.json; returns them.

  `max_seconds` > 0: training stops between segments before it would pass (OutOfTime; the same call resumes).
  `interrupt(file, chunk)` simulates a kill while a file is written (tests)."""
  validate_config(cfg)
  src = check_ppo_checkpoint(cfg)
  cfg = check_extra_experts(cfg, out, src)
  steps_known, where = known_checkpoints(cfg, Path(out), src)
  if cfg.expert_checkpoint not in EXPERT_RULES:  # a named step: refused before anything is trained or written
    pick_expert([0.0] * len(steps_known), steps_known, cfg.expert_checkpoint, where=where)
  t0 = time.time()
  import envs
  from doi_jax.fileio import write_json
  log = (lambda s: print(f"[{cfg.env} {time.time() - t0:7.1f}s] {s}", file=sys.stderr, flush=True)) if progress \
      else (lambda s: None)
  env = envs.make(cfg.env, **env_overrides(cfg))
  out = Path(out)
  prepare_out(out, cfg, force)
  training = out / "training"
  if src is not None and not (training / "done.json").exists():
    tmp = out / ".training.copy.tmp"  # copied under a temporary name, then renamed: never half a run
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    shutil.rmtree(training, ignore_errors=True)
    os.replace(tmp, training)
  deadline = t0 + max_seconds if max_seconds > 0 else None
  done = ppo_expert.train(env, cfg.env, cfg.ppo, training, cfg.episode_length, deadline=deadline, log=log,
                          env_settings=heading_settings(cfg))
  t_train = time.time() - t0
  steps = list(done["checkpoints"])
  trained = configs.from_dict(PPOConfig, done["ppo"])
  stack = ppo_expert.load_policies(training, trained, env.observation_size, env.action_size, steps)
  chunk_fn = _chunk_fn(env, cfg)
  log(f"evaluating {len(steps)} PPO checkpoints and the reference policies")
  ev = _evaluation(training, chunk_fn, stack, steps, cfg)
  returns = [c["mean"] for c in ev["checkpoints"]]
  expert = pick_expert(returns, steps, cfg.expert_checkpoint, where=where)
  ev_expert = _expert_reference(training, ev, chunk_fn, stack, steps, expert, cfg)
  r_random, r_expert = ev["random"]["mean"], ev_expert["mean"]
  log(f"expert: checkpoint {steps[expert]:,} (--expert-checkpoint {cfg.expert_checkpoint}), return {r_expert:.1f} "
      f"over {ev_expert['episodes']} episodes")
  warnings = []
  if r_expert <= r_random:
    warnings.append(f"the expert (checkpoint {steps[expert]}) returns {r_expert:.2f}, not more than the random "
                    f"policy's {r_random:.2f}: normalised scores against it have no meaning")
    print(f"{PROG}: warning: {warnings[-1]}", file=sys.stderr, flush=True)
  medium = pick_medium(returns, r_expert, cfg.medium_fraction, expert)
  reference = {"random": r_random, "expert": r_expert}
  extra_stacks, extras = load_extra_experts(cfg, env.observation_size, env.action_size)
  if extras:  # their policies follow this run's checkpoints in the stack the data are rolled out from
    import jax
    stack = jax.tree.map(lambda *x: np.concatenate(x), stack, *extra_stacks)
  specs = plan(cfg, medium, expert, extra=len(steps))
  row_steps = steps + [r["checkpoint"] for r in extras]
  t_eval = time.time() - t0 - t_train
  # The files' config: the trained networks' settings, and no path (a re-collection writes the same bytes).
  file_cfg = {**configs.to_dict(cfg), "ppo": done["ppo"]}
  file_cfg.pop("ppo_checkpoint")
  file_cfg["extra_experts"] = len(cfg.extra_experts)  # no paths: the attr extra_experts says what they are
  for which, (name, kind) in enumerate(zip(DATA_FILES, ("offline", "expert"))):
    if (out / name).exists():
      continue
    attrs = {"env": cfg.env, **envs.projection_attrs(cfg.env), "obs_names": envs.observation_names(cfg.env),
             "seed": cfg.seed, "kind": kind, "recipe": cfg.recipe, "episode_length": cfg.episode_length,
             "config": json.dumps(file_cfg, sort_keys=True), "ppo_checkpoints": steps,
             "medium_checkpoint": steps[medium], "expert_checkpoint": steps[expert],
             "deterministic": int(cfg.deterministic), "reference_returns": json.dumps(reference, sort_keys=True),
             **heading_settings(cfg),
             **({"extra_experts": json.dumps(extras, sort_keys=True)} if extras else {})}
    hook = None if interrupt is None else (lambda c, w=which: interrupt(w, c))
    _write(out / name, specs[kind], (STREAM_OFFLINE, STREAM_EXPERT)[which], chunk_fn, stack, row_steps, cfg, attrs,
           progress, hook, own=len(steps) if extras else None)
  # The files must pass the loaders' validation before the collection counts as done.
  from doi_jax.dataset import load_pair
  offline, expert_data = load_pair(out)
  is_exp = offline.infos["is_expert"].astype(bool)
  results = {
      "reference_returns": reference,
      "normalized_score": "100 * (R - reference_returns.random) / (reference_returns.expert - "
                          "reference_returns.random)",
      "reference_episodes": cfg.reference_episodes, "random_return_std": ev["random"]["std"],
      "expert_return_std": ev_expert["std"],
      "checkpoint_returns": {str(s): c["mean"] for s, c in zip(steps, ev["checkpoints"])},
      "medium": {"checkpoint": steps[medium], "return": returns[medium],
                 "fraction_of_expert": returns[medium] / r_expert if r_expert else None},
      "expert": {"checkpoint": steps[expert], "return": r_expert, "rule": cfg.expert_checkpoint,
                 "eval_return": returns[expert], "last_checkpoint_return": ev["expert"]["mean"]},
      "rows": {"offline": offline.num_rows, "offline_expert": int(is_exp.sum()),
               "expert": int(expert_data.observations.shape[0])},
      "extra_experts": [{**r, "from": f, "rows": int((offline.infos["source"] == r["source"]).sum())}
                        for r, f in zip(extras, cfg.extra_experts)],
      "ppo": {"trained_with": done["ppo"], "hyperparameter_source": ppo_expert.source_of(cfg.env, trained),
              "total_steps": done["total_steps"], "train_seconds": done["train_seconds"],
              "segments": done["segments"], "planned": ppo_expert.planned_steps(trained),
              "from": str(src) if src is not None else None},
      "seconds": {"train": t_train, "evaluate": t_eval, "total": time.time() - t0},
      "warnings": warnings,
  }
  record = json.loads((out / "collect.json").read_text())
  write_json(out / "collect.json", {**record, "results": results})
  return results


# --- entry points -----------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class D4RLCollectCommand:
  """The options of `doi collect --recipe ...` (`--config NAME` with `--env` picks the defaults of `cfg`)."""

  out: Annotated[str | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="(required)")] = None
  """Output folder: collect.json, training/, offline.hdf5, expert.hdf5. An unfinished collection resumes."""
  config: Literal[tuple(NAMED)] = "d4rl"  # type: ignore[valid-type]
  """Named config whose values (for --env) are the defaults of the fields below (`d4rl`: one GPU, Brax's PPO settings; `d4rl_smoke`: tests)."""
  force: bool = False
  """Delete this command's earlier outputs in DIR (collect.json, training/, the .hdf5 files) and start over."""
  progress: bool = True
  """Show progress (`--no-progress`: none)."""
  max_seconds: float = 0.0
  """Stop PPO training between segments before this many seconds pass (exit status 3; the same command continues); 0: no limit."""
  cfg: Annotated[D4RLCollectConfig, tyro.conf.arg(name="")] = D4RLCollectConfig()
  """Collection and PPO hyper-parameters."""

  def validate(self) -> None:
    if not self.out:
      raise UserError("--out DIR is required (the folder for offline.hdf5, expert.hdf5 and training/)")
    if self.max_seconds < 0:
      raise UserError(f"--max-seconds must be >= 0, got {self.max_seconds}")
    validate_config(self.cfg)


def _preparse(argv) -> argparse.Namespace:
  pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
  for opt in ("--env", "--recipe", "--config"):
    pre.add_argument(opt, default=None)
  return pre.parse_known_args(list(argv))[0]


def wants(argv) -> bool:
  """Whether a `doi collect` command line is a D4RL one: --recipe given, a D4RL --config or a D4RL --env."""
  a = _preparse(argv)
  return a.recipe is not None or a.config in NAMED or a.env in ENVS


def parse_command(argv: list[str]) -> D4RLCollectCommand:
  """The command line (not validated; SystemExit for --help or a malformed option)."""
  a = _preparse(argv)
  name = a.config or "d4rl"
  env = a.env
  if env is None:
    if not any(x in ("-h", "--help") for x in argv):
      raise UserError(f"--env NAME is required for a D4RL collection ({', '.join(ENVS)})")
    env = ENVS[0]
  base = named(name, env)
  return tyro.cli(D4RLCollectCommand, default=D4RLCollectCommand(config=name, cfg=base), args=list(argv), prog=PROG,
                  description=DESCRIPTION)


def collect_dataset(out, config: str | D4RLCollectConfig = "d4rl", *, force: bool = False, progress: bool = True,
                    max_seconds: float = 0.0, **overrides) -> dict:
  """`doi collect --recipe ...` from Python: `collect_dataset("data/w", "d4rl_smoke", env="walker2d", recipe="medium")`
  (a named config needs `env`; a D4RLCollectConfig is used as it is; other keywords override its fields, a dict for
  `ppo`). Returns the results written into DIR/collect.json."""
  if isinstance(config, str):
    if "env" not in overrides:
      raise UserError(f"env= is required with the named config {config!r} ({', '.join(ENVS)})")
    base = named(config, overrides["env"])
  elif isinstance(config, D4RLCollectConfig):
    base = config
  else:
    raise UserError(f"config must be a name ({', '.join(NAMED)}) or a D4RLCollectConfig, got {type(config).__name__}")
  cfg = configs.replace(base, overrides)
  validate_config(cfg)
  return collect(cfg, out, force=force, progress=progress, max_seconds=max_seconds)


def main(argv: list[str]) -> int:
  try:
    cmd = parse_command(argv)
  except SystemExit as e:  # --help, or tyro's own usage error
    return int(e.code or 0)
  cmd.validate()
  try:
    res = collect(cmd.cfg, cmd.out, force=cmd.force, progress=cmd.progress, max_seconds=cmd.max_seconds)
  except OutOfTime as e:
    print(f"{PROG}: {e}", file=sys.stderr)
    return EXIT_OUT_OF_TIME
  ref = res["reference_returns"]
  extras = "".join(f", {e['rows']} from extra expert {e['source']}" for e in res.get("extra_experts", []))
  extra = "".join(f" {a}" for a in env_train_args(cmd.cfg.env))
  print(f"{PROG}: {cmd.cfg.env} {cmd.cfg.recipe}: wrote {cmd.out}/offline.hdf5 ({res['rows']['offline']} rows, "
        f"{res['rows']['offline_expert']} expert{extras}) and {cmd.out}/expert.hdf5 ({res['rows']['expert']} rows) in "
        f"{res['seconds']['total']:.0f} s (training {res['seconds']['train']:.0f} s); returns: random "
        f"{ref['random']:.1f}, medium {res['medium']['return']:.1f}, expert {ref['expert']:.1f} (checkpoint "
        f"{res['expert']['checkpoint']:,}, --expert-checkpoint {res['expert']['rule']})\n"
        f"next: doi train --data {cmd.out} --config d4rl{extra} --out RUN --epsilon 0 0.5 1 2 4   "
        f"(on 2 CPU cores: --config d4rl_cpu)")
  return 0


# --- benchmark: our collector's PPO rate against bare brax ppo.train --------------------------------------------

def _bench_inputs(folder, epochs: int):
  """The finished collection in `folder`: (its config, its results, the PPO run's done.json and metrics records)."""
  if epochs < 1:
    raise UserError(f"--epochs must be at least 1, got {epochs}")
  folder = Path(folder)
  for need in (folder / "collect.json", folder / "training" / "done.json", folder / "training" / "metrics.jsonl"):
    if not need.is_file():
      raise UserError(f"--bench {folder}: no {need.relative_to(folder)} there; give the folder of a finished "
                      "`doi collect --env NAME --recipe mixture` that trained its PPO expert")
  meta = json.loads((folder / "collect.json").read_text())
  if "results" not in meta:
    raise UserError(f"{folder}: not a finished collection (collect.json has no results)")
  res = meta.pop("results")
  cfg = configs.from_dict(D4RLCollectConfig, runs.comparable(meta))
  done = json.loads((folder / "training" / "done.json").read_text())
  records = [json.loads(line) for line in (folder / "training" / "metrics.jsonl").read_text().splitlines()]
  return cfg, res, done, records


BENCH_RUNS = ("ours", "bare")


def bench_one(folder, which: str, epochs: int = 2) -> dict:
  """One timed run, in this process, of our trainer (`which="ours"`, `ppo_expert.our_ppo_rate` into a temporary
  folder) or bare `brax.training.agents.ppo.train` (`"bare"`, `ppo_expert.bare_ppo_rate`) on the env and PPO
  settings of the collection in `folder`, for `epochs` of its checkpoint intervals, with JAX's persistent
  compilation cache switched off (so that the run compiles its programs itself). Returns that run's ours_now_* or
  bare_* figures."""
  import envs
  import jax
  import tempfile
  from jax.experimental.compilation_cache import compilation_cache
  if which not in BENCH_RUNS:
    raise UserError(f"--only: {which!r} is not one of {', '.join(BENCH_RUNS)}")
  cfg, _, done, _ = _bench_inputs(folder, epochs)
  trained = configs.from_dict(PPOConfig, done["ppo"])
  env = envs.make(cfg.env, **env_overrides(cfg))
  cache_was = jax.config.jax_enable_compilation_cache
  jax.config.update("jax_enable_compilation_cache", False)
  compilation_cache.reset_cache()  # the cache may have been looked at already in this process
  try:
    if which == "bare":
      return ppo_expert.bare_ppo_rate(env, trained, cfg.episode_length, epochs=epochs)
    with tempfile.TemporaryDirectory(prefix="doi-bench-") as tmp:
      return ppo_expert.our_ppo_rate(env, cfg.env, trained, cfg.episode_length, Path(tmp) / "training",
                                     epochs=epochs)
  finally:
    jax.config.update("jax_enable_compilation_cache", cache_was)
    compilation_cache.reset_cache()


def _bench_child(folder, which: str, epochs: int) -> dict:
  """bench_one in a fresh Python process (`python -m doi_jax.collection.d4rl --bench DIR --only WHICH`): nothing
  compiled or cached by an earlier run is there."""
  import subprocess
  import tempfile
  with tempfile.TemporaryDirectory(prefix="doi-bench-") as tmp:
    out = Path(tmp) / f"{which}.json"
    cmd = [sys.executable, "-m", "doi_jax.collection.d4rl", "--bench", str(folder), "--only", which,
           "--epochs", str(epochs), "--json", str(out)]
    done = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if done.returncode != 0 or not out.is_file():
      tail = "\n".join(done.stdout.splitlines()[-20:])
      raise RuntimeError(f"the benchmark's {which} run failed (exit {done.returncode}): {' '.join(cmd)}\n{tail}")
    return json.loads(out.read_text())


def benchmark(folder, epochs: int = 2, rounds: int = 2, isolate: bool = True,
              log: Callable[[str], None] | None = None) -> dict:
  """Env steps per second of the finished collection in `folder` (its PPO run and the whole collection) next to
  `brax.training.agents.ppo.train` called directly on the same env with the same settings, timed now on this
  machine.

  Each timed run (`bench_one`: our trainer, `ppo_expert.our_ppo_rate`, or bare ppo.train, `epochs` checkpoint
  intervals of our segments' size, the same ppo.train arguments, no persistent compilation cache) goes in a fresh
  process of its own (isolate=True), so neither run finds what the other compiled: in one process the second run
  reuses JAX's and XLA's in-memory caches (on an H200, Ant: ours first 81.6 s, bare second 39.5 s for the same
  steps at the same steady rate). `rounds` rounds alternate the order (ours then bare, bare then ours, ...) so
  that what the machine does over time (clocks, file caches) falls on both alike; the figures are the medians
  over rounds, each round's are kept under "rounds". isolate=False runs them in this process, ours first. `log`
  (e.g. print) gets a line as each run starts and ends.

  ours_steady_sps: median of brax's own training/sps over the recorded run's checkpoint intervals, each segment's
  first (which includes compilation) left out; ours_train_sps: PPO env steps / PPO wall time (compilation, segment
  restarts, checkpoint files included); ours_collection_sps: PPO env steps / the whole collection's time (plus
  the evaluation and writing the files); these come from the recorded run, which may have used another card.
  ours_now_* and bare_*: the runs now (steady: the last interval's training/sps; wall: the run's time,
  compilation included; medians over rounds, while ours_now_sps and bare_sps, every interval's rate, are the first
  round's). The comparison is the same-run ratios: ratio_same_run_steady (steady rates, ours / bare)
  and ratio_same_run_wall (bare wall time / ours)."""
  if rounds < 1:
    raise UserError(f"--rounds must be at least 1, got {rounds}")
  cfg, res, done, records = _bench_inputs(folder, epochs)
  firsts = {min(r["step"] for r in records if r["segment"] == k) for k in {r["segment"] for r in records}}
  steady = [r["training/sps"] for r in records if r["step"] not in firsts] or [r["training/sps"] for r in records]
  collection_s = done["train_seconds"] + res["seconds"]["total"] - res["seconds"]["train"]
  run = (lambda which: _bench_child(folder, which, epochs)) if isolate else (
      lambda which: bench_one(folder, which, epochs))
  per_round = []
  for k in range(rounds):
    order = BENCH_RUNS if k % 2 == 0 else BENCH_RUNS[::-1]
    got = {}
    for which in order:
      if log:
        log(f"[bench] round {k + 1}/{rounds}: {which} ({'a fresh process' if isolate else 'this process'})")
      t0 = time.time()
      got.update(run(which))
      if log:
        log(f"[bench] round {k + 1}/{rounds}: {which} done in {time.time() - t0:.1f} s")
    got["order"] = list(order)
    got["ratio_steady"] = got["ours_now_steady_sps"] / got["bare_steady_sps"]
    got["ratio_wall"] = got["bare_wall_s"] / got["ours_now_wall_s"]
    per_round.append(got)
  med = lambda key: float(np.median([r[key] for r in per_round]))
  first = per_round[0]
  out = {"env": cfg.env, "ours_steady_sps": float(np.median(steady)),
         "ours_train_sps": done["total_steps"] / done["train_seconds"],
         "ours_collection_sps": done["total_steps"] / collection_s, "ours_steps": done["total_steps"],
         "ours_train_s": done["train_seconds"], "ours_collection_s": collection_s, "persistent_cache": False,
         "isolated": bool(isolate), "rounds": per_round,
         "ours_now_sps": first["ours_now_sps"], "bare_sps": first["bare_sps"],
         "ours_now_steps": first["ours_now_steps"], "bare_steps": first["bare_steps"],
         **{k: med(k) for k in ("ours_now_steady_sps", "ours_now_wall_s", "bare_steady_sps", "bare_wall_s")}}
  out["ratio_same_run_steady"] = out["ours_now_steady_sps"] / out["bare_steady_sps"]
  out["ratio_same_run_wall"] = out["bare_wall_s"] / out["ours_now_wall_s"]
  out["ratio_steady"] = out["ours_steady_sps"] / out["bare_steady_sps"]
  out["ratio_train"] = out["ours_train_sps"] / out["bare_steady_sps"]
  out["ratio_collection"] = out["ours_collection_sps"] / out["bare_steady_sps"]
  return out


if __name__ == "__main__":
  _p = argparse.ArgumentParser(description="benchmark a finished D4RL collection's PPO against bare brax ppo.train")
  _p.add_argument("--bench", required=True, metavar="DIR", help="a finished collection folder (the one that trained)")
  _p.add_argument("--epochs", type=int, default=2, help="checkpoint intervals of each timed run")
  _p.add_argument("--rounds", type=int, default=None,
                  help="rounds of both runs, the order alternating (ours first, then bare first, ...); medians "
                       "(default 2)")
  _p.add_argument("--same-process", action="store_true",
                  help="time both runs in this process (the second then reuses in-memory caches)")
  _p.add_argument("--only", choices=BENCH_RUNS, default=None,
                  help="time one run in this process and write its figures (what each fresh process does)")
  _p.add_argument("--json", default=None, help="also write the numbers to this JSON file")
  _a = _p.parse_args()
  if _a.only and (_a.rounds is not None or _a.same_process):
    _p.error("--only times one run in this process: --rounds and --same-process do not apply to it")
  from doi_jax.fileio import write_json
  try:
    if _a.only:
      _r = bench_one(_a.bench, _a.only, _a.epochs)
    else:
      _r = benchmark(_a.bench, _a.epochs, rounds=2 if _a.rounds is None else _a.rounds, isolate=not _a.same_process,
                     log=lambda m: print(m, file=sys.stderr, flush=True))
  except (UserError, RuntimeError) as _e:
    raise SystemExit(f"d4rl --bench: error: {_e}") from None
  if _a.only:
    _w = _r.get("ours_now_wall_s", _r.get("bare_wall_s"))
    print(f"BENCH {_a.only}: {_w:.1f} s")
  else:
    for _k, _x in enumerate(_r["rounds"]):
      print(f"BENCH {_r['env']} round {_k + 1} ({' then '.join(_x['order'])}, each in "
            f"{'a fresh process' if _r['isolated'] else 'this process'}): ours steady {_x['ours_now_steady_sps']:,.0f} "
            f"env steps/s, {_x['ours_now_wall_s']:.1f} s | bare steady {_x['bare_steady_sps']:,.0f}, "
            f"{_x['bare_wall_s']:.1f} s | ratio steady {_x['ratio_steady']:.3f}, wall {_x['ratio_wall']:.3f}")
    print(f"BENCH {_r['env']} (median of {len(_r['rounds'])} rounds, {_r['ours_now_steps']:,} env steps each run): ours "
          f"steady {_r['ours_now_steady_sps']:,.0f} env steps/s, {_r['ours_now_wall_s']:.1f} s | bare ppo.train steady "
          f"{_r['bare_steady_sps']:,.0f}, {_r['bare_wall_s']:.1f} s | ratio ours/bare: steady "
          f"{_r['ratio_same_run_steady']:.3f}, wall {_r['ratio_same_run_wall']:.3f}")
    print(f"BENCH {_r['env']} (the recorded run): ours (brax ppo.train in segments) steady {_r['ours_steady_sps']:,.0f} env steps/s, "
          f"training end to end {_r['ours_train_sps']:,.0f}, whole collection {_r['ours_collection_sps']:,.0f} | bare "
          f"ppo.train steady {_r['bare_steady_sps']:,.0f} (first interval {_r['bare_sps'][0]:,.0f}) | ratio ours/bare: "
          f"steady {_r['ratio_steady']:.3f}, training {_r['ratio_train']:.3f}, collection {_r['ratio_collection']:.3f}")
  if _a.json:
    write_json(_a.json, _r)
