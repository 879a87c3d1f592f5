"""The D4RL experts: Brax's own PPO (`brax.training.agents.ppo.train`) on the MJX env, in resumable segments.

Why brax PPO: it is the trainer that learns these MJX envs fastest in a few GPU minutes (thousands of envs
stepped in one program, Brax's published settings). Our job is only to keep what D4RL-like data needs:

- the policy checkpoints: every `policy_params_fn` call of ppo.train (its `num_evals` points; brax's own evaluator
  is switched off, `run_evals=False`, the checkpoints are evaluated by doi_jax/collection/rollout.py instead) is
  saved as training/policies/<env steps>.msgpack (observation normaliser + policy, flax msgpack, ~10 kB). The
  `medium` dataset is drawn from the one nearest 1/3 of the expert's return, `expert` from the last.
- resumability: the run is cut into `segments` ppo.train calls of equal size. Each starts from the previous one's
  parameters (`restore_params`: normaliser, policy, value; Adam's moments restart, the only difference from one
  long call) with seed `seed + segment`, and ends in training/segments/<k>.msgpack + <k>.json. A killed run redoes
  only its unfinished segment, with the same result; `deadline` stops between segments (at least one runs per
  call), so a GPU job can be cut into calls of a few minutes. training/done.json marks the finished run.

Layout of training/: config.json (env, episode_length, ppo), metrics.jsonl (brax's progress_fn metrics, `step` =
env steps from the start), policies/, segments/, done.json; evaluation.json is added by the collection.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Tuple

from doi_jax.errors import UserError


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """Arguments of `brax.training.agents.ppo.train` (same names), plus how the run is cut and checkpointed."""

  num_timesteps: int = 50_000_000
  """Env steps to train for (brax rounds up to whole training epochs: `planned_steps` says how many run)."""
  num_envs: int = 2048
  """Parallel training envs."""
  batch_size: int = 512
  """Minibatch size, in unrolls (batch_size * num_minibatches must be a multiple of num_envs)."""
  num_minibatches: int = 32
  """Minibatches per PPO update; one training step collects batch_size * num_minibatches * unroll_length env steps."""
  unroll_length: int = 20
  """Env steps per unroll."""
  num_updates_per_batch: int = 8
  """Passes over each batch."""
  learning_rate: float = 3e-4
  entropy_cost: float = 1e-3
  discounting: float = 0.95
  reward_scaling: float = 1.0
  gae_lambda: float = 0.95
  clipping_epsilon: float = 0.3
  max_grad_norm: float = 0.0
  """Global gradient-norm clip (0 = none, brax's default)."""
  normalize_observations: bool = True
  num_resets_per_eval: int = 0
  """Fresh env resets (new first states of the auto-reset slots) per checkpoint interval (0 = none)."""
  num_checkpoints: int = 20
  """Policy checkpoints after the initial one (brax's num_evals - 1 over the whole run); a multiple of segments."""
  segments: int = 5
  """ppo.train calls the run is cut into (resume points; each ends in a full checkpoint)."""
  policy_hidden_sizes: Tuple[int, ...] = (32, 32, 32, 32)
  """Policy MLP (brax make_ppo_networks' default, which Brax's published settings use)."""
  value_hidden_sizes: Tuple[int, ...] = (256, 256, 256, 256, 256)
  """Value MLP (brax's default)."""
  seed: int = 0
  """Training seed (segment k runs ppo.train with seed + k)."""


# Brax's published PPO settings. ant and halfcheetah: google/brax notebooks/training.ipynb, the "Training" cell's
# `train_fn` table ("We determined some reasonable hyperparameters offline and share them here"; read at commit
# 5952601ef2ff8d089f4fa849437fe0cba42b2b43). That table trains walker2d with SAC, not PPO; for walker2d we take
# MuJoCo Playground's tuned Brax-PPO settings for its DM Control walker tasks
# (google-deepmind/mujoco_playground, mujoco_playground/config/dm_control_suite_params.py, brax_ppo_config; the
# same MJX walker, but dm_control's reward in [0, 1] and no termination, so unverified on gym's walker2d until the
# first GPU run). Unchanged from the sources: everything listed; dropped: num_evals (our checkpoints, below) and
# the sources' seeds (1, 3: ours is `seed`). Changed: walker2d's num_resets_per_eval 10 -> 3 and num_timesteps
# 60M -> 60 training steps (58,982,400): Playground's training step is 983,040 env steps, and brax rounds every
# eval interval up to whole steps, so 20 checkpoints over 5 segments with 10 resets per interval would run 196M.
# Networks: brax's defaults in both sources (policy 4 x 32, value 5 x 256, swish, tanh-Gaussian).
BRAX_PPO_SOURCES = {
    "ant": "google/brax notebooks/training.ipynb (train_fn['ant'], commit 5952601e)",
    "halfcheetah": "google/brax notebooks/training.ipynb (train_fn['halfcheetah'], commit 5952601e)",
    "walker2d": ("google-deepmind/mujoco_playground mujoco_playground/config/dm_control_suite_params.py "
                 "(brax_ppo_config, DM Control walker); num_resets_per_eval 10 -> 3, 60 training steps"),
}
BRAX_PPO = {
    "ant": dict(num_timesteps=50_000_000, reward_scaling=10.0, unroll_length=5, num_minibatches=32,
                num_updates_per_batch=4, discounting=0.97, learning_rate=3e-4, entropy_cost=1e-2, num_envs=4096,
                batch_size=2048),
    "halfcheetah": dict(num_timesteps=50_000_000, reward_scaling=1.0, unroll_length=20, num_minibatches=32,
                        num_updates_per_batch=8, discounting=0.95, learning_rate=3e-4, entropy_cost=1e-3,
                        num_envs=2048, batch_size=512),
    "walker2d": dict(num_timesteps=60 * 1024 * 30 * 32, reward_scaling=10.0, unroll_length=30, num_minibatches=32,
                     num_updates_per_batch=16, discounting=0.995, learning_rate=1e-3, entropy_cost=1e-2,
                     num_envs=2048, batch_size=1024, num_resets_per_eval=3),
}


def published(env_name: str, **overrides) -> PPOConfig:
  """Brax's published PPO settings for `env_name` (see BRAX_PPO_SOURCES), with `overrides`."""
  return dataclasses.replace(PPOConfig(**BRAX_PPO[env_name]), **overrides)


def source_of(env_name: str, p: PPOConfig) -> str:
  """Where the settings `p` come from: BRAX_PPO_SOURCES, and which of the published values are overridden."""
  if env_name not in BRAX_PPO:
    return "not published (settings given here)"
  changed = sorted(k for k, v in BRAX_PPO[env_name].items() if getattr(p, k) != v)
  return BRAX_PPO_SOURCES[env_name] + (f"; overridden here: {', '.join(changed)}" if changed else "")


# --- how many steps brax will run ---------------------------------------------------------------------------------

def planned_steps(p: PPOConfig) -> dict:
  """brax ppo.train's arithmetic for our segments: env steps per training step, training steps per epoch, env steps
  per segment and in all (brax runs whole epochs, so `total` >= num_timesteps)."""
  per_step = p.batch_size * p.num_minibatches * p.unroll_length
  cps = max(p.num_checkpoints // max(p.segments, 1), 1)
  epochs_per_checkpoint = max(p.num_resets_per_eval, 1)
  requested = -(-p.num_timesteps // max(p.segments, 1))
  ts_per_epoch = max(-(-requested // (cps * per_step * epochs_per_checkpoint)), 1)
  per_segment = cps * epochs_per_checkpoint * ts_per_epoch * per_step
  return {"env_steps_per_training_step": per_step, "checkpoints_per_segment": cps,
          "training_steps_per_epoch": ts_per_epoch, "epochs_per_checkpoint": epochs_per_checkpoint,
          "steps_per_segment": per_segment, "total": per_segment * p.segments}


def validate(p: PPOConfig) -> None:
  """UserError naming the first bad `--ppo.*` option."""
  for name in ("num_timesteps", "num_envs", "batch_size", "num_minibatches", "unroll_length", "num_updates_per_batch",
               "num_checkpoints", "segments"):
    if getattr(p, name) < 1:
      raise UserError(f"--ppo.{name.replace('_', '-')} must be >= 1, got {getattr(p, name)}")
  if (p.batch_size * p.num_minibatches) % p.num_envs:
    raise UserError(f"--ppo.batch-size x --ppo.num-minibatches ({p.batch_size} x {p.num_minibatches}) must be a "
                    f"multiple of --ppo.num-envs ({p.num_envs}) (brax ppo.train)")
  if p.num_checkpoints % p.segments:
    raise UserError(f"--ppo.num-checkpoints ({p.num_checkpoints}) must be a multiple of --ppo.segments "
                    f"({p.segments}): every segment ends in a checkpoint")
  if p.num_resets_per_eval < 0:
    raise UserError(f"--ppo.num-resets-per-eval must be >= 0, got {p.num_resets_per_eval}")
  if not (p.learning_rate > 0 and 0 < p.discounting <= 1 and p.reward_scaling > 0 and p.max_grad_norm >= 0):
    raise UserError("--ppo.learning-rate and --ppo.reward-scaling must be > 0, --ppo.discounting in (0, 1], "
                    f"--ppo.max-grad-norm >= 0 (got {p.learning_rate}, {p.reward_scaling}, {p.discounting}, "
                    f"{p.max_grad_norm})")
  if not p.policy_hidden_sizes or not p.value_hidden_sizes or min(p.policy_hidden_sizes + p.value_hidden_sizes) < 1:
    raise UserError("--ppo.policy-hidden-sizes and --ppo.value-hidden-sizes must be non-empty lists of sizes >= 1")
  plan = planned_steps(p)
  if plan["total"] > 1.25 * p.num_timesteps:
    raise UserError(
        f"--ppo.num-timesteps {p.num_timesteps:,} would run {plan['total']:,} env steps: brax trains whole epochs of "
        f"{plan['training_steps_per_epoch']} x {plan['env_steps_per_training_step']:,} steps, "
        f"{plan['checkpoints_per_segment'] * plan['epochs_per_checkpoint']} epochs per segment; use fewer "
        "--ppo.num-checkpoints, --ppo.segments or --ppo.num-resets-per-eval, or more --ppo.num-timesteps")


# --- networks and parameter files ---------------------------------------------------------------------------------

def make_networks(p: PPOConfig, obs_size: int, action_size: int):
  """brax's PPO networks as ppo.train builds them for these settings (normalising preprocessor)."""
  from brax.training.acme import running_statistics
  from brax.training.agents.ppo import networks as ppo_networks
  normalize = running_statistics.normalize if p.normalize_observations else (lambda x, y: x)
  return ppo_networks.make_ppo_networks(obs_size, action_size, preprocess_observations_fn=normalize,
                                        policy_hidden_layer_sizes=tuple(p.policy_hidden_sizes),
                                        value_hidden_layer_sizes=tuple(p.value_hidden_sizes))


def network_factory(p: PPOConfig):
  from brax.training.agents.ppo import networks as ppo_networks
  return functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=tuple(p.policy_hidden_sizes),
                           value_hidden_layer_sizes=tuple(p.value_hidden_sizes))


def params_template(p: PPOConfig, obs_size: int, action_size: int) -> dict:
  """{'normalizer', 'policy', 'value'} shaped like ppo.train's params (what the files are restored into)."""
  import jax
  import jax.numpy as jnp
  from brax.training.acme import running_statistics, specs
  nets = make_networks(p, obs_size, action_size)
  k1, k2 = jax.random.split(jax.random.PRNGKey(0))
  return {"normalizer": running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32"))),
          "policy": nets.policy_network.init(k1), "value": nets.value_network.init(k2)}


def save_params(path: Path, tree: Any) -> None:
  """Writes a parameter tree as flax msgpack bytes, atomically."""
  import jax
  from flax import serialization
  from doi_jax.fileio import atomic_path
  with atomic_path(path) as tmp:
    tmp.write_bytes(serialization.to_bytes(jax.device_get(tree)))


def load_params(path: Path, template: Any, what: str = "PPO parameters") -> Any:
  """A tree saved by `save_params`, restored into `template` (UserError if the shapes differ: other networks)."""
  from flax import serialization
  import jax
  import numpy as np
  try:
    tree = serialization.from_bytes(template, Path(path).read_bytes())
  except (ValueError, KeyError, TypeError) as e:
    raise UserError(f"{path}: {what} do not fit this config's networks (--ppo.policy-hidden-sizes / "
                    f"--ppo.value-hidden-sizes): {str(e).splitlines()[0][:200]}") from None
  for a, b in zip(jax.tree.leaves(template), jax.tree.leaves(tree)):
    if np.shape(a) != np.shape(b):
      raise UserError(f"{path}: {what} do not fit this config's networks (--ppo.policy-hidden-sizes / "
                      f"--ppo.value-hidden-sizes): a layer has shape {np.shape(b)}, this config's {np.shape(a)}")
  return tree


def policy_steps(root: Path) -> list[int]:
  """Env steps of the saved policy checkpoints in training folder `root`, ascending."""
  d = Path(root) / "policies"
  return sorted(int(f.stem) for f in d.glob("*.msgpack") if f.stem.isdigit()) if d.is_dir() else []


def load_policies(root: Path, p: PPOConfig, obs_size: int, action_size: int, steps: list[int]) -> Any:
  """The policies saved at `steps`, stacked on a leading axis: {'normalizer', 'policy'} with leaves [C, ...]."""
  import jax
  import numpy as np
  t = params_template(p, obs_size, action_size)
  template = {"normalizer": t["normalizer"], "policy": t["policy"]}
  trees = [load_params(Path(root) / "policies" / f"{s:012d}.msgpack", template, "policy checkpoint") for s in steps]
  return jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]), *trees)


def make_act(p: PPOConfig, obs_size: int, action_size: int) -> Callable:
  """`act(params, obs, key, deterministic) -> action` for one env (obs [D]): brax's inference function
  (`ppo_networks.make_inference_fn`) with `deterministic` a traced flag: the tanh of the mean, else a sample of the
  tanh-Gaussian."""
  import jax.numpy as jnp
  nets = make_networks(p, obs_size, action_size)
  dist = nets.parametric_action_distribution

  def act(params, obs, key, deterministic):
    logits = nets.policy_network.apply(params["normalizer"], params["policy"], obs)
    sample = dist.postprocess(dist.sample_no_postprocessing(logits, key))
    return jnp.where(deterministic, dist.mode(logits), sample)

  return act


# --- training ------------------------------------------------------------------------------------------------------

class OutOfTime(Exception):
  """Training stopped between segments because the deadline would pass during the next one."""

  def __init__(self, done: int, total: int, steps: int):
    super().__init__(f"stopped after PPO segment {done} of {total} ({steps:,} env steps) to stay within the time "
                     "limit; run the same command again to continue")
    self.done, self.total, self.steps = done, total, steps


def _ppo_kwargs(p: PPOConfig, episode_length: int, num_timesteps: int, num_evals: int) -> dict:
  from envs.solo12 import wrap_for_training  # the project's auto-reset (EpisodeLimit's counters, no double count)
  return dict(
      num_timesteps=num_timesteps, episode_length=episode_length, wrap_env_fn=wrap_for_training,
      num_envs=p.num_envs, batch_size=p.batch_size, num_minibatches=p.num_minibatches,
      unroll_length=p.unroll_length, num_updates_per_batch=p.num_updates_per_batch, learning_rate=p.learning_rate,
      entropy_cost=p.entropy_cost, discounting=p.discounting, reward_scaling=p.reward_scaling,
      gae_lambda=p.gae_lambda, clipping_epsilon=p.clipping_epsilon, max_grad_norm=p.max_grad_norm or None,
      normalize_observations=p.normalize_observations, num_resets_per_eval=p.num_resets_per_eval,
      num_evals=num_evals, run_evals=False, network_factory=network_factory(p))


def _record(p: PPOConfig, env_name: str, episode_length: int, env_settings: dict | None = None) -> dict:
  from doi_jax import configs
  return {"env": env_name, "episode_length": episode_length, "ppo": configs.to_dict(p),
          **({"env_settings": dict(env_settings)} if env_settings else {})}


def train(env, env_name: str, p: PPOConfig, root: Path, episode_length: int, *, deadline: float | None = None,
          log: Callable[[str], None] | None = None, env_settings: dict | None = None) -> dict:
  """Trains (or finishes training) in `root`; returns training/done.json's record. Raises OutOfTime at a segment
  boundary when `deadline` (time.time() value) would pass during the next segment. `env_settings`: the env's
  config overrides that change what is learnt (the ant's heading), kept in config.json and done.json."""
  from doi_jax import brax_compat
  from doi_jax.fileio import JsonlWriter, write_json
  from doi_jax.runs import truncate_log
  root = Path(root)
  if (root / "done.json").exists():
    return json.loads((root / "done.json").read_text())
  record = _record(p, env_name, episode_length, env_settings)
  if (root / "config.json").exists():
    before = json.loads((root / "config.json").read_text())
    if before != record:
      raise UserError(f"{root} holds a PPO run of another config ({before}); pass --force to start over")
  else:
    root.mkdir(parents=True, exist_ok=True)
    write_json(root / "config.json", record)
  brax_compat.install()  # before brax.training is imported
  from brax.training.agents.ppo import train as ppo
  log = log or (lambda s: None)
  plan = planned_steps(p)
  template = params_template(p, env.observation_size, env.action_size)
  (root / "segments").mkdir(exist_ok=True)
  (root / "policies").mkdir(exist_ok=True)
  done: list[dict] = []
  ran_here: list[float] = []
  for k in range(p.segments):
    meta = root / "segments" / f"{k}.json"
    if meta.exists():
      done.append(json.loads(meta.read_text()))
      continue
    offset = sum(r["steps"] for r in done)
    if deadline is not None and ran_here and time.time() + max(ran_here) > deadline:
      raise OutOfTime(k, p.segments, offset)
    # A segment killed earlier may have left checkpoints and log lines past its start: they are redone.
    for f in (root / "policies").glob("*.msgpack"):
      if f.stem.isdigit() and int(f.stem) > offset:
        f.unlink()
    truncate_log(root / "metrics.jsonl", "step", offset)
    restore = None
    if k:
      prev = load_params(root / "segments" / f"{k - 1}.msgpack", template)
      restore = (prev["normalizer"], prev["policy"], prev["value"])
    last = {"step": 0}
    t_seg = time.time()

    def policy_params_fn(step, make_policy, params, offset=offset, last=last):
      last["step"] = int(step)
      path = root / "policies" / f"{offset + int(step):012d}.msgpack"
      if not path.exists():
        save_params(path, {"normalizer": params[0], "policy": params[1]})

    with JsonlWriter(root / "metrics.jsonl") as metrics_log:
      def progress_fn(step, metrics, offset=offset, k=k):
        rec = {"step": offset + int(step), "segment": k, "wall_s": round(time.time() - t_seg, 3)}
        rec.update({name: float(v) for name, v in metrics.items()})
        metrics_log.write(rec)
        log(f"  ppo segment {k + 1}/{p.segments}: step {rec['step']:,} "
            f"({rec.get('training/sps', float('nan')):,.0f} env steps/s)")

      _, params, _ = ppo.train(environment=env, seed=p.seed + k, restore_params=restore, progress_fn=progress_fn,
                               policy_params_fn=policy_params_fn,
                               **_ppo_kwargs(p, episode_length, plan["steps_per_segment"],
                                             plan["checkpoints_per_segment"] + 1))
    seconds = time.time() - t_seg
    save_params(root / "segments" / f"{k}.msgpack", {"normalizer": params[0], "policy": params[1],
                                                       "value": params[2]})
    rec = {"segment": k, "steps_before": offset, "steps": last["step"], "seconds": seconds, "seed": p.seed + k}
    write_json(meta, rec)
    done.append(rec)
    ran_here.append(seconds)
    log(f"  ppo segment {k + 1}/{p.segments} done: {rec['steps']:,} env steps in {seconds:.1f} s "
        f"({rec['steps'] / max(seconds, 1e-9):,.0f} env steps/s incl. compilation)")
  total = sum(r["steps"] for r in done)
  out = {**record, "total_steps": total, "checkpoints": policy_steps(root), "segments": done,
         "train_seconds": sum(r["seconds"] for r in done)}
  write_json(root / "done.json", out)
  return out


# --- the benchmark: bare brax ppo.train on the same env -------------------------------------------------------------

def _bench_steps(p: PPOConfig, epochs: int) -> int:
  """Env steps of `epochs` checkpoint intervals of p's segments (what both benchmark runs train for)."""
  plan = planned_steps(p)
  return (epochs * plan["epochs_per_checkpoint"] * plan["training_steps_per_epoch"]
          * plan["env_steps_per_training_step"])


def bare_ppo_rate(env, p: PPOConfig, episode_length: int, epochs: int = 2) -> dict:
  """Runs `brax.training.agents.ppo.train` directly (no checkpoint files, no segments) on `env` with the same
  settings for `epochs` checkpoint intervals of our segments' size; returns brax's own training/sps of each (the
  first includes compilation) and the wall time."""
  from doi_jax import brax_compat
  brax_compat.install()
  from brax.training.agents.ppo import train as ppo
  steps = _bench_steps(p, epochs)
  sps: list[float] = []
  t = time.time()
  ppo.train(environment=env, seed=p.seed, progress_fn=lambda s, m: sps.append(float(m["training/sps"])),
            **_ppo_kwargs(p, episode_length, steps, epochs + 1))
  return {"bare_sps": sps, "bare_steady_sps": sps[-1] if sps else math.nan, "bare_steps": steps,
          "bare_wall_s": time.time() - t}


def our_ppo_rate(env, env_name: str, p: PPOConfig, episode_length: int, folder: Path, epochs: int = 2) -> dict:
  """Our collector's trainer (`train`: checkpoint files, metrics log, segment record) on `env` for the same
  `epochs` checkpoint intervals as `bare_ppo_rate`, in one segment, into the empty `folder`: the brax ppo.train
  arguments are those bare_ppo_rate passes, so the two differ only by what the collector adds around them. Returns
  brax's training/sps of each interval (the first includes compilation) and the wall time."""
  steps = _bench_steps(p, epochs)
  q = dataclasses.replace(p, num_timesteps=steps, num_checkpoints=epochs, segments=1)
  assert planned_steps(q)["total"] == steps, (planned_steps(q), steps)
  t = time.time()
  train(env, env_name, q, Path(folder), episode_length)
  wall = time.time() - t
  lines = (Path(folder) / "metrics.jsonl").read_text().splitlines()
  sps = [float(json.loads(line)["training/sps"]) for line in lines]
  return {"ours_now_sps": sps, "ours_now_steady_sps": sps[-1] if sps else math.nan, "ours_now_steps": steps,
          "ours_now_wall_s": wall}
