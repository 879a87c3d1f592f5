"""Model-predictive control over learnt skills (DADS §4, "latent-space planning"), for reaching a goal in the skill
space without any training on the task.

At every replanning the planner refines a sequence of `horizon` skills by MPPI: it samples `candidates` sequences
around the current mean, predicts each one's skill-space trajectory by chaining the skill dynamics' mean prediction
(`primitive_steps` steps per skill), scores it by the summed negative distance to the goal, and moves the mean to the
exp(γ · score)-weighted average (smoothed by β). The first skill of the plan then runs in the env for
`primitive_steps` steps with the deterministic policy, and the planner starts again from where the env got to. One
episode is a `lax.scan` over replannings; episodes are vmapped over goals.

Baseline in the same program: the same episodes with a skill drawn from the prior at every replanning (what the
skills do without a plan).

Shapes: G goals, H horizon, N candidates, Z skill size, S skill-space size, P = primitive_steps.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp

from doi_jax.dads.config import PlanConfig
from doi_jax.errors import UserError


def validate(pcfg: PlanConfig, episode_length: int) -> None:
  for f in ("horizon", "primitive_steps", "candidates", "refine_steps"):
    if getattr(pcfg, f) < 1:
      raise UserError(f"--{f.replace('_', '-')} must be >= 1 (got {getattr(pcfg, f)})")
  if pcfg.primitive_steps > episode_length:
    raise UserError(f"--primitive-steps {pcfg.primitive_steps} is longer than the run's episodes ({episode_length} "
                    "steps)")
  if not 0 < pcfg.smoothing <= 1:
    raise UserError(f"--smoothing must lie in (0, 1] (got {pcfg.smoothing})")
  for f in ("init_std", "mppi_gamma"):
    v = getattr(pcfg, f)
    if not (math.isfinite(v) and v >= 0):
      raise UserError(f"--{f.replace('_', '-')} must be a finite number >= 0 (got {v})")


def step_until_done(env, state, action):
  """One env step, or none once the episode has ended (a terminating env's state stays where it ended)."""
  nstate = env.step(state, action)
  ended = state.done > 0
  return jax.tree.map(lambda old, new: jnp.where(ended.reshape(ended.shape + (1,) * (new.ndim - ended.ndim)),
                                                 old, new), state, nstate)


def predicted_return(skills, s0, plans, goal, primitive_steps: int):
  """Σ_t −‖ŝ_t − goal‖ of each skill sequence `plans [N, H, Z]` from `s0 [S]`, chaining the skill dynamics: [N]."""
  N, H, _ = plans.shape

  def primitive(s, z):                                   # s [N, S], z [N, Z]
    def step(s, _):
      s = skills.predict(s, z)
      return s, -jnp.linalg.norm(s - goal, axis=-1)
    return jax.lax.scan(step, s, None, length=primitive_steps)

  s = jnp.broadcast_to(s0, (N,) + s0.shape)
  _, rewards = jax.lax.scan(primitive, s, jnp.swapaxes(plans, 0, 1))    # [H, P, N]
  return rewards.sum(axis=(0, 1))


def refine(skills, pcfg: PlanConfig, s0, goal, mean, key):
  """`refine_steps` MPPI refinements of the plan mean [H, Z] from s0 toward goal; returns (mean, best score per
  refinement [refine_steps])."""

  def one(mean, k):
    noise = jax.random.normal(k, (pcfg.candidates,) + mean.shape)
    plans = jnp.clip(mean[None] + pcfg.init_std * noise, -1.0, 1.0)
    ret = predicted_return(skills, s0, plans, goal, pcfg.primitive_steps)
    w = jax.nn.softmax(pcfg.mppi_gamma * (ret - ret.max()))
    new = jnp.einsum("n,nhz->hz", w, plans)
    return pcfg.smoothing * new + (1.0 - pcfg.smoothing) * mean, ret.max()

  return jax.lax.scan(one, mean, jax.random.split(key, pcfg.refine_steps))


def episode(skills, env, pcfg: PlanConfig, goal, key, episode_length: int, planned: bool = True) -> dict[str, Any]:
  """One episode toward `goal [S]`: planned (MPC) or with a prior skill per replanning. Returns the skill-space
  trajectory `s [T+1, S]` (start included), the poses `qpos [T+1, nq]` (for videos), the skills run `[R, Z]` and
  the final distance."""
  trainer = skills.trainer
  Z = skills.cfg.skill_dim
  replans = episode_length // pcfg.primitive_steps
  k_reset, k_plan = jax.random.split(key)
  state = env.reset(k_reset)
  s_start = trainer.skill_state(state)

  def replan(carry, inp):
    state, mean = carry
    i, k = inp
    s0 = trainer.skill_state(state)
    if planned:
      mean, _ = refine(skills, pcfg, s0, goal, mean, k)
      z = mean[0]
      mean = jnp.concatenate([mean[1:], jnp.zeros((1, Z))], axis=0)
    else:
      z = jax.random.uniform(k, (Z,), minval=-1.0, maxval=1.0)

    def step(state, _):
      action = skills.act(state.obs[None], z[None])[0]
      state = step_until_done(env, state, action)
      return state, (trainer.skill_state(state), state.info["qpos"])

    state, traj = jax.lax.scan(step, state, None, length=pcfg.primitive_steps)
    return (state, mean), (traj, z)

  mean0 = jnp.zeros((pcfg.horizon, Z))
  keys = jax.random.split(k_plan, replans)
  (_, _), ((traj, qtraj), zs) = jax.lax.scan(replan, (state, mean0), (jnp.arange(replans), keys))
  s = jnp.concatenate([s_start[None], traj.reshape((-1,) + s_start.shape)], axis=0)
  q0 = state.info["qpos"]
  qpos = jnp.concatenate([q0[None], qtraj.reshape((-1,) + q0.shape)], axis=0)
  return {"s": s, "qpos": qpos, "skills": zs, "final_distance": jnp.linalg.norm(s[-1] - goal),
          "min_distance": jnp.min(jnp.linalg.norm(s[1:] - goal, axis=-1))}   # the start does not count


def run(skills, pcfg: PlanConfig, goals, episode_length: int | None = None):
  """Planned and prior-skill episodes toward every goal `goals [G, S]` (one jitted, vmapped program):
  {"planned": {...}, "prior_skills": {...}} of stacked `episode` outputs [G, ...]."""
  env = skills.trainer.env
  T = int(episode_length or skills.cfg.episode_length)
  validate(pcfg, T)
  keys = jax.random.split(jax.random.PRNGKey(pcfg.seed), goals.shape[0])

  @jax.jit
  def both(goals, keys):
    planned = jax.vmap(lambda g, k: episode(skills, env, pcfg, g, k, T, True))(goals, keys)
    prior = jax.vmap(lambda g, k: episode(skills, env, pcfg, g, k, T, False))(goals, keys)
    return {"planned": planned, "prior_skills": prior}

  return jax.device_get(both(jnp.asarray(goals, jnp.float32), keys))
