"""`doi collect`: train the DOMINO diverse trainer, then write the offline and expert datasets.

    doi collect --config default --out data/default [--force] [--domino.num-iterations 10 ...]
    doi collect --env walker2d --recipe mixture --out data/walker2d-mixture   # D4RL envs: doi_jax/collection/d4rl.py

    import doi_jax                                 # from Python (the module itself is callable):
    doi_jax.collect("data/mine", "default", offline_episodes=80, domino={"num_iterations": 20})

DIR/ gets collect.json (the resolved config's fields, plus `provenance`: package version, git
commit, JAX, devices; a resumed collection ignores it), training/ (orbax checkpoints,
metrics.jsonl, tb/), offline.hdf5 and expert.hdf5 (the D4RL layout of doi_jax/dataset.py, written
through `DatasetWriter`). With `domino_checkpoints`, training/ is a copy of a finished training folder.

Offline data (the DOI paper's Supplementary C): a mixture over the training checkpoints in order
(1/2, 1/4, 1/8, 1/16, 1/32, 1/32 of the non-expert rows), all skills of each, stochastic actions,
plus 1/160 of the rows from the expert. Expert = the deterministic target skill 0 of the last
checkpoint (`expert_skill` picks another). Fixed command (1, 0, 0), domain randomisation on.

Rows are produced in *windows* of `episode_length` steps: every window starts from a fresh reset;
an episode that terminates inside a window is followed by a new one (auto-reset), and the last
row of a window is flagged a time-out (the window cut it). Windows are rolled out `collect_envs`
at a time, one jitted `lax.scan` and one host transfer per chunk, and streamed to disk. Every
chunk's key is derived from (seed, file, chunk index), so a re-run after an interruption rewrites
the same bytes: training resumes from its latest checkpoint, an unfinished file is rewritten.
Observations are stored without the skill one-hot.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
import types
from pathlib import Path
from typing import Annotated, Callable, Literal

import numpy as np
import tyro

from doi_jax import configs, runs
from doi_jax.domino.config import NAMED, CollectConfig
from doi_jax.errors import UserError

PROG = "doi collect"
DESCRIPTION = ("Write DIR/offline.hdf5 (a mixture over the checkpoints of a DOMINO diverse trainer: skill-"
               "conditioned PPO + successor-feature repulsion) and DIR/expert.hdf5. By default the episodes are drawn "
               "from the shipped solo12_cpu checkpoints (seconds); with --domino-checkpoints '' (as in the `paper` "
               "config) it trains DOMINO first. --config NAME picks the defaults of the fields below (shown for the "
               "chosen one); any field overrides them. The same command again resumes. D4RL envs (walker2d, "
               "halfcheetah, ant): `doi collect --env NAME --recipe random|medium|expert|mixture --out DIR` (options: "
               "`doi collect --recipe mixture --env NAME --help`).")
DATA_FILES = ("offline.hdf5", "expert.hdf5")
OFFLINE_FILE, EXPERT_FILE = 0, 1


def _named():
  return NAMED


@dataclasses.dataclass(frozen=True)
class CollectCommand:
  """The options of `doi collect` (`--config NAME` picks the defaults of `cfg`; see doi_jax/configs.py)."""

  out: Annotated[str | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="(required)")] = None
  """Output folder: collect.json, training/, offline.hdf5, expert.hdf5. An unfinished collection resumes."""
  config: Literal[tuple(NAMED)] = "default"  # type: ignore[valid-type]
  """Named config whose values are the defaults of the fields below (`default`: 2 CPU cores; `paper`: the paper's scale on a GPU; `smoke`: tests)."""
  force: bool = False
  """Delete this command's earlier outputs in DIR (collect.json, training/, the .hdf5 files) and start over."""
  progress: bool = True
  """Show progress bars (`--no-progress`: none)."""
  cfg: Annotated[CollectConfig, tyro.conf.arg(name="")] = NAMED["default"]
  """Collection and DOMINO hyper-parameters."""

  def validate(self) -> None:
    """UserError naming the first missing option or bad field."""
    if not self.out:
      raise UserError("--out DIR is required (the folder for offline.hdf5, expert.hdf5 and training/)")
    validate_config(self.cfg)


# --- planning the windows ----------------------------------------------------------------------------

def split_counts(total: int, shares) -> list[int]:
  """Integer counts summing to `total`, proportional to `shares` (largest remainder)."""
  shares = np.asarray(shares, float)
  exact = total * shares / shares.sum()
  counts = np.floor(exact).astype(int)
  for i in np.argsort(-(exact - counts), kind="stable")[: total - counts.sum()]:
    counts[i] += 1
  return counts.tolist()


def plan(cfg) -> dict[str, np.ndarray]:
  """Per-window specs of both files: {'offline'|'expert': int array [W, 3] of (checkpoint index,
  skill, is_expert)}. Offline windows: checkpoint segments in order, skills cycling inside each,
  expert windows last."""
  d = cfg.domino
  n_ckpt = len(d.checkpoint_iters)
  n_exp = int(round(cfg.offline_episodes * cfg.expert_fraction))
  if cfg.expert_fraction > 0:
    n_exp = max(n_exp, 1)
  counts = split_counts(cfg.offline_episodes - n_exp, cfg.mixture)
  rows = []
  for c, n in enumerate(counts):
    rows += [(c, w % d.num_skills, 0) for w in range(n)]
  rows += [(n_ckpt - 1, cfg.expert_skill, 1)] * n_exp
  expert = [(n_ckpt - 1, cfg.expert_skill, 1)] * cfg.expert_episodes
  return {"offline": np.asarray(rows, np.int64).reshape(-1, 3), "expert": np.asarray(expert, np.int64).reshape(-1, 3)}


SHIPPED_DIR = Path(__file__).resolve().parent / "checkpoints"


def shipped_sets() -> list[str]:
  """Names of the DOMINO checkpoint sets shipped with the package (doi_jax/checkpoints/<name>/)."""
  return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "done.json").is_file()) if SHIPPED_DIR.is_dir() else []


def resolve_checkpoints(spec: str) -> Path:
  """The DOMINO training folder named by `domino_checkpoints`: a shipped set's name or a path."""
  shipped = SHIPPED_DIR / spec
  if "/" not in spec and (shipped / "done.json").is_file():
    return shipped
  path = Path(spec).expanduser()
  if not path.is_dir():
    raise UserError(f"--domino-checkpoints {spec!r}: neither a shipped set (known: {', '.join(shipped_sets()) or 'none'})"
                    " nor a folder")
  if not (path / "done.json").is_file():
    raise UserError(f"--domino-checkpoints {spec!r}: {path / 'done.json'} missing — not a finished DOMINO training "
                    "folder (the training/ folder of a `doi collect` output)")
  return path


def check_checkpoints(cfg) -> Path | None:
  """With `domino_checkpoints`: the folder, after checking that it holds every checkpoint of the mixture."""
  if not cfg.domino_checkpoints:
    return None
  src = resolve_checkpoints(cfg.domino_checkpoints)
  have = {int(p.name) for p in (src / "policies").iterdir() if p.name.isdigit()} if (src / "policies").is_dir() else set()
  missing = [i for i in cfg.domino.checkpoint_iters if i not in have]
  if missing:
    raise UserError(f"--domino-checkpoints {cfg.domino_checkpoints!r}: {src / 'policies'} lacks iterations {missing} "
                    f"of domino.checkpoint_iters (it has {sorted(have)}; pick {len(cfg.mixture)} of those with "
                    "--domino.checkpoint-iters, one per mixture share)")
  return src


# The DominoConfig fields that the saved policies depend on (their parameter shapes and how they act).
POLICY_FIELDS = ("hidden_sizes", "activation", "action_dist", "num_skills", "obs_clip")


def folder_networks(src: Path) -> dict | None:
  """The policy fields (POLICY_FIELDS) of the DOMINO run that wrote the training folder `src`, from the collect.json
  beside it (a shipped set's own, or that of the collection holding `src`); None where neither records them."""
  for meta in (src / "collect.json", src.parent / "collect.json"):
    try:
      record = json.loads(meta.read_text())
    except (OSError, json.JSONDecodeError):
      continue
    domino = record.get("domino") if isinstance(record, dict) else None
    if isinstance(domino, dict) and all(f in domino for f in POLICY_FIELDS):
      return {f: domino[f] for f in POLICY_FIELDS}
  return None


def adopt_folder_networks(cfg, src: Path, log: Callable[[str], None] = print):
  """`cfg` with the policy fields of the checkpoints in `src` where that folder records them: the networks are
  fixed by the checkpoints, so `--domino-checkpoints` works from any config. Says which fields changed."""
  fields = folder_networks(src)
  if not fields:
    return cfg
  adopted = configs.replace(cfg.domino, fields)   # JSON lists become the fields' tuples, as on the command line
  changed = [f for f in POLICY_FIELDS if getattr(adopted, f) != getattr(cfg.domino, f)]
  if not changed:
    return cfg
  log(f"{PROG}: --domino-checkpoints {cfg.domino_checkpoints}: using the networks its policies were trained with "
      f"({', '.join(f'domino.{f}={getattr(adopted, f)}' for f in changed)})")
  return dataclasses.replace(cfg, domino=adopted)


def validate_config(cfg) -> None:
  d = cfg.domino
  if len(cfg.mixture) != len(d.checkpoint_iters):
    raise UserError(f"mixture has {len(cfg.mixture)} shares but domino.checkpoint_iters has "
                    f"{len(d.checkpoint_iters)} checkpoints; give one share per checkpoint")
  if any(s < 0 for s in cfg.mixture) or sum(cfg.mixture) <= 0:
    raise UserError(f"mixture shares must be ≥ 0 and not all 0, got {cfg.mixture}")
  if list(d.checkpoint_iters) != sorted(set(d.checkpoint_iters)):
    raise UserError(f"domino.checkpoint_iters must be strictly increasing, got {d.checkpoint_iters}")
  if not 0 <= cfg.expert_fraction < 1:
    raise UserError(f"expert_fraction must be in [0, 1), got {cfg.expert_fraction}")
  for name in ("offline_episodes", "expert_episodes", "collect_envs", "episode_length"):
    if getattr(cfg, name) < 1:
      raise UserError(f"{name} must be ≥ 1, got {getattr(cfg, name)}")
  if d.num_iterations < 1:
    raise UserError(f"domino.num_iterations must be ≥ 1, got {d.num_iterations}")
  if not 0 <= cfg.expert_skill < d.num_skills:
    raise UserError(f"--expert-skill {cfg.expert_skill}: the skills are 0 … {d.num_skills - 1} (domino.num_skills "
                    f"{d.num_skills})")


# --- the rollout of one chunk -----------------------------------------------------------------------

def make_chunk_fn(env, policy, episode_length: int):
  """A jitted `(stacked_actor, stacked_norm, spec [W, 3], key) -> rows` (time-major `[T, W, ...]`).

  The actor parameters of all checkpoints are stacked on a leading axis: every env evaluates
  all C policies and keeps its own checkpoint's action (C small MLPs are cheap next to the
  physics, and one compiled function serves every chunk of both files).
  """
  import jax
  import jax.numpy as jnp
  from doi_jax.domino import networks
  from doi_jax.domino.trainer import init_env_carry, step_autoreset

  def chunk(actors, norms, spec, key):
    ckpt, skill, det = spec[:, 0], spec[:, 1], spec[:, 2].astype(jnp.float32)
    W = spec.shape[0]
    k_env, k_roll = jax.random.split(key)
    carry = init_env_carry(env, k_env, W)

    def step(carry, k):
      obs = carry.state.obs
      mean, log_std = jax.vmap(lambda a, n: policy.dist(a, n, obs, skill))(actors, norms)     # [C, W, A]
      mean, log_std = mean[ckpt, jnp.arange(W)], log_std[ckpt, jnp.arange(W)]
      # The expert acts deterministically (squash of the mean); the mixture samples.
      u = mean + (1.0 - det)[:, None] * jnp.exp(log_std) * jax.random.normal(k, mean.shape)
      action = networks.squash(u, policy.action_dist)
      info = carry.state.info
      row = dict(observations=obs, actions=action, base_height=info["base_height"], qpos=info["qpos"],
                 qvel=info["qvel"])
      carry, tr = step_autoreset(env, carry, action)
      row.update(next_observations=tr["next_obs"], rewards=tr["reward"], done=tr["done"],
                 truncation=tr["truncation"])
      return carry, row

    _, rows = jax.lax.scan(step, carry, jax.random.split(k_roll, episode_length))
    return rows

  return jax.jit(chunk)


def rows_of_chunk(rows: dict, spec: np.ndarray, valid: int, ckpt_iters) -> dict[str, np.ndarray]:
  """Time-major device rows `[T, W, ...]` -> episode-ordered dataset rows (window after window)."""
  T = rows["observations"].shape[0]
  env_major = {k: np.swapaxes(np.asarray(v), 0, 1)[:valid] for k, v in rows.items()}   # [W, T, ...]
  done = env_major["done"] > 0
  trunc = env_major["truncation"] > 0
  terminals = done & ~trunc
  timeouts = trunc.copy()
  timeouts[:, -1] |= ~terminals[:, -1]            # the window's end cuts the running episode
  flat = lambda x: x.reshape((-1,) + x.shape[2:])
  spec = spec[:valid]
  out = {k: flat(env_major[k]).astype(np.float32) for k in ("observations", "actions", "next_observations",
                                                             "rewards")}
  out.update({
      "terminals": flat(terminals), "timeouts": flat(timeouts),
      "infos/skill": np.repeat(spec[:, 1], T).astype(np.int32),
      "infos/checkpoint": np.repeat(np.asarray(ckpt_iters)[spec[:, 0]], T).astype(np.int32),
      "infos/is_expert": np.repeat(spec[:, 2] > 0, T),
      "infos/base_height": flat(env_major["base_height"]).astype(np.float32),
      "infos/qpos": flat(env_major["qpos"]).astype(np.float32),
      "infos/qvel": flat(env_major["qvel"]).astype(np.float32)})
  return out


def _projection_and_names(env_name: str):
  """The projection attributes (`envs.projection_attrs`) and observation names of a registered env, from the env
  registry (`fake*` test envs: Π(s) = [0, 1, 5])."""
  import envs
  if env_name not in envs.names():
    if not env_name.startswith("fake"):
      raise UserError(f"unknown env {env_name!r}; known: {', '.join(envs.names())}")
    return {"projection": [0, 1, 5]}, None
  names = envs.observation_names(env_name)
  return envs.projection_attrs(env_name), None if names is None else list(names)


def write_file(path: Path, which: int, specs: np.ndarray, chunk_fn, actors, norms, cfg, attrs: dict,
               progress: bool, interrupt: Callable[[int], None] | None = None) -> None:
  """Rolls out and streams one dataset file, chunk by chunk (atomic: temp name until complete)."""
  import jax
  from tqdm import tqdm
  from doi_jax.dataset import DatasetWriter

  W = cfg.collect_envs
  n_chunks = -(-len(specs) // W)
  base = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), which)
  with DatasetWriter(path, attrs=attrs) as writer:
    bar = tqdm(total=len(specs) * cfg.episode_length, desc=path.name, unit="row", disable=not progress,
               dynamic_ncols=True)
    try:
      for c in range(n_chunks):
        if interrupt is not None:
          interrupt(c)
        spec = specs[c * W:(c + 1) * W]
        valid = len(spec)
        # Pad the last chunk to W windows (one compiled shape); the padding is dropped.
        spec = np.concatenate([spec, np.repeat(spec[-1:], W - valid, axis=0)])
        if c == 0:
          bar.set_postfix_str("compiling the rollout", refresh=True)  # the first chunk waits for XLA
        rows = jax.device_get(chunk_fn(actors, norms, spec, jax.random.fold_in(base, c)))
        writer.append(rows_of_chunk(rows, spec, valid, cfg.domino.checkpoint_iters))
        if c == 0:
          bar.set_postfix_str("", refresh=False)
        bar.update(valid * cfg.episode_length)
    finally:
      bar.close()


# --- the output folder ----------------------------------------------------------------------------

def prepare_out(out: Path, cfg, force: bool, ignore: tuple[str, ...] = runs.IGNORED_ON_RESUME) -> None:
  """Checks the output folder; refuses anything that is not empty or this collection's own (Solo12 and D4RL).

  Writes DIR/collect.json: the config's fields and `provenance`. `ignore`: collect.json keys a resume does not
  compare (provenance; the D4RL collection adds its results)."""
  resolved = configs.to_dict(cfg)
  if out.exists() and not out.is_dir():
    raise UserError(f"--out {str(out)!r} exists and is not a folder")
  if force and out.exists():
    # Only this command's own outputs are removed; anything else in the folder stays.
    for name in ("collect.json", "training", *DATA_FILES):
      p = out / name
      if p.is_dir():
        shutil.rmtree(p)
      elif p.exists():
        p.unlink()
  elif out.exists() and any(out.iterdir()):
    meta = out / "collect.json"
    if not meta.exists():
      raise UserError(f"--out {str(out)!r} is not empty and holds no collect.json (not a collection); "
                      "choose an empty folder or pass --force to overwrite it")
    try:
      previous = json.loads(meta.read_text())
    except (OSError, json.JSONDecodeError) as e:
      raise UserError(f"{meta} is unreadable ({e}): a half-written previous run; pass --force to start over")
    if not isinstance(previous, dict):
      raise UserError(f"{meta} is not a JSON object: a foreign previous run; pass --force to start over")
    # A field added to the config after that collection was made counts as its default there.
    defaults = {k: v for k, v in configs.to_dict(type(cfg)()).items() if k not in previous}
    diff = runs.config_diff(runs.comparable(resolved, ignore), runs.comparable({**defaults, **previous}, ignore),
                            where="DIR")
    if diff:
      raise UserError(f"{str(out)!r} holds a collection made with a different config (fields differ: "
                      f"{'; '.join(diff[:8])}); pass --force to overwrite it, or choose another --out")
    training = out / "training"
    if (out / DATA_FILES[0]).exists() and not (training / "done.json").exists():
      raise UserError(f"{out}: offline.hdf5 exists but training/done.json does not: a half-written "
                      "or foreign previous run; pass --force to start over")
  try:
    out.mkdir(parents=True, exist_ok=True)
    probe = out / ".write_probe"
    probe.write_text("")
    probe.unlink()
  except OSError as e:
    raise UserError(f"--out {str(out)!r} is not writable: {e}")
  # Temp files of a killed writer (never complete-looking) are ours to delete.
  for stale in out.glob(".*.hdf5.*.tmp"):
    stale.unlink(missing_ok=True)
  from doi_jax.fileio import write_json
  write_json(out / "collect.json", runs.with_provenance(resolved))


# --- entry points ---------------------------------------------------------------------------------

def collect(cfg, out, force: bool = False, progress: bool = True, *, stop_training_after: int | None = None,
            interrupt: Callable[[int, int], None] | None = None) -> dict:
  """Trains (or reuses DIR/training) and writes DIR/offline.hdf5 and DIR/expert.hdf5.

  `stop_training_after` / `interrupt(file, chunk)` simulate an interruption (tests).
  Returns a summary dict (rows, seconds).
  """
  validate_config(cfg)
  src = check_checkpoints(cfg)
  if src is not None:
    cfg = adopt_folder_networks(cfg, src)
    validate_config(cfg)  # num_skills may come from the folder
  t0 = time.time()
  import jax
  from doi_jax.domino import trainer as domino

  env = domino.make_env(cfg.env, cfg.command, cfg.episode_length)
  if src is not None:  # the folder's networks must be the config's: loaded before anything is written
    try:
      domino.load_policies(domino.Trainer(env, cfg.domino), src, cfg.domino.checkpoint_iters)
    except ValueError as e:
      raise UserError(f"--domino-checkpoints {cfg.domino_checkpoints!r}: its networks do not match this config's "
                      f"domino.* fields (hidden_sizes, num_skills, activation): {str(e).splitlines()[0][:160]}")
  out = Path(out)
  prepare_out(out, cfg, force)
  if src is not None and not (out / "training" / "done.json").exists():
    # A finished training folder (the policies only), copied under a temporary name and renamed:
    # `domino.train` below finds it done.
    tmp = out / ".training.copy.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp, ignore=shutil.ignore_patterns("resume", "resume_portable", "tb"))
    shutil.rmtree(out / "training", ignore_errors=True)
    os.replace(tmp, out / "training")
  tr = domino.train(env, cfg.domino, out / "training", progress=progress, stop_after=stop_training_after)
  t_train = time.time() - t0
  specs = plan(cfg)
  summary = {"train_s": t_train, "rows": {}}
  todo = [(i, name) for i, name in enumerate(DATA_FILES) if not (out / name).exists()]
  if todo:
    policies = domino.load_policies(tr, out / "training", cfg.domino.checkpoint_iters)
    stack = lambda trees: jax.tree.map(lambda *x: np.stack(x), *trees)
    actors, norms = stack([p["actor"] for p in policies]), stack([p["normalizer"] for p in policies])
    chunk_fn = make_chunk_fn(env, tr.policy, cfg.episode_length)
    projection, names = _projection_and_names(cfg.env)
    for which, name in todo:
      kind = name.split(".")[0]
      attrs = {"env": cfg.env, **projection, "seed": cfg.seed, "kind": kind,
               "config": json.dumps(configs.to_dict(cfg), sort_keys=True),
               "checkpoint_iters": list(cfg.domino.checkpoint_iters), "num_skills": cfg.domino.num_skills,
               "episode_length": cfg.episode_length, "command": json.dumps(list(cfg.command))}
      if names is not None and len(names) == env.observation_size:
        attrs["obs_names"] = names
      hook = None if interrupt is None else (lambda c, w=which: interrupt(w, c))
      write_file(out / name, which, specs[kind], chunk_fn, actors, norms, cfg, attrs, progress, hook)
  # The files must pass the loaders' validation before the run counts as done.
  from doi_jax.dataset import load_expert, load_offline
  offline = load_offline(out / DATA_FILES[0])
  expert = load_expert(out / DATA_FILES[1], offline)
  summary["rows"] = {"offline": offline.num_rows, "expert": int(expert.observations.shape[0])}
  summary["total_s"] = time.time() - t0
  return summary


def collect_dataset(out: str | os.PathLike, config: str | CollectConfig = "default", *, force: bool = False,
                    progress: bool = True, **overrides) -> dict:
  """Collects a dataset into the folder `out`: `doi collect` from Python (also `doi_jax.collect(...)`).

  config: a named config (`"default"`, `"paper"`, `"smoke"`) or a CollectConfig; `overrides` replace its fields,
  a dict for the nested `domino` (`collect_dataset("data/x", "smoke", seed=1, domino={"num_iterations": 3})`).
  A D4RL config (`"d4rl"`, `"d4rl_smoke"` with `env=`, or a D4RLCollectConfig) runs doi_jax/collection/d4rl.py.
  Everything is checked first (UserError); an unfinished collection of the same config resumes. Returns
  {"rows": {"offline", "expert"}, "train_s", "total_s"}.
  """
  from doi_jax.collection import d4rl
  if (isinstance(config, str) and config in d4rl.NAMED) or isinstance(config, d4rl.D4RLCollectConfig):
    return d4rl.collect_dataset(out, config, force=force, progress=progress, **overrides)
  _, cfg = configs.resolve(NAMED, config, overrides)
  validate_config(cfg)
  return collect(cfg, out, force=force, progress=progress)


def parse_command(argv: list[str]) -> CollectCommand:
  """`doi collect`'s command line (not validated; SystemExit for --help or a malformed option)."""
  return configs.parse_command(CollectCommand, NAMED, argv, prog=PROG, description=DESCRIPTION)


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else list(argv)
  from doi_jax.collection import d4rl  # cheap: JAX loads when something runs
  if d4rl.wants(argv):  # --recipe, a D4RL --env or a d4rl* --config: doi_jax/collection/d4rl.py
    return d4rl.main(argv)
  try:
    cmd = parse_command(argv)
  except SystemExit as e:  # --help, or tyro's own usage error
    return int(e.code or 0)
  cmd.validate()
  summary = collect_dataset(cmd.out, cmd.cfg, force=cmd.force, progress=cmd.progress)
  print(f"{PROG}: wrote {cmd.out}/offline.hdf5 ({summary['rows']['offline']} rows) and "
        f"{cmd.out}/expert.hdf5 ({summary['rows']['expert']} rows) in {summary['total_s']:.0f} s "
        f"(training {summary['train_s']:.0f} s)")
  return 0


class _CallableModule(types.ModuleType):
  """`doi_jax.collect` is this module and, called, `collect_dataset` (`from doi_jax import collect`)."""

  def __call__(self, out, config="default", **kwargs):
    return collect_dataset(out, config, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
