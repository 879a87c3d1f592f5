"""The off-DADS trainer: SAC on the intrinsic reward of a skill dynamics that it trains at the same time, both on one
replay buffer on the device.

One iteration (`Trainer.iteration`, a pure `DadsState -> (DadsState, metrics)`):
  1. collect `steps_per_iteration` steps of every env with the current policy (a `lax.scan`); each env holds its skill
     z ~ U[-1, 1]^Z for the episode and draws a new one when the episode ends; the transitions, with the behaviour
     policy's log-probability, go into the replay buffer (brax's `UniformSamplingQueue`);
  2. `dynamics_steps` steps of the skill dynamics on replayed transitions, importance-weighted (`losses`);
  3. `sac_steps` SAC steps on replayed transitions whose rewards are recomputed with the current skill dynamics
     (off-DADS's relabelling: a transition's reward is what the skill dynamics says now, not at collection).
The first `warmup_iterations` only collect. `Trainer.run(state, n)` is n iterations in one jitted `lax.scan`; `train`
is the host loop around it (logging, checkpoints, resume).

Shapes: E = num_envs, T = steps_per_iteration, D = observation size, A = action size, Z = skill size,
S = skill-space size.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.training import replay_buffers
from flax import struct

from doi_jax import nets, runs
from doi_jax.dads import losses, networks
from doi_jax.dads.config import DadsConfig
from doi_jax.errors import UserError


def env_kwargs(cfg: DadsConfig) -> dict:
  """`cfg.env_kwargs` parsed (UserError naming the field if it is not a JSON object)."""
  import json
  if not cfg.env_kwargs.strip():
    return {}
  try:
    kwargs = json.loads(cfg.env_kwargs)
  except json.JSONDecodeError as e:
    raise UserError(f"dads.env_kwargs: not valid JSON ({e.msg}): {cfg.env_kwargs!r}") from None
  if not isinstance(kwargs, dict):
    raise UserError(f"dads.env_kwargs: must be a JSON object of env config fields, got {cfg.env_kwargs!r}")
  if "episode_length" in kwargs:
    raise UserError("dads.env_kwargs: give the episode length as --episode-length, not inside env_kwargs")
  return kwargs


def make_env(cfg: DadsConfig):
  """The registry's env `cfg.env` with `cfg.episode_length` (where the env takes that field) and `cfg.env_kwargs`."""
  import envs
  fields = envs.config_fields(cfg.env)
  kwargs = {} if fields is not None and "episode_length" not in fields else {"episode_length": cfg.episode_length}
  try:
    return envs.make(cfg.env, **kwargs, **env_kwargs(cfg))
  except (TypeError, ValueError) as e:  # a field of the wrong type, caught by the env's own config
    raise UserError(f"env {cfg.env!r} with dads.env_kwargs {cfg.env_kwargs!r}: {e}") from None


def validate(cfg: DadsConfig, env=None) -> None:
  """UserError naming the first bad field (with `env`: also the fields that depend on it)."""
  positive = ("episode_length", "skill_dim", "num_envs", "steps_per_iteration", "num_iterations", "buffer_size",
              "num_components", "dynamics_batch", "prior_samples", "sac_batch", "log_every", "checkpoint_every")
  for f in positive:
    if getattr(cfg, f) < 1:
      raise UserError(f"dads.{f} must be >= 1 (got {getattr(cfg, f)})")
  if cfg.episode_length < 2:
    raise UserError(f"dads.episode_length must be >= 2 (the evaluation predicts at least one step; got "
                    f"{cfg.episode_length})")
  for f in ("warmup_iterations", "dynamics_steps", "sac_steps"):
    if getattr(cfg, f) < 0:
      raise UserError(f"dads.{f} must be >= 0 (got {getattr(cfg, f)})")
  if cfg.warmup_iterations >= cfg.num_iterations:
    raise UserError(f"dads.warmup_iterations={cfg.warmup_iterations} leaves no training iteration of "
                    f"dads.num_iterations={cfg.num_iterations}")
  for f in ("hidden_sizes", "dynamics_hidden"):
    if any(h < 1 for h in getattr(cfg, f)):
      raise UserError(f"dads.{f}: every layer needs >= 1 unit (got {list(getattr(cfg, f))})")
  for f in ("learning_rate", "dynamics_lr", "alpha"):
    if not (math.isfinite(getattr(cfg, f)) and getattr(cfg, f) > 0):
      raise UserError(f"dads.{f} must be a finite number > 0 (got {getattr(cfg, f)})")
  if not (math.isfinite(cfg.is_clip) and cfg.is_clip >= 1):
    raise UserError(f"dads.is_clip must be a finite number >= 1 (1: no off-policy correction; got {cfg.is_clip})")
  if not (math.isfinite(cfg.reward_scale) and cfg.reward_scale >= 0):
    raise UserError(f"dads.reward_scale must be a finite number >= 0 (got {cfg.reward_scale})")
  if not 0 < cfg.gamma <= 1 or not 0 < cfg.tau <= 1:
    raise UserError(f"dads.gamma and dads.tau must lie in (0, 1] (got {cfg.gamma}, {cfg.tau})")
  if not cfg.skill_space or len(set(cfg.skill_space)) != len(cfg.skill_space) or min(cfg.skill_space) < 0:
    raise UserError(f"dads.skill_space must be distinct qpos indices >= 0 (got {list(cfg.skill_space)})")
  if cfg.num_envs * cfg.steps_per_iteration > cfg.buffer_size:
    raise UserError(f"dads.buffer_size={cfg.buffer_size} is smaller than one iteration's transitions "
                    f"(num_envs × steps_per_iteration = {cfg.num_envs * cfg.steps_per_iteration})")
  env_kwargs(cfg)
  if env is not None:
    nq = int(np.shape(jax.eval_shape(env.reset, jax.random.PRNGKey(0)).info["qpos"])[-1])
    if max(cfg.skill_space) >= nq:
      raise UserError(f"dads.skill_space index {max(cfg.skill_space)} is out of range: env {cfg.env!r} has "
                      f"{nq} generalised coordinates (qpos)")


class EnvCarry(struct.PyTreeNode):
  state: Any            # batched env state [E]
  skill: jax.Array      # [E, Z]


class DadsState(struct.PyTreeNode):
  actor: nets.Learner
  critic: nets.Learner
  target_critic: Any
  dynamics: nets.Learner
  log_alpha: nets.Learner
  norm: losses.DynamicsNorm
  buffer: replay_buffers.ReplayBufferState
  env: EnvCarry
  key: jax.Array
  iteration: jax.Array    # [] int32


def draw_skills(key, shape, skill_dim: int):
  """z ~ U[-1, 1]^Z: [*shape, Z]."""
  return jax.random.uniform(key, tuple(shape) + (skill_dim,), minval=-1.0, maxval=1.0)


class Trainer:
  """Builds the pure init / iteration / run functions for an env and a config."""

  def __init__(self, env, cfg: DadsConfig):
    validate(cfg, env)
    self.env, self.cfg = env, cfg
    self.obs_size, self.action_size = env.observation_size, env.action_size
    self.space = jnp.asarray(cfg.skill_space)
    S = len(cfg.skill_space)
    self.actor = networks.Actor(cfg.hidden_sizes, self.action_size)
    self.critic = networks.TwinCritic(cfg.hidden_sizes)
    self.dynamics = networks.SkillDynamics(cfg.dynamics_hidden, cfg.num_components, S)
    self.tx = optax.adam(cfg.learning_rate)
    self.dyn_tx = optax.adam(cfg.dynamics_lr)
    self.target_entropy = -float(self.action_size)
    Z, D, A = cfg.skill_dim, self.obs_size, self.action_size
    dummy = dict(obs=jnp.zeros((D,)), next_obs=jnp.zeros((D,)), skill=jnp.zeros((Z,)), action=jnp.zeros((A,)),
                 u=jnp.zeros((A,)), log_prob=jnp.zeros(()), s=jnp.zeros((S,)), s_next=jnp.zeros((S,)), terminal=jnp.zeros(()))
    self.buffer = replay_buffers.UniformSamplingQueue(cfg.buffer_size, dummy, cfg.sac_batch)
    self.dyn_buffer = replay_buffers.UniformSamplingQueue(cfg.buffer_size, dummy, cfg.dynamics_batch)
    self._run = {}

  def skill_state(self, env_state):
    """The skill-space coordinates s [..., S] of an env state."""
    return env_state.info["qpos"][..., self.space]

  # -- init --
  def init_networks(self, key) -> dict:
    """The parameters `init` starts from: {"actor", "critic", "dynamics"}."""
    cfg = self.cfg
    k_a, k_c, k_d = jax.random.split(key, 3)
    obs, z, a = jnp.zeros((1, self.obs_size)), jnp.zeros((1, cfg.skill_dim)), jnp.zeros((1, self.action_size))
    return {"actor": self.actor.init(k_a, obs, z), "critic": self.critic.init(k_c, obs, z, a),
            "dynamics": self.dynamics.init(k_d, jnp.zeros((1, len(cfg.skill_space))), z)}

  def init(self, key) -> DadsState:
    cfg = self.cfg
    k_net, k_env, k_skill, k_buf, k_state = jax.random.split(key, 5)
    p = self.init_networks(k_net)
    env_state = jax.vmap(self.env.reset)(jax.random.split(k_env, cfg.num_envs))
    return DadsState(
        actor=nets.init_learner(p["actor"], self.tx), critic=nets.init_learner(p["critic"], self.tx),
        target_critic=p["critic"], dynamics=nets.init_learner(p["dynamics"], self.dyn_tx),
        log_alpha=nets.init_learner(jnp.log(jnp.asarray(cfg.alpha, jnp.float32)), self.tx),
        norm=losses.init_dynamics_norm(len(cfg.skill_space)), buffer=self.buffer.init(k_buf),
        env=EnvCarry(state=env_state, skill=draw_skills(k_skill, (cfg.num_envs,), cfg.skill_dim)),
        key=k_state, iteration=jnp.zeros((), jnp.int32))

  # -- the three parts of an iteration --
  def collect(self, state: DadsState, key):
    """T steps of the E envs with the current (stochastic) policy; returns (env carry, transitions [T, E, ...],
    per-step done [T, E])."""
    cfg = self.cfg
    k_reset, k_steps = jax.random.split(key)
    # One batch of reset states per iteration serves the envs that end in it (a reset per step would cost a
    # share of the physics of the MJX robots); each restart draws a fresh skill.
    resets = jax.vmap(self.env.reset)(jax.random.split(k_reset, cfg.num_envs))
    actor_params = state.actor.params

    def step(carry: EnvCarry, k):
      k_a, k_z = jax.random.split(k)
      obs = carry.state.obs
      u, log_prob = networks.sample_pre_tanh(self.actor, actor_params, obs, carry.skill, k_a)
      action = jnp.tanh(u)
      nstate = jax.vmap(self.env.step)(carry.state, action)
      done = nstate.done > 0
      tr = dict(obs=obs, next_obs=nstate.obs, skill=carry.skill, action=action, u=u, log_prob=log_prob,
                s=self.skill_state(carry.state), s_next=self.skill_state(nstate),
                terminal=nstate.done * (1.0 - nstate.info["truncation"]))

      def select(r, n):
        return jnp.where(done.reshape(done.shape + (1,) * (n.ndim - 1)), r, n)
      env_state = jax.tree.map(select, resets, nstate)
      skill = jnp.where(done[:, None], draw_skills(k_z, (cfg.num_envs,), cfg.skill_dim), carry.skill)
      return EnvCarry(state=env_state, skill=skill), (tr, nstate.done)

    carry, (tr, done) = jax.lax.scan(step, state.env, jax.random.split(k_steps, cfg.steps_per_iteration))
    chex.assert_shape(done, (cfg.steps_per_iteration, cfg.num_envs))
    return carry, tr, done

  def dynamics_update(self, state: DadsState, buffer):
    """`dynamics_steps` importance-weighted maximum-likelihood steps of the skill dynamics (the batches come from the
    buffer state's own key)."""
    cfg = self.cfg

    def one(carry, _):
      learner, buf = carry
      buf, b = self.dyn_buffer.sample_internal(buf)
      log_now = networks.pre_tanh_log_prob(self.actor, state.actor.params, b["obs"], b["skill"], b["u"])
      w = losses.importance_weights(log_now, b["log_prob"], cfg.is_clip)
      learner, loss, m = nets.gradient_step(learner, self.dyn_tx, losses.dynamics_loss, self.dynamics, state.norm,
                                            b["s"], b["skill"], b["s_next"], w)
      return (learner, buf), dict(m, dynamics_loss=loss, is_ess=losses.effective_sample_size(w))

    (learner, buffer), m = jax.lax.scan(one, (state.dynamics, buffer), None, length=cfg.dynamics_steps)
    return learner, buffer, m

  def sac_update(self, state: DadsState, buffer, key):
    """`sac_steps` SAC steps on replayed transitions, rewards recomputed with the current skill dynamics."""
    cfg = self.cfg
    dyn_params = state.dynamics.params

    def one(carry, k):
      actor, critic, target, log_alpha, buf = carry
      k_prior, k_critic, k_actor = jax.random.split(k, 3)
      buf, b = self.buffer.sample_internal(buf)
      prior = draw_skills(k_prior, (cfg.prior_samples,), cfg.skill_dim)
      r = losses.intrinsic_reward(self.dynamics, dyn_params, state.norm, b["s"], b["skill"], b["s_next"], prior)
      batch = dict(b, reward=cfg.reward_scale * r)
      alpha = jnp.exp(log_alpha.params)
      critic, _, mc = nets.gradient_step(critic, self.tx, losses.critic_loss, target, actor.params, self.actor,
                                         self.critic, batch, alpha, cfg.gamma, k_critic)
      actor, _, ma = nets.gradient_step(actor, self.tx, losses.actor_loss, critic.params, self.actor, self.critic,
                                        batch, alpha, k_actor)
      if cfg.auto_alpha:
        log_alpha, _, _ = nets.gradient_step(log_alpha, self.tx, losses.alpha_loss, ma["entropy"],
                                             self.target_entropy)
      target = optax.incremental_update(critic.params, target, cfg.tau)
      return (actor, critic, target, log_alpha, buf), dict(mc, **ma, intrinsic_reward=jnp.mean(r))

    carry = (state.actor, state.critic, state.target_critic, state.log_alpha, buffer)
    carry, m = jax.lax.scan(one, carry, jax.random.split(key, cfg.sac_steps))
    return carry, m

  # -- one iteration --
  def iteration(self, state: DadsState):
    cfg = self.cfg
    key, k_col, _, k_sac = jax.random.split(state.key, 4)  # 4, not 3: the third key once went unused; runs stay as they were
    env, tr, done = self.collect(state, k_col)
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), tr)
    buffer = self.buffer.insert_internal(state.buffer, flat)
    norm = losses.update_dynamics_norm(state.norm, flat["s"], flat["s_next"])
    state = state.replace(env=env, norm=norm, buffer=buffer)
    # the collection's own reward under the skill dynamics before this iteration's updates (what SAC sees)
    prior = draw_skills(jax.random.fold_in(k_sac, 1), (cfg.prior_samples,), cfg.skill_dim)
    r_col = losses.intrinsic_reward(self.dynamics, state.dynamics.params, norm, flat["s"], flat["skill"],
                                    flat["s_next"], prior)

    def train(state):
      dyn, buf, md = self.dynamics_update(state, state.buffer)
      state = state.replace(dynamics=dyn, buffer=buf)
      (actor, critic, target, log_alpha, buf), ms = self.sac_update(state, state.buffer, k_sac)
      state = state.replace(actor=actor, critic=critic, target_critic=target, log_alpha=log_alpha, buffer=buf)
      mean = lambda m: {k: jnp.mean(v) for k, v in m.items()}
      return state, {**mean(md), **mean(ms)}

    def skip(state):
      return state, jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), jax.eval_shape(train, state)[1])

    state, m = jax.lax.cond(state.iteration >= cfg.warmup_iterations, train, skip, state)
    move = jnp.linalg.norm(flat["s_next"] - flat["s"], axis=-1)
    metrics = dict(m, collect_reward=jnp.mean(r_col), step_displacement=jnp.mean(move),
                   episodes_ended=jnp.sum(done), alpha=jnp.exp(state.log_alpha.params))
    return state.replace(key=key, iteration=state.iteration + 1), metrics

  def run(self, state: DadsState, num_iterations: int):
    """`num_iterations` iterations in one jitted lax.scan; metrics stacked [num_iterations]."""
    if num_iterations not in self._run:
      many = lambda s: jax.lax.scan(lambda c, _: self.iteration(c), s, None, length=num_iterations)
      self._run[num_iterations] = jax.jit(many)
    return self._run[num_iterations](state)


# --- host loop -------------------------------------------------------------------------------------------------------
def policy_tree(state: DadsState) -> dict:
  """What a run's skills need to act and be planned with: the actor, the skill dynamics and its normaliser."""
  return {"actor": state.actor.params, "dynamics": state.dynamics.params, "norm": state.norm}


def _save_state(ckpt, state: DadsState, step: int) -> None:
  ckpt.save(step, runs.nonempty_leaves(jax.device_get(state)))


def _restore_state(ckpt, abstract: DadsState, step: int) -> DadsState:
  got = ckpt.restore(step, runs.nonempty_leaves(abstract))
  return jax.tree.map(jnp.asarray, runs.from_nonempty_leaves(abstract, got))


def train(cfg: DadsConfig, out_dir, progress: bool = True, stop_after: int | None = None,
          max_seconds: float | None = None) -> dict:
  """Trains (or resumes) into `out_dir`: config.json, metrics.jsonl, tb/, checkpoints/ (the latest whole state),
  policy/ (the final actor + skill dynamics), done.json. Returns done.json's record.

  A folder of another config is refused (UserError listing the fields that differ). `max_seconds`: once this
  session has trained that long (checked after each jitted chunk), checkpoint, save the policy so far and write
  done.json with `stopped_by: "max_seconds"` and the iteration reached; training it again continues from the
  checkpoint. `stop_after`: stop as if interrupted once that many iterations are done (tests)."""
  from tqdm import tqdm

  from doi_jax import configs, runs
  from doi_jax.fileio import JsonlWriter, read_json, write_json

  out = Path(out_dir)
  if out.exists() and not out.is_dir():
    raise UserError(f"{out}: not a folder; give --out a folder for the run")
  record = {"command": runs.DADS_COMMAND, "config": configs.to_dict(cfg)}
  if (out / "config.json").exists():
    before = read_json(out / "config.json")
    if not is_dads_record(before):
      raise UserError(f"{out} holds the run of another command ({out / 'config.json'} is not a `doi dads train` "
                      "record); use another --out")
    # a field added to DadsConfig after that run was made counts as its default there
    defaults = {k: v for k, v in configs.to_dict(DadsConfig()).items() if k not in before["config"]}
    before = {**before, "config": {**defaults, **before["config"]}}
    diff = runs.config_diff(runs.comparable(record), runs.comparable(before), where=str(out))
    if diff:
      raise UserError(f"{out} holds a run of another config ({'; '.join(diff)}); use another --out or --force")
  stopped = None
  if (out / "done.json").exists():
    finished = read_json(out / "done.json")
    if finished.get("iterations", cfg.num_iterations) >= cfg.num_iterations:
      return finished
    # stopped by max_seconds: its checkpoint continues (done.json and policy/ stay until the new ones replace them)
    stopped = finished
    if runs.latest_checkpoint(out / "checkpoints") is None:
      raise UserError(f"{out}: training stopped at iteration {finished.get('iterations')} of {cfg.num_iterations} "
                      f"(done.json), and {out / 'checkpoints'} holds no checkpoint to continue from (a copy of the "
                      "run without it?); nothing was changed. `doi dads eval|plan` work on it as it is; --force "
                      "trains it again from the start")
  validate(cfg)
  env = make_env(cfg)
  trainer = Trainer(env, cfg)
  out.mkdir(parents=True, exist_ok=True)
  if not (out / "config.json").exists():
    write_json(out / "config.json", runs.with_provenance(record))
  chunk = math.gcd(cfg.log_every, cfg.checkpoint_every, cfg.num_iterations)
  key = jax.random.PRNGKey(cfg.seed)
  abstract = jax.eval_shape(trainer.init, key)
  ckpt = runs.Checkpoints(out / "checkpoints", keep=1)
  step = ckpt.latest()
  if step is None:
    state = trainer.init(key)
  else:
    with _damaged(out / "checkpoints" / str(step), f"`doi dads train --out {out} --force` (this command with --force) "
                  "trains the run again from the start"):
      state = _restore_state(ckpt, abstract, step)
  it = int(state.iteration)
  if step is not None:
    print(f"dads: resuming {out} at iteration {it}", flush=True)
  runs.truncate_log(out / "metrics.jsonl", "iteration", it)
  earlier_s = _last_record(out / "metrics.jsonl").get("wall_s", 0.0)  # the training time of earlier sessions
  if stopped is not None and stopped.get("iterations") == it:  # a stop between two logged iterations
    earlier_s = max(earlier_s, float(stopped.get("train_s", 0.0)))
  steps_per_iter = cfg.num_envs * cfg.steps_per_iteration
  writer, tb = JsonlWriter(out / "metrics.jsonl"), runs.tb_writer(out / "tb", it)
  bar = tqdm(total=cfg.num_iterations, initial=it, desc="dads", unit="it", disable=not progress, dynamic_ncols=True)
  t_start = time.perf_counter()
  try:
    while it < cfg.num_iterations:
      if stop_after is not None and it >= stop_after:
        raise KeyboardInterrupt
      t0 = time.perf_counter()
      state, metrics = trainer.run(state, chunk)
      metrics = jax.device_get(metrics)
      sps = chunk * steps_per_iter / (time.perf_counter() - t0)
      for i in range(chunk):
        it += 1
        if it % cfg.log_every and it != cfg.num_iterations:
          continue
        rec = {"iteration": it, "env_steps": it * steps_per_iter, "steps_per_s": sps,
               "wall_s": earlier_s + time.perf_counter() - t_start}
        rec.update({k: runs.json_floats(v[i]) for k, v in metrics.items()})
        writer.write(rec)
        for k, v in rec.items():
          if k != "iteration" and v is not None:
            tb.add_scalar(k, v, it)
      bar.update(chunk)
      last = metrics["intrinsic_reward"][-1]
      bar.set_postfix(reward=f"{last:.2f}" if np.isfinite(last) else "warm-up", steps_s=f"{sps:,.0f}")
      out_of_time = max_seconds is not None and time.perf_counter() - t_start >= max_seconds
      if it % cfg.checkpoint_every == 0 or it == cfg.num_iterations or out_of_time:
        with runs.deferred_interrupt():
          _save_state(ckpt, state, it)
      if out_of_time and it < cfg.num_iterations:
        break
    with runs.deferred_interrupt():
      pol = runs.Checkpoints(out / "policy", keep=1)
      try:
        if pol.latest() != it:  # a run killed after this save and before done.json saved it already
          _remove_plans(out, pol.latest())
          pol.save(it, jax.device_get(policy_tree(state)))
      finally:
        pol.close()
    done = {"iterations": it, "env_steps": it * steps_per_iter,
            "train_s": earlier_s + time.perf_counter() - t_start}
    if it < cfg.num_iterations:
      done.update(num_iterations=cfg.num_iterations, stopped_by="max_seconds")
    write_json(out / "done.json", done)
    return done
  finally:
    bar.close()
    writer.close()
    tb.close()
    ckpt.close()


def _remove_plans(out: Path, earlier: int | None) -> None:
  """Deletes the plan outputs of `out` (`doi dads plan`'s, made with the policy about to be replaced) and says so."""
  from doi_jax.dads.cli import remove_plan_outputs
  gone = remove_plan_outputs(out)
  if gone:
    at = f" of iteration {earlier}" if earlier is not None else ""
    print(f"dads: removed {', '.join(gone)} from {out}: they planned with the earlier policy{at} (`doi dads plan "
          f"--run {out}` plans with the new one)", flush=True)


@contextlib.contextmanager
def _damaged(folder: Path, hint: str):
  """UserError naming `folder` (a checkpoint) for anything its restore raises but a UserError (orbax's ValueError
  for an emptied folder, FileNotFoundError for a missing file, ...); `hint`: what to do."""
  try:
    yield
  except UserError:
    raise
  except Exception as e:
    first = (str(e).splitlines() or [""])[0][:200]
    raise UserError(f"{folder} is damaged or incomplete ({type(e).__name__}: {first}); {hint}") from None


def config_of(path: Path, fields) -> DadsConfig:
  """The DadsConfig of a run's config.json (`path`) `config` record; UserError naming the file and the field for one
  that is not a DadsConfig field or not of its type (a hand-edited file)."""
  from doi_jax import configs
  if not isinstance(fields, dict):
    raise UserError(f"{path}: `config` is {type(fields).__name__}, not an object of DadsConfig fields")
  try:
    return configs.from_dict(DadsConfig, fields)
  except UserError as e:
    raise UserError(f"{path}: {e}") from None


is_dads_record = runs.is_dads_record  # (doi_jax.dads.cli's name for it)


def _last_record(path: Path) -> dict:
  """The last record of a metrics.jsonl ({} if none)."""
  import json
  if not path.exists():
    return {}
  lines = [line for line in path.read_text().splitlines() if line.strip()]
  return json.loads(lines[-1]) if lines else {}


@dataclasses.dataclass(frozen=True)
class Skills:
  """A finished run's skills: `act(obs [B, D], skill [B, Z]) -> action [B, A]` (deterministic) and the skill
  dynamics `predict(s [B, S], skill [B, Z]) -> s' [B, S]`, `log_prob(s, skill, s_next) -> [B]`."""
  cfg: DadsConfig
  trainer: Trainer
  params: dict

  def act(self, obs, skill):
    return networks.deterministic_action(self.trainer.actor, self.params["actor"], obs, skill)

  def predict(self, s, skill):
    return losses.predict_next(self.trainer.dynamics, self.params["dynamics"], self.params["norm"], s, skill)

  def log_prob(self, s, skill, s_next):
    return losses.dynamics_log_prob(self.trainer.dynamics, self.params["dynamics"], self.params["norm"], s, skill,
                                    s_next)


def load(run_dir, env=None) -> Skills:
  """The skills of a finished `doi dads train` run folder (UserError naming what is missing or damaged)."""
  from doi_jax.fileio import read_json

  run = Path(run_dir)
  if not (run / "config.json").exists():
    raise UserError(f"{run}: no config.json; is it a finished `doi dads train` run folder?")
  rec = read_json(run / "config.json")
  if runs.is_train_record(rec):
    raise UserError(f"{run} is a `doi train` (DOI) run folder, not a `doi dads train` one; `doi eval --run {run}` "
                    "evaluates it")
  if not is_dads_record(rec):
    raise UserError(f"{run / 'config.json'} is not a `doi dads train` record: {run} holds another command's run")
  cfg = config_of(run / "config.json", rec["config"])
  if not (run / "done.json").exists():
    so_far = "; its checkpoints/ holds the training so far" if (run / "checkpoints").is_dir() else ""
    raise UserError(f"{run}: has not finished training (no done.json{so_far}); the same `doi dads train --out {run}` "
                    "command again resumes it")
  if not (run / "policy").exists():
    raise UserError(f"{run}: no policy; is it a finished `doi dads train` run folder?")
  try:
    trainer = Trainer(env if env is not None else make_env(cfg), cfg)
  except UserError as e:  # a hand-edited config.json: a value out of range, an env that is not there
    raise UserError(f"{run / 'config.json'}: {e}") from None
  abstract = jax.eval_shape(lambda k: policy_tree(trainer.init(k)), jax.random.PRNGKey(0))
  with runs.Checkpoints(run / "policy", read_only=True) as ckpt:
    if ckpt.latest() is None:
      raise UserError(f"{run / 'policy'}: holds no checkpoint; train the run again (`doi dads train --force`)")
    with _damaged(run / "policy" / str(ckpt.latest()), f"retrain with `doi dads train --out {run} --force` and the "
                  "options of its config.json"):
      params = ckpt.restore(ckpt.latest(), abstract)
  return Skills(cfg=cfg, trainer=trainer, params=params)
