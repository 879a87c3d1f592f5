"""The DOI trainer: pre-compute (SMODICE expert), the outer DOI step, and the chunked run.

Everything here is pure and runs on the device:
  precompute(key, data)                    -> ExpertState, per-step metrics
  outer_step(state, t, sweep, log_eta_E, data) -> DOIState, metrics     (Phase 1 → 2 → 3)
  run_chunk(states[E], sweep[E], log_eta_E, data, start) = jax.vmap over the sweep of a
    `lax.scan` of outer steps t = start .. start + n − 1; the host calls it once per chunk to
    write metrics and checkpoints, so the whole ε (or fixed-σ) sweep is one compiled program.
The key of outer step t is fold_in(run_key, t): a resumed run draws the same numbers as an
uninterrupted one. Every sweep entry uses the same keys (common random numbers).

Rows: rewards and η are evaluated on each batch's rows, and η's normaliser, φ_z and the logged
diversity on `ratio_rows` statistics rows per outer step, so a step's cost does not grow with
|D_O|; a dataset of at most `ratio_rows` rows uses all of them and whole-dataset tables instead.

Sharding: the dataset is resident and replicated on a 1-D mesh (axis "data"); each batch's
row indices are constrained to be split over "data", so the gathered batch, the per-row
losses and the passes over many rows are data-parallel (XLA inserts the gradient all-reduce).
The same code runs on 1 or N devices (and hosts, see doi_jax/train.py).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from doi_jax.doi import classifier, dice, discriminator, lagrange, policy
from doi_jax.doi.config import DOIConfig
from doi_jax.doi.networks import Classifier, DiscriminatorEnsemble, SkillValues, TanhGaussianPolicy
from doi_jax.nets import Learner, init_learner


class Data(struct.PyTreeNode):
  """The dataset on the device (observations standardised with D_O's statistics)."""
  obs: jax.Array           # f32 [N, D]
  next_obs: jax.Array      # f32 [N, D]
  actions: jax.Array       # f32 [N, A]
  not_terminal: jax.Array  # f32 [N]: 0 on a true termination (a time-out bootstraps)
  proj: jax.Array          # f32 [N, P]: Π(s) (standardised)
  init_idx: jax.Array      # i32 [N0]: rows that start an episode
  expert_proj: jax.Array   # f32 [M, P]: Π(s) of the expert states
  disc_proj: jax.Array     # f32 [N, Q]: what the discriminator sees (Π(s) unless a separate projection is given)


class ExpertState(struct.PyTreeNode):
  """Pre-computed SMODICE expert: classifier (R_E = logit), V_E, π_E."""
  classifier: Learner
  value: Learner
  policy: Learner


class DOIState(struct.PyTreeNode):
  """One sweep entry's DOI learners: V_z, the discriminator ensemble, π(a|s,z), μ_z."""
  value: Learner
  disc: Learner
  policy: Learner
  mu: Learner


@dataclasses.dataclass(frozen=True)
class Normalizer:
  """Observation standardisation from D_O; kept with the checkpoint."""
  mean: np.ndarray  # [D]
  std: np.ndarray   # [D]

  @staticmethod
  def fit(observations: np.ndarray) -> "Normalizer":
    obs = np.asarray(observations, np.float64)
    std = obs.std(axis=0)
    # A constant feature (e.g. a fixed command) keeps scale 1: dividing by ~0 would blow up any
    # state that differs from it (an expert or evaluation state).
    std = np.where(std < 1e-6, 1.0, std)
    return Normalizer(obs.mean(axis=0).astype(np.float32), std.astype(np.float32))

  def __call__(self, x):
    return (x - self.mean) / self.std


def make_mesh(num_devices: int | None = None) -> Mesh:
  """A 1-D mesh over the first `num_devices` devices (all when None), axis "data"."""
  devices = jax.devices()
  n = len(devices) if num_devices is None else num_devices
  return Mesh(np.array(devices[:n]), ("data",))


def put_data(offline, expert, projection: np.ndarray, norm: Normalizer, mesh: Mesh,
             disc_projection: np.ndarray | None = None) -> Data:
  """numpy dataset -> `Data` replicated on the mesh (works across hosts: built per shard). `disc_projection`: the
  observation columns the discriminator sees (None: Π(s)'s, `projection`)."""
  proj = np.asarray(projection, np.int64)
  obs = norm(offline.observations).astype(np.float32)
  arrays = dict(
      obs=obs,
      next_obs=norm(offline.next_observations).astype(np.float32),
      actions=np.asarray(offline.actions, np.float32),
      not_terminal=(~np.asarray(offline.terminals, bool)).astype(np.float32),
      proj=obs[:, proj],
      init_idx=np.flatnonzero(offline.init_mask).astype(np.int32),
      expert_proj=norm(expert.observations).astype(np.float32)[:, proj])
  if disc_projection is not None:
    arrays["disc_proj"] = obs[:, np.asarray(disc_projection, np.int64)]
  sharding = NamedSharding(mesh, P())
  dev = {k: jax.make_array_from_callback(v.shape, sharding, lambda i, v=v: v[i]) for k, v in arrays.items()}
  dev.setdefault("disc_proj", dev["proj"])  # the discriminator sees Π(s): the same device buffer
  return Data(**dev)


class Trainer:
  """Networks, optimisers and the pure device functions of one configuration.

  `obs_dim`, `act_dim`, `proj_dim`, `num_rows` fix the shapes (`disc_proj_dim`: the discriminator's input, Π(s)'s
  size unless it sees other columns); `mesh` the devices.
  """

  def __init__(self, cfg: DOIConfig, obs_dim: int, act_dim: int, proj_dim: int, num_rows: int,
               mesh: Mesh, disc_proj_dim: int | None = None):
    self.cfg, self.mesh = cfg, mesh
    self.obs_dim, self.act_dim, self.proj_dim, self.num_rows = obs_dim, act_dim, proj_dim, num_rows
    self.disc_proj_dim = proj_dim if disc_proj_dim is None else disc_proj_dim
    self.ndev = mesh.devices.size
    if cfg.batch_size % self.ndev:
      from doi_jax.errors import UserError
      raise UserError(f"--batch-size {cfg.batch_size} must be a multiple of the {self.ndev} devices")
    z = cfg.num_skills
    self.use_disc = cfg.variant == "doi"
    self.value_net = SkillValues(z, cfg.value_hidden, zero_init=cfg.skill_value_init == "zero")
    self.expert_value_net = SkillValues(1, cfg.value_hidden)
    self.policy_net = TanhGaussianPolicy(act_dim, cfg.policy_hidden)
    self.classifier_net = Classifier(cfg.classifier_hidden)
    self.disc_net = DiscriminatorEnsemble(cfg.disdain_members, z, cfg.disc_hidden)
    self.tx = {k: optax.adam(getattr(cfg, f"{k}_lr"))
               for k in ("value", "policy", "disc", "classifier", "mu")}
    # Per-row quantities (rewards, η) as tables over D_O when one outer step's statistics pass
    # covers the dataset anyway; else computed on each batch's rows (a large D_O).
    self.tabulate = num_rows <= cfg.ratio_rows
    self.chunk = max(self.ndev, min(_round_up(cfg.eval_chunk, self.ndev),
                                    _round_up(num_rows, self.ndev)))
    self.steps = dict(
        value=dice.make_step(self.value_net.apply, self.tx["value"], cfg.gamma),
        expert_value=dice.make_step(self.expert_value_net.apply, self.tx["value"], cfg.gamma),
        policy=policy.make_step(self.policy_net.apply, self.tx["policy"]),
        disc=discriminator.make_step(self.disc_net.apply, self.tx["disc"]),
        classifier=classifier.make_step(self.classifier_net.apply, self.tx["classifier"],
                                        cfg.gp_weight),
    )
    self.phase3 = lagrange.make_phase3(self.tx["mu"], cfg.grad_steps, cfg.mu_clip)
    # Compiled entry points, kept on the (cached, see get_trainer) trainer so that a second run
    # of the same configuration in one process (resume, sweep scripts, tests) compiles nothing.
    self.precompute_jit = jax.jit(self.precompute)
    self.expert_log_ratios_jit = jax.jit(self.expert_log_ratios)
    self.final_log_ratios_jit = jax.jit(self.final_log_ratios)
    self._chunk_jits: dict[int, Any] = {}

  def chunk_jit(self, num_steps: int):
    """jit(run_chunk) for `num_steps` outer steps (states donated)."""
    if num_steps not in self._chunk_jits:
      self._chunk_jits[num_steps] = jax.jit(
          functools.partial(self.run_chunk, num_steps=num_steps), donate_argnums=0)
    return self._chunk_jits[num_steps]

  # ---------------------------------------------------------------- helpers
  def shard_rows(self, idx: jax.Array) -> jax.Array:
    """Splits a [B] index vector (and so everything gathered with it) over the "data" axis."""
    return jax.lax.with_sharding_constraint(idx, NamedSharding(self.mesh, P("data")))

  def sample(self, key: jax.Array, n: int | jax.Array, size: int) -> jax.Array:
    return self.shard_rows(jax.random.randint(key, (size,), 0, n))

  def over_rows(self, fn, idx: jax.Array):
    """fn(idx [C]) -> pytree of [..., C] arrays, mapped over the rows `idx` [n] in chunks -> [..., n]."""
    n, c = idx.shape[0], self.chunk
    nc = math.ceil(n / c)
    padded = jnp.concatenate([idx, jnp.broadcast_to(idx[-1:], (nc * c - n,))]).reshape(nc, c)
    out = jax.lax.map(lambda i: fn(self.shard_rows(i)), padded)
    return jax.tree.map(lambda x: jnp.moveaxis(x, 0, -2).reshape(x.shape[1:-1] + (nc * c,))[..., :n], out)

  def over_dataset(self, fn, n: int):
    """fn(idx [C]) -> pytree of [..., C] arrays, mapped over all n rows in chunks -> [..., n]."""
    return self.over_rows(fn, jnp.arange(n, dtype=jnp.int32))

  def stats_rows(self, key: jax.Array) -> jax.Array:
    """The rows [S] that estimate η's normaliser, φ_z and the logged diversity in one outer step:
    all rows when the dataset has at most `ratio_rows`, else `ratio_rows` drawn uniformly."""
    if self.num_rows <= self.cfg.ratio_rows:
      return jnp.arange(self.num_rows, dtype=jnp.int32)
    return jax.random.randint(key, (self.cfg.ratio_rows,), 0, self.num_rows)

  def per_row(self, fn):
    """fn(idx) -> [..., B] as a row function: a table over D_O gathered per batch (`tabulate`,
    cheaper when the steps of a phase touch more rows than the dataset has) or fn itself."""
    if not self.tabulate:
      return fn
    table = self.over_dataset(fn, self.num_rows)
    return lambda i: jax.tree.map(lambda x: x[..., i], table)

  def scan_steps(self, step, learner, make_batch, key, num_steps: int):
    """K gradient steps of `step(learner, batch, key)`, each on a fresh batch; metrics averaged."""
    def body(l, k):
      kb, ks = jax.random.split(k)
      l, m = step(l, make_batch(kb), ks)
      return l, m
    learner, metrics = jax.lax.scan(body, learner, jax.random.split(key, num_steps))
    return learner, jax.tree.map(lambda x: jnp.mean(x, axis=0), metrics)

  def value_batch(self, data: Data, key: jax.Array, reward_rows) -> dict:
    """Phase-1 batch: transitions and initial states; reward_rows(idx) -> [Z, B]."""
    k1, k2 = jax.random.split(key)
    idx = self.sample(k1, self.num_rows, self.cfg.batch_size)
    i0 = data.init_idx[self.sample(k2, data.init_idx.shape[0], self.cfg.batch_size)]
    return dict(obs=data.obs[idx], next_obs=data.next_obs[idx], not_terminal=data.not_terminal[idx],
                init_obs=data.obs[i0], reward=reward_rows(idx))

  def residual_rows(self, value_params, value_apply, reward_rows, data: Data):
    """i -> (e [Z, B], extra) for rows i, where reward_rows(i) -> (R [Z, B], extra)."""
    def fn(i):
      r, extra = reward_rows(i)
      v = value_apply(value_params, jnp.concatenate([data.obs[i], data.next_obs[i]], axis=0))
      c = i.shape[0]
      return dice.residuals(r, v[:, :c], v[:, c:], data.not_terminal[i], self.cfg.gamma), extra
    return fn

  # ---------------------------------------------------------------- pre-compute
  def init_expert(self, key: jax.Array) -> ExpertState:
    k1, k2, k3 = jax.random.split(key, 3)
    d, p = jnp.zeros((1, self.obs_dim)), jnp.zeros((1, self.proj_dim))
    return ExpertState(
        classifier=init_learner(self.classifier_net.init(k1, p), self.tx["classifier"]),
        value=init_learner(self.expert_value_net.init(k2, d), self.tx["value"]),
        policy=init_learner(self.policy_net.init(k3, d, jnp.zeros((1, 1))), self.tx["policy"]))

  def expert_reward(self, es: ExpertState, data: Data) -> jax.Array:
    """R_E(s) = κ · classifier logit of Π(s): [N]. κ = expert_reward_scale (1 in SMODICE), or with
    expert_reward_gap > 0 the κ of `expert_reward_kappa`."""
    return self.expert_reward_kappa_gap(es, data)[0]

  def expert_reward_kappa_gap(self, es: ExpertState, data: Data) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(R_E [N], κ [], start gap []) from one pass of the classifier over D_O. The start gap is E_{D_E}[R_E] − E_{s0 ∈ D_O}[R_E], how many nats a step on
    the expert's states is worth over a step at the episode starts (the quantity `expert_reward_gap` sets)."""
    logit = self.over_dataset(lambda i: self.classifier_net.apply(es.classifier.params, data.proj[i]),
                              self.num_rows)
    delta = jnp.mean(self.classifier_net.apply(es.classifier.params, data.expert_proj)) - jnp.mean(logit[data.init_idx])
    kappa = self.expert_reward_kappa(delta)
    return kappa * logit, kappa, kappa * delta

  def expert_reward_kappa(self, delta: jax.Array) -> jax.Array:
    """κ of R_E = κ · logit, for δ = E_{D_E}[logit] − E_{s0 ∈ D_O}[logit]. With expert_reward_gap = g > 0:
    κ = min(g / δ, expert_reward_scale_max), so that the expert's states are worth g nats more per step than the
    episode starts (docs/why_policies_walk.md: at a start state shared by every behaviour, the KL-regularised
    optimum leaves it with a probability that grows with this gap, and a deterministic policy walks off only for
    g ≳ 8). The cap keeps a classifier that barely tells the expert from the starts (δ ≈ 0) from blowing R_E up;
    expert_reward_scale is used when the expert does not score above the starts at all."""
    cfg = self.cfg
    if cfg.expert_reward_gap <= 0:
      return jnp.asarray(cfg.expert_reward_scale, jnp.float32)
    kappa = jnp.minimum(cfg.expert_reward_gap / jnp.maximum(delta, 1e-3), cfg.expert_reward_scale_max)
    return jnp.where(delta > 1e-3, kappa, cfg.expert_reward_scale)

  def expert_log_ratios(self, es: ExpertState, data: Data) -> jax.Array:
    """log η_E [N], normalised over D_O."""
    return self.single_log_ratios(es.value.params, self.expert_reward(es, data), data)

  def single_log_ratios(self, value_params, reward: jax.Array, data: Data) -> jax.Array:
    """log η [N] over D_O of a one-skill value net (V_E's shape) for a reward [N]."""
    rows = self.residual_rows(value_params, self.expert_value_net.apply,
                              lambda i: (reward[i][None], ()), data)
    e, _ = self.over_dataset(rows, self.num_rows)
    return dice.log_ratios(e, self.cfg.log_ratio_clip)[0]

  def precompute(self, key: jax.Array, data: Data):
    """Classifier → R_E → Phase 1 with R_E → η_E → π_E by η_E-weighted BC. -> (ExpertState, metrics)."""
    cfg = self.cfg
    k0, k1, k2, k3 = jax.random.split(key, 4)
    es = self.init_expert(k0)
    b = cfg.batch_size

    warm = int(cfg.gp_warmup * cfg.classifier_steps)

    def cls_batch(k, i):
      ke, ko = jax.random.split(k)
      return {"expert": data.expert_proj[self.sample(ke, data.expert_proj.shape[0], b)],
              "offline": data.proj[self.sample(ko, self.num_rows, b)],
              "gp_scale": classifier.gp_schedule(1.0, warm, i)}
    cls, m_cls = self._scan_log(self.steps["classifier"], es.classifier, cls_batch, k1,
                                cfg.classifier_steps, with_index=True)
    es = es.replace(classifier=cls)
    r_e, r_e_kappa, r_e_gap = self.expert_reward_kappa_gap(es, data)
    val, m_val = self._scan_log(self.steps["expert_value"], es.value,
                                lambda k: self.value_batch(data, k, lambda i: r_e[i][None]), k2,
                                cfg.expert_value_steps)
    es = es.replace(value=val)
    log_eta_e = self.expert_log_ratios(es, data)

    bc_w = self.bc_weights(jnp.exp(log_eta_e))
    sampling = cfg.bc_sampling if cfg.expert_bc_sampling is None else cfg.expert_bc_sampling
    cdf = jnp.cumsum(bc_w / jnp.max(bc_w)) if sampling == "resample" else None

    def bc_batch(k):
      if cdf is not None:  # rows ∝ w, unweighted
        i = self.shard_rows(draw_rows(k, cdf, (b,)))
        return {"obs": data.obs[i], "actions": data.actions[i], "weights": jnp.ones((1, b))}
      i = self.sample(k, self.num_rows, b)
      return {"obs": data.obs[i], "actions": data.actions[i], "weights": bc_w[i][None]}
    pol, m_pol = self._scan_log(self.steps["policy"], es.policy, bc_batch, k3, cfg.expert_policy_steps)
    es = es.replace(policy=pol)
    metrics = {"classifier/loss": m_cls["loss"], "classifier/accuracy": m_cls["accuracy"],
               "expert_reward/kappa": jnp.broadcast_to(r_e_kappa, m_cls["loss"].shape),
               "expert_reward/start_gap": jnp.broadcast_to(r_e_gap, m_cls["loss"].shape),
               "expert_ratio/ess_share": jnp.broadcast_to(dice.effective_sample_share(log_eta_e), m_cls["loss"].shape),
               "expert_value/loss": m_val["loss"], "expert_policy/loss": m_pol["loss"]}
    return es, metrics, log_eta_e

  def bc_weights(self, eta: jax.Array) -> jax.Array:
    """The weights of the policies' BC: η, or min(η, bc_weight_clip) (η stays what the ratios and the
    discriminator use)."""
    c = self.cfg.bc_weight_clip
    return jnp.minimum(eta, c) if c > 0 else eta

  def _scan_log(self, step, learner, make_batch, key, num_steps, with_index: bool = False):
    """Like scan_steps but keeps the per-step metrics (the pre-compute logs its curves)."""
    def body(l, ki):
      k, i = ki
      kb, ks = jax.random.split(k)
      return step(l, make_batch(kb, i) if with_index else make_batch(kb), ks)
    return jax.lax.scan(body, learner, (jax.random.split(key, num_steps), jnp.arange(num_steps)))

  # ---------------------------------------------------------------- DOI
  def init_doi(self, key: jax.Array) -> DOIState:
    cfg = self.cfg
    k1, k2, k3 = jax.random.split(key, 3)
    d, p = jnp.zeros((1, self.obs_dim)), jnp.zeros((1, self.disc_proj_dim))
    mu = jnp.full((cfg.num_skills,), cfg.mu_init, jnp.float32)
    values = self.value_net.init(k1, d)
    if not self.use_disc:
      # SMODICE†: every skill solves the same problem (R_z = log η_E); one shared initialisation
      # makes them identical, so η_z is one answer for all z rather than Z noisy copies of it.
      values = jax.tree.map(lambda x: jnp.broadcast_to(x[:1], x.shape), values)
    return DOIState(
        value=init_learner(values, self.tx["value"]),
        disc=init_learner(self.disc_net.init(k2, p), self.tx["disc"]),
        policy=init_learner(self.policy_net.init(k3, d, jnp.zeros((1, cfg.num_skills))),
                            self.tx["policy"]),
        mu=init_learner(mu, self.tx["mu"]))

  def policy_from_expert(self, policy: Learner, expert_policy: Learner) -> Learner:
    """The skill policy with π_E's weights: the first layer's rows for the observation are π_E's, and each skill's
    one-hot row is π_E's row for its constant input 1, so π(a|s,z) = π_E(a|s) for every z. Fresh optimiser state."""
    z = self.cfg.num_skills

    def copy(skill_leaf, expert_leaf):
      if skill_leaf.shape == expert_leaf.shape:
        return expert_leaf
      # the first Dense kernel: [obs_dim + Z, h] from π_E's [obs_dim + 1, h]
      chex.assert_shape(skill_leaf, (self.obs_dim + z, None))
      chex.assert_shape(expert_leaf, (self.obs_dim + 1, skill_leaf.shape[1]))
      return jnp.concatenate([expert_leaf[:self.obs_dim], jnp.repeat(expert_leaf[self.obs_dim:], z, axis=0)], 0)
    params = jax.tree.map(copy, policy.params, expert_policy.params)
    return init_learner(params, self.tx["policy"])

  def skill_reward_rows(self, st: DOIState, fixed_sigma: jax.Array, log_eta_e: jax.Array,
                        data: Data):
    """i -> (R_z(s, a) [Z, B] of eq. 19, DISDAIN bonus [B]) for rows i, with the state's
    discriminator and μ: R_z = (1 − σ(μ_z)) · c · disc term + σ(μ_z) · log η_E, or that divided by σ(μ_z)
    (`skill_reward = expert-kl`)."""
    z = self.cfg.num_skills
    if not self.use_disc:  # SMODICE†: σ ≡ 1, the discriminator term vanishes
      return lambda i: (jnp.broadcast_to(log_eta_e[i][None], (z, i.shape[0])), jnp.zeros(i.shape[0]))
    sig = lagrange.sigma(st.mu.params, fixed_sigma)

    def disc_rows(i):
      return discriminator.ensemble_reward(self.disc_net.apply(st.disc.params, data.disc_proj[i]),
                                           self.cfg.disdain_scale)
    disc_rows = self.per_row(disc_rows)

    def fn(i):
      term, bonus = disc_rows(i)
      term = self.cfg.disc_reward_scale * term
      return lagrange.skill_reward(term, log_eta_e[i], sig, self.cfg.skill_reward), bonus
    return fn

  def skill_log_ratios(self, st: DOIState, fixed_sigma, log_eta_e, data) -> jax.Array:
    """log η_z [Z, N] of a state over the whole dataset (normalised over D_O)."""
    rows = self.residual_rows(st.value.params, self.value_net.apply,
                              self.skill_reward_rows(st, fixed_sigma, log_eta_e, data), data)
    e, _ = self.over_dataset(rows, self.num_rows)
    return dice.log_ratios(e, self.cfg.log_ratio_clip)

  def outer_step(self, st: DOIState, t: jax.Array, epsilon: jax.Array, fixed_sigma: jax.Array,
                 log_eta_e: jax.Array, data: Data, run_key: jax.Array):
    """One iteration of Algorithm 1 for one sweep entry. -> (DOIState, metrics)."""
    cfg = self.cfg
    k1, k2, k3 = jax.random.split(jax.random.fold_in(run_key, t), 3)
    z = cfg.num_skills
    # Phase 1 (q, μ fixed): V_z on R_z, then η_z = exp(e_z) / E_{D_O}[exp(e_z)], the mean
    # estimated on the outer step's statistics rows (all of D_O up to `ratio_rows` rows).
    rewards = self.skill_reward_rows(st, fixed_sigma, log_eta_e, data)
    value, m1 = self.scan_steps(self.steps["value"], st.value,
                                lambda k: self.value_batch(data, k, lambda i: rewards(i)[0]), k1,
                                cfg.grad_steps)
    e_rows = self.residual_rows(value.params, self.value_net.apply, rewards, data)
    rows = self.stats_rows(jax.random.fold_in(k3, 1))
    e_s, bonus = self.over_rows(e_rows, rows)
    log_norm = dice.log_mean_exp(e_s)
    log_eta = dice.log_ratios(e_s, cfg.log_ratio_clip, log_norm=log_norm)  # [Z, S]
    chex.assert_shape(log_eta, (z, rows.shape[0]))
    if self.tabulate and self.num_rows <= cfg.ratio_rows:  # statistics rows = D_O in order: a table
      eta_rows = lambda i: log_eta[:, i]
    else:
      eta_rows = lambda i: dice.log_ratios(e_rows(i)[0], cfg.log_ratio_clip, log_norm=log_norm)

    # Phase 2 (η, μ fixed): discriminator ensemble and skill policy on η-weighted data.
    def p2_batch(k):
      i = self.sample(k, self.num_rows, cfg.batch_size)
      return {"obs": data.obs[i], "actions": data.actions[i], "proj": data.disc_proj[i],
              "weights": jnp.exp(eta_rows(i))}

    if cfg.bc_sampling == "resample":  # each skill's BC rows drawn ∝ its (capped) η_z over the statistics rows
      w_s = self.bc_weights(jnp.exp(log_eta))                                  # [Z, S]
      cdf_s = jnp.cumsum(w_s / jnp.max(w_s, axis=1, keepdims=True), axis=1)

    def policy_batch(batch, key):
      if cfg.bc_sampling != "resample":
        return {**batch, "weights": self.bc_weights(batch["weights"])}
      j = rows[jax.vmap(lambda c, k: draw_rows(k, c, (cfg.batch_size,)))(
          cdf_s, jax.random.split(jax.random.fold_in(key, 7), z))]                # [Z, B]
      return {"obs": data.obs[j], "actions": data.actions[j], "weights": jnp.ones(j.shape)}

    def p2_step(carry, batch, key):
      disc, pol = carry
      md = {}
      if self.use_disc:
        disc, md = self.steps["disc"](disc, batch, key)
      pol, mp = self.steps["policy"](pol, policy_batch(batch, key), key)
      return (disc, pol), {"disc": md, "policy": mp}
    (disc, pol), m2 = self.scan_steps(p2_step, (st.disc, st.policy), p2_batch, k2, cfg.grad_steps)

    # Phase 3 (η fixed): φ_z (eq. 18) and the μ update.
    phi = lagrange.kl_estimate(log_eta, log_eta_e[rows])
    mu, m3 = self.phase3(st.mu, {"phi": phi, "epsilon": epsilon, "fixed_sigma": fixed_sigma}, k3)
    new = DOIState(value=value, disc=disc, policy=pol, mu=mu)

    eta = jnp.exp(log_eta)
    pair_l1 = jnp.mean(jnp.abs(eta[:, None] - eta[None]), axis=-1)  # [Z, Z]
    metrics = {
        "sigma_mu": lagrange.sigma(mu.params, fixed_sigma),
        "phi_kl": phi,
        "eta_pair_l1": jnp.sum(pair_l1) / (z * (z - 1)),
        "eta_max": jnp.max(eta, axis=-1),
        "disdain_bonus": jnp.mean(bonus),
        "phase1/loss": m1["loss"],
        "phase2/policy_loss": m2["policy"]["loss"],
        "phase3/mu_loss": m3["loss"],
    }
    if self.use_disc:
      metrics["phase2/disc_loss"] = m2["disc"]["loss"]
      metrics["phase2/disc_weighted_accuracy"] = m2["disc"]["weighted_accuracy"]
    return new, metrics

  def run_chunk(self, states: DOIState, epsilon: jax.Array, fixed_sigma: jax.Array,
                log_eta_e: jax.Array, data: Data, start: jax.Array, run_key: jax.Array,
                num_steps: int):
    """Outer steps start .. start + num_steps − 1 for every sweep entry (vmapped).

    states: DOIState with a leading [E] axis; epsilon, fixed_sigma [E]. Metrics: [E, n, ...].
    """
    def one(st, eps, fs):
      return jax.lax.scan(
          lambda s, t: self.outer_step(s, t, eps, fs, log_eta_e, data, run_key), st,
          start + jnp.arange(num_steps, dtype=jnp.int32))
    return jax.vmap(one)(states, epsilon, fixed_sigma)

  def final_log_ratios(self, states: DOIState, epsilon, fixed_sigma, log_eta_e, data) -> jax.Array:
    """log η [E, Z, N] of the sweep's states."""
    del epsilon
    return jax.vmap(lambda s, f: self.skill_log_ratios(s, f, log_eta_e, data))(states, fixed_sigma)


def draw_rows(key: jax.Array, cdf: jax.Array, shape: tuple[int, ...]) -> jax.Array:
  """Row indices drawn with probability ∝ the increments of `cdf` (a cumulative sum of non-negative weights)."""
  u = jax.random.uniform(key, shape, cdf.dtype) * cdf[-1]
  return jnp.minimum(jnp.searchsorted(cdf, u, side="right"), cdf.shape[0] - 1)


@functools.lru_cache(maxsize=8)
def get_trainer(cfg: DOIConfig, obs_dim: int, act_dim: int, proj_dim: int, num_rows: int,
                mesh: Mesh, disc_proj_dim: int | None = None) -> Trainer:
  """A Trainer per (config, shapes, mesh), reused within the process with its compiled functions."""
  return Trainer(cfg, obs_dim, act_dim, proj_dim, num_rows, mesh, disc_proj_dim)


def stack(tree: Any, n: int) -> Any:
  """Broadcasts every leaf to a leading [n] axis (the sweep starts from one initialisation)."""
  return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), tree)


def _round_up(x: int, m: int) -> int:
  return -(-x // m) * m
