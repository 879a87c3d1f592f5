"""The DOMINO trainer: skill-conditioned PPO with successor-feature diversity and Lagrange
constraints, composed from `ppo.py` and `diversity.py`.

One training iteration (`Trainer.iteration`) is a pure function `TrainState -> (TrainState,
metrics)`: rollout with auto-reset (a `lax.scan` over `unroll_length` steps of the vmapped env),
GAE for the extrinsic and intrinsic rewards, `num_epochs × num_minibatches` PPO steps, then the
Lagrange, successor-feature and normaliser updates. `Trainer.run(state, n)` is `n` iterations in
one jitted `lax.scan`; the host loop (`train`) only logs and checkpoints between those.

Environments live on a 1-D device mesh ("envs"): the env state is sharded on its leading axis,
everything else is replicated (works unchanged with one device).

Shapes: T = unroll_length, E = num_envs, K = num_skills, D = obs size, A = action size,
F = feature count of the env (`state.info['phi']`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import chex
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from doi_jax import nets
from doi_jax.domino import diversity, networks, ppo
from doi_jax.domino.checkpoints import Checkpoints, learner_tree, policy_tree  # noqa: F401 (re-exported)
from doi_jax.domino.config import DominoConfig
from doi_jax.errors import UserError


def make_env(name: str, command, episode_length: int):
  """The collection env: fixed command, domain randomisation on. `fake*` names give the test env."""
  if name.startswith("fake"):
    from doi_jax.domino.testing import FakeLocomotion
    return FakeLocomotion(episode_length=episode_length, fixed_command=tuple(command))
  import envs
  return envs.make(name, fixed_command=tuple(command), episode_length=episode_length, randomize=True)


# --- env carry with auto-reset ---------------------------------------------------------------------

@flax.struct.dataclass
class EnvCarry:
  """Batched env state `[E]` plus per-env reset keys and the running episode return."""
  state: Any
  key: jax.Array          # [E, 2] uint32 reset keys
  ep_return: jax.Array    # [E] extrinsic return of the current episode so far


def init_env_carry(env, key, num_envs: int) -> EnvCarry:
  k_reset, k_carry = jax.random.split(key)
  state = jax.vmap(env.reset)(jax.random.split(k_reset, num_envs))
  return EnvCarry(state=state, key=jax.random.split(k_carry, num_envs), ep_return=jnp.zeros((num_envs,)))


def draw_resets(env, carry: EnvCarry):
  """Fresh reset states `[E]` (new initial pose and domain-randomisation draw) and the carry with
  its reset keys advanced."""
  keys = jax.vmap(jax.random.split)(carry.key)                       # [E, 2, 2]
  return jax.vmap(env.reset)(keys[:, 1]), carry.replace(key=keys[:, 0])


def step_autoreset(env, carry: EnvCarry, action, resets=None):
  """Steps every env; those that end (termination or time-out) restart from a reset state.
  `resets` (a batch from `draw_resets`) is used if given, else a fresh one is drawn in this step.
  Returns the new carry and the transition of the step, whose `next_obs` is the true successor
  (the pre-reset final observation)."""
  nstate = jax.vmap(env.step)(carry.state, action)
  if resets is None:
    rstate, carry = draw_resets(env, carry)
  else:
    rstate = resets
  done = nstate.done

  def select(r, n):
    mask = done.reshape(done.shape + (1,) * (n.ndim - done.ndim)) > 0
    return jnp.where(mask, r, n)

  state = jax.tree.map(select, rstate, nstate)
  ep_return = carry.ep_return + nstate.reward
  transition = dict(reward=nstate.reward, done=done, truncation=nstate.info["truncation"],
                    next_obs=nstate.obs, phi=nstate.info["phi"], projection=nstate.info["projection"],
                    command=nstate.info["command"], base_height=nstate.info["base_height"],
                    ep_return=ep_return)
  carry = EnvCarry(state=state, key=carry.key, ep_return=jnp.where(done > 0, 0.0, ep_return))
  return carry, transition


# --- training state --------------------------------------------------------------------------------

@flax.struct.dataclass
class TrainState:
  params: dict            # {"actor": ..., "critic": ...}
  opt_state: optax.OptState
  normalizer: Any         # running_statistics.RunningStatisticsState of the env observation
  sf: diversity.SFState
  lagrange: diversity.LagrangeState
  env: EnvCarry
  key: jax.Array
  iteration: jax.Array    # [] int32


@dataclasses.dataclass(frozen=True)
class Policy:
  """What a checkpoint needs to act: `act(params, normalizer, obs [..., D], skill [...], key|None)`."""
  actor: networks.Actor
  num_skills: int
  action_dist: str
  obs_clip: float

  def dist(self, actor_params, normalizer, obs, skill):
    x = networks.policy_input(ppo.normalize(normalizer, obs, self.obs_clip), skill, self.num_skills)
    mean, log_std = self.actor.apply(actor_params, x)
    return mean, jnp.broadcast_to(log_std, mean.shape)

  def act(self, actor_params, normalizer, obs, skill, key=None):
    """Actions in [-1, 1]: a stochastic sample, or the deterministic squash(mean) when key is None."""
    mean, log_std = self.dist(actor_params, normalizer, obs, skill)
    if key is None:
      return networks.squash(mean, self.action_dist)
    return networks.squash(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape), self.action_dist)


class Trainer:
  """Builds the pure init / iteration / run functions for an env and a config."""

  def __init__(self, env, cfg: DominoConfig, devices=None):
    self.env, self.cfg = env, cfg
    devices = list(devices if devices is not None else jax.devices())
    if cfg.num_envs % len(devices):
      raise UserError(f"domino.num_envs={cfg.num_envs} must be divisible by the {len(devices)} devices present")
    if (cfg.num_envs * cfg.unroll_length) % cfg.num_minibatches:
      raise UserError(f"domino.num_envs × domino.unroll_length = {cfg.num_envs * cfg.unroll_length} is not "
                      f"divisible by domino.num_minibatches={cfg.num_minibatches}")
    if cfg.num_skills < 2:
      raise UserError(f"domino.num_skills must be ≥ 2 (skill 0 + diverse skills), got {cfg.num_skills}")
    self.mesh = Mesh(np.asarray(devices), ("envs",))
    self.obs_size, self.action_size = env.observation_size, env.action_size
    self.actor = networks.Actor(cfg.hidden_sizes, self.action_size, cfg.activation, cfg.init_std)
    self.critic = networks.Critic(cfg.hidden_sizes, cfg.activation)
    self.policy = Policy(self.actor, cfg.num_skills, cfg.action_dist, cfg.obs_clip)
    self.optimizer = optax.inject_hyperparams(
        lambda learning_rate: optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm),
                                          optax.adam(learning_rate)))(learning_rate=cfg.learning_rate)
    # Skills are a function of the env index (env i has skill i mod K): every skill trains on
    # E/K envs in every iteration.
    self.skills = jnp.arange(cfg.num_envs) % cfg.num_skills
    self._run = {}

  # -- shardings --
  def shardings(self, state: TrainState):
    """Env state sharded over the mesh on its leading (env) axis; the rest replicated."""
    rep, env = NamedSharding(self.mesh, P()), NamedSharding(self.mesh, P("envs"))
    tree = jax.tree.map(lambda _: rep, state)
    return tree.replace(env=jax.tree.map(lambda _: env, state.env))

  def init_policy(self, key) -> dict:
    """What a policy checkpoint holds — {"actor", "normalizer"} — as `init(key)` makes them, without the envs."""
    x = jnp.zeros((1, self.obs_size + self.cfg.num_skills))
    return {"actor": self.actor.init(jax.random.split(key, 4)[0], x),
            "normalizer": ppo.init_normalizer(self.obs_size)}

  def init(self, key) -> TrainState:
    cfg = self.cfg
    _, k_critic, k_env, k_state = jax.random.split(key, 4)  # the first is init_policy's
    x = jnp.zeros((1, self.obs_size + cfg.num_skills))
    policy = self.init_policy(key)
    params = {"actor": policy["actor"], "critic": self.critic.init(k_critic, x)}
    env = init_env_carry(self.env, k_env, cfg.num_envs)
    num_features = env.state.info["phi"].shape[-1]
    return TrainState(
        params=params, opt_state=self.optimizer.init(params), normalizer=policy["normalizer"],
        sf=diversity.init_sf(cfg.num_skills, num_features),
        lagrange=diversity.init_lagrange(cfg.num_skills, cfg.lagrange_lr, cfg.lagrange_init),
        env=env, key=k_state, iteration=jnp.zeros((), jnp.int32))

  def init_sharded(self, key) -> TrainState:
    abstract = jax.eval_shape(self.init, key)
    return jax.jit(self.init, out_shardings=self.shardings(abstract))(key)

  # -- one iteration --
  def iteration(self, state: TrainState):
    cfg, K = self.cfg, self.cfg.num_skills
    key, k_roll, k_sgd = jax.random.split(state.key, 3)
    actor_params, normalizer = state.params["actor"], state.normalizer
    skills = self.skills

    # One batch of reset states per iteration serves the envs that end during this unroll (a reset
    # per step would cost about a quarter of the physics; an env that ends twice within one
    # unroll restarts from the same state, with fresh policy noise).
    resets, env_carry = (draw_resets(self.env, state.env) if cfg.reset_per_iteration else (None, state.env))

    def rollout_step(env_carry, k):
      obs = env_carry.state.obs
      mean, log_std = self.policy.dist(actor_params, normalizer, obs, skills)
      u = mean + jnp.exp(log_std) * jax.random.normal(k, mean.shape)
      env_carry, tr = step_autoreset(self.env, env_carry, networks.squash(u, cfg.action_dist), resets)
      tr.update(obs=obs, u=u, mean=mean, log_prob=nets.gaussian_log_prob(u, mean, log_std))
      return env_carry, tr

    env_carry, tr = jax.lax.scan(rollout_step, env_carry, jax.random.split(k_roll, cfg.unroll_length))
    T, E = cfg.unroll_length, cfg.num_envs
    chex.assert_shape(tr["reward"], (T, E))

    # Values of s_t and of the true successor s'_t (time-outs bootstrap from their final state).
    def values_of(obs):
      x = networks.policy_input(ppo.normalize(normalizer, obs, cfg.obs_clip), skills, K)
      return self.critic.apply(state.params["critic"], x)
    values, next_values = values_of(tr["obs"]), values_of(tr["next_obs"])            # [T, E, 2]

    # Diversity: features of s'_t, successor features, repulsive intrinsic reward.
    phi = diversity.transform_features(tr["phi"], cfg.phi_transform)                 # [T, E, F]
    sf = diversity.update_sf(state.sf, phi, skills, cfg.sf_decay)
    phi_hat = diversity.standardize_features(sf, phi)
    r_int = diversity.intrinsic_reward(sf.psi, phi_hat, skills[None, :], cfg.intrinsic_scale)

    # The critic learns scaled rewards (value targets O(1), so value clipping does not stall it);
    # advantages are standardised below, so the scale does not reach the policy.
    adv_ext, ret_ext = ppo.gae(cfg.reward_scale * tr["reward"], values[..., 0], next_values[..., 0], tr["done"], tr["truncation"],
                               cfg.gamma, cfg.gae_lambda)
    adv_int, ret_int = ppo.gae(cfg.reward_scale * r_int, values[..., 1], next_values[..., 1], tr["done"], tr["truncation"],
                               cfg.gamma, cfg.gae_lambda)
    # Each advantage is standardised on its own (their scales differ), then mixed per skill:
    # A = σ(λ_z)·A_ext + (1 − σ(λ_z))·A_int for z ≥ 1; skill 0 gets A_ext only.
    w = diversity.extrinsic_weight(state.lagrange)[skills]                             # [E]
    advantage = w * ppo.standardize(adv_ext) + (1.0 - w) * ppo.standardize(adv_int)

    n = T * E
    flat = lambda x: x.reshape((n,) + x.shape[2:])
    log_std = jnp.broadcast_to(actor_params["params"]["log_std"], (n, self.action_size))
    data = ppo.Batch(obs=flat(tr["obs"]), skill=flat(jnp.broadcast_to(skills, (T, E))), u=flat(tr["u"]),
                     log_prob=flat(tr["log_prob"]), mean=flat(tr["mean"]), log_std=log_std,
                     advantage=flat(advantage), returns=flat(jnp.stack([ret_ext, ret_int], -1)),
                     values=flat(values))
    loss_fn = lambda p, b: ppo.ppo_loss(p, normalizer, b, self.actor, self.critic, K, cfg.clip_eps,
                                        cfg.value_clip, cfg.entropy_coef, cfg.value_coef, cfg.obs_clip,
                                        cfg.action_dist)
    mb = n // cfg.num_minibatches

    def sgd_step(learner, batch):
      learner, _, m = nets.gradient_step(learner, self.optimizer, loss_fn, batch)
      if cfg.adaptive_lr:
        opt_state = learner.opt_state
        lr = ppo.adapt_lr(opt_state.hyperparams["learning_rate"], m["kl"], cfg.desired_kl, *cfg.lr_bounds)
        learner = learner.replace(opt_state=opt_state._replace(
            hyperparams={**opt_state.hyperparams, "learning_rate": lr}))
      return learner, m

    def epoch(carry, k):
      perm = jax.random.permutation(k, n)
      batches = jax.tree.map(lambda x: x[perm].reshape((cfg.num_minibatches, mb) + x.shape[1:]), data)
      return jax.lax.scan(sgd_step, carry, batches)

    learner, sgd_metrics = jax.lax.scan(
        epoch, nets.Learner(state.params, state.opt_state), jax.random.split(k_sgd, cfg.num_epochs))
    params, opt_state = learner.params, learner.opt_state

    # Lagrange: v̄_z tracks the per-skill mean extrinsic reward per step (the average-reward
    # return; the constraint is a ratio, so its scale does not matter).
    skill_reward = diversity.per_skill_mean(tr["reward"], skills, K)                  # [K]
    lagrange = diversity.update_lagrange(state.lagrange, skill_reward, cfg.alpha, cfg.value_decay,
                                         cfg.lagrange_lr, cfg.lagrange_clip)
    # Normalisation statistics move after the update, so that every quantity of this iteration
    # (behaviour log-probs, values, losses) used the same normalisation.
    normalizer = ppo.update_normalizer(normalizer, tr["obs"])

    # Metrics of this iteration.
    onehot = jax.nn.one_hot(skills, K)                                                 # [E, K]
    ended = jnp.einsum("te,ek->k", tr["done"], onehot)
    ep_ret = jnp.einsum("te,ek->k", tr["done"] * tr["ep_return"], onehot) / jnp.maximum(ended, 1.0)
    track = diversity.per_skill_mean(jnp.abs(tr["projection"][..., 0] - tr["command"][..., 0]), skills, K)
    _, sf_dist = diversity.nearest_other(sf.psi)
    pairwise = jnp.linalg.norm(sf.psi[:, None] - sf.psi[None], axis=-1)
    metrics = dict(
        episode_return=jnp.where(ended > 0, ep_ret, jnp.nan), episodes_ended=ended,
        reward_ext=skill_reward, reward_int=diversity.per_skill_mean(r_int, skills, K),
        tracking_error=track, base_height=diversity.per_skill_mean(tr["base_height"], skills, K),
        sigma_lambda=diversity.extrinsic_weight(lagrange), v_bar=lagrange.v_bar,
        sf_nearest_distance=sf_dist, sf_mean_pairwise_distance=jnp.sum(pairwise) / (K * (K - 1)),
        termination_rate=jnp.mean(tr["done"] * (1 - tr["truncation"])),
        learning_rate=opt_state.hyperparams["learning_rate"],
        **{k: jnp.mean(v) for k, v in sgd_metrics.items()})
    state = TrainState(params=params, opt_state=opt_state, normalizer=normalizer, sf=sf, lagrange=lagrange,
                       env=env_carry, key=key, iteration=state.iteration + 1)
    return state, metrics

  def run(self, state: TrainState, num_iterations: int):
    """`num_iterations` iterations in one jitted lax.scan; metrics stacked `[num_iterations, ...]`."""
    if num_iterations not in self._run:
      shard = self.shardings(state)

      def many(s):
        return jax.lax.scan(lambda c, _: self.iteration(c), s, None, length=num_iterations)
      self._run[num_iterations] = jax.jit(many, in_shardings=(shard,),
                                          out_shardings=(shard, NamedSharding(self.mesh, P())), donate_argnums=0)
    return self._run[num_iterations](state)


# --- host loop -------------------------------------------------------------------------------------

def _scalars(prefix: str, value) -> dict[str, float]:
  v = np.asarray(value)
  if v.ndim == 0:
    return {prefix: float(v)}
  return {f"{prefix}/skill_{i}": float(x) for i, x in enumerate(v.reshape(-1))}


def _truncate_log(path: Path, iteration: int) -> None:
  """Drops records past `iteration` (logged after the checkpoint a resumed run restarts from)."""
  from doi_jax import runs
  runs.truncate_log(path, "iteration", iteration)


def train(env, cfg: DominoConfig, out_dir, progress: bool = True, stop_after: int | None = None) -> Trainer:
  """Trains (or resumes) into `out_dir` (policies/, resume/, metrics.jsonl, tb/, done.json).

  `stop_after`: stop (as if interrupted) once this many iterations are done — for tests.
  Returns the Trainer (its `policy` acts with the saved checkpoints).
  """
  from tqdm import tqdm
  from doi_jax import runs
  from doi_jax.fileio import JsonlWriter, write_json

  out = Path(out_dir)
  trainer = Trainer(env, cfg)
  ckpts = Checkpoints(out)
  if (out / "done.json").exists():  # finished (here or in the folder a collection draws from): nothing to train
    return trainer
  n_total = cfg.num_iterations
  bad = [i for i in cfg.checkpoint_iters if not 0 <= i <= n_total]
  if bad:
    raise UserError(f"domino.checkpoint_iters {bad} lie outside [0, domino.num_iterations={n_total}]")
  # One scan length for every call (one compile): the largest that hits every logging,
  # checkpoint and resume iteration.
  chunk = math.gcd(cfg.log_every, cfg.resume_every, n_total, *cfg.checkpoint_iters)
  key = jax.random.PRNGKey(cfg.seed)
  abstract = jax.eval_shape(trainer.init, key)
  shard = trainer.shardings(abstract)
  state = ckpts.restore_resume(jax.tree.map(lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s),
                                            abstract, shard))
  if state is None:
    # Only the portable checkpoint came along (another machine): same learners, new env resets.
    state = ckpts.restore_portable(trainer, abstract, shard)
    if state is not None:
      print(f"domino: resuming from {out / 'resume_portable'} at iteration {int(state.iteration)} "
            "(learners only: the envs restart from fresh resets)", flush=True)
  if state is None:
    state = trainer.init_sharded(key)
  it = int(state.iteration)
  if it == 0 and 0 in cfg.checkpoint_iters:
    ckpts.save_policy(state, 0)
  steps_per_iter = cfg.num_envs * cfg.unroll_length
  _truncate_log(out / "metrics.jsonl", it)
  writer, tb = JsonlWriter(out / "metrics.jsonl"), runs.tb_writer(out / "tb", it)
  bar = tqdm(total=n_total, initial=it, desc="domino", unit="it", disable=not progress, dynamic_ncols=True)
  try:
    while it < n_total:
      if stop_after is not None and it >= stop_after:
        raise KeyboardInterrupt
      t0 = time.perf_counter()
      state, metrics = trainer.run(state, chunk)
      metrics = jax.device_get(metrics)
      dt = time.perf_counter() - t0
      sps = chunk * steps_per_iter / dt
      for i in range(chunk):
        it += 1
        if it % cfg.log_every and it != n_total:
          continue
        rec = {"iteration": it, "env_steps": it * steps_per_iter, "steps_per_s": sps, "time": time.time()}
        # NaN (no episode of a skill ended in this iteration) is logged as null / skipped.
        rec.update({k: runs.json_floats(v[i]) for k, v in metrics.items()})
        writer.write(rec)
        for k, v in metrics.items():
          for name, x in _scalars(k, v[i]).items():
            if math.isfinite(x):
              tb.add_scalar(name, x, it)
        tb.add_scalar("steps_per_s", sps, it)
      bar.update(chunk)
      bar.set_postfix(steps_s=f"{sps:,.0f}", ret0=f"{float(metrics['reward_ext'][-1][0]):.3f}")
      if it in cfg.checkpoint_iters:
        ckpts.save_policy(state, it)
      if it % cfg.resume_every == 0 or it == n_total:
        ckpts.save_resume(state, it)
    write_json(out / "done.json", {"iterations": n_total, "checkpoint_iters": list(cfg.checkpoint_iters)})
  finally:
    bar.close()
    writer.close()
    tb.close()
    ckpts.close()
  return trainer


def load_policies(trainer: Trainer, out_dir, steps) -> list:
  """The saved (actor params, normaliser) of each checkpoint iteration in `steps`."""
  key = jax.random.PRNGKey(0)
  abstract = jax.eval_shape(trainer.init_policy, key)
  if not (Path(out_dir) / "policies").is_dir():
    raise UserError(f"{out_dir}/policies: missing; delete {out_dir} (or use --force) to retrain")
  ckpts = Checkpoints(Path(out_dir), read_only=True)
  try:
    missing = [s for s in steps if s not in ckpts.policies.all_steps()]
    if missing:
      raise UserError(f"{out_dir}/policies lacks the checkpoints of iterations {missing}; "
                      f"delete {out_dir} (or use --force) to retrain")
    return [ckpts.restore_policy(abstract, s) for s in steps]
  finally:
    ckpts.close()
