"""What a trained `doi dads` run's skills do: deterministic rollouts of a set of skills, how far apart they end, how
well the skill dynamics predicts them, and the figure of their skill-space trajectories.

Numbers (all measured in one program, baselines included):
  spread              mean pairwise distance between the final skill-space positions of the skills' episodes from the
                      same start (averaged over the starts); beside it the same for the episodes of uniformly random
                      actions (what moving without skills gives)
  displacement        mean distance from start to end, per skill and over the skills
  prediction_error    ‖ŝ − s‖ after `horizon` steps, ŝ chained from the true start with the skill dynamics' mean
                      prediction (the planner's model), over every start of the rollout; beside it the same for a
                      "no-motion" model (ŝ = start), so 1 − ratio is the share of the motion that the model explains
"""

from __future__ import annotations

from itertools import combinations

import jax
import jax.numpy as jnp
import numpy as np


def skill_grid(skill_dim: int, count: int, seed: int = 0) -> np.ndarray:
  """The skills evaluated: for 2-D skills `count` points evenly on the unit circle (z ∈ [-1, 1]²'s inscribed circle,
  the skills' directions) plus the centre; otherwise `count` draws from the prior. [K, Z]."""
  if skill_dim == 2:
    a = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return np.concatenate([np.stack([np.cos(a), np.sin(a)], -1), np.zeros((1, 2))]).astype(np.float32)
  return np.random.default_rng(seed).uniform(-1, 1, (count, skill_dim)).astype(np.float32)


def rollouts(skills, zs, episodes: int, seed: int = 0, episode_length: int | None = None) -> dict:
  """Deterministic rollouts of every skill `zs [K, Z]` from `episodes` reset states, and K × episodes episodes of
  uniform random actions (from the same starts, cycled): {"s": [K, B, T+1, S], "random_s": [K·B, T+1, S]}. An
  episode that terminates stays where it ended."""
  from doi_jax.dads.planner import step_until_done
  trainer, env = skills.trainer, skills.trainer.env
  T = int(episode_length or skills.cfg.episode_length)
  zs = jnp.asarray(zs)
  K = zs.shape[0]

  @jax.jit
  def go(key):
    k_reset, k_rand = jax.random.split(key)
    start = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))              # [B]

    def skill_episode(z):
      def step(st, _):
        a = skills.act(st.obs, jnp.broadcast_to(z, (episodes, z.shape[0])))
        st = jax.vmap(lambda s_, a_: step_until_done(env, s_, a_))(st, a)
        return st, trainer.skill_state(st)
      _, traj = jax.lax.scan(step, start, None, length=T)
      return traj

    traj = jax.vmap(skill_episode)(zs)                                              # [K, T, B, S]

    many = jax.tree.map(lambda x: jnp.concatenate([x] * K, axis=0), start)          # [K·B]

    def rand_step(st, k):
      a = jax.random.uniform(k, (K * episodes, env.action_size), minval=-1.0, maxval=1.0)
      st = jax.vmap(lambda s_, a_: step_until_done(env, s_, a_))(st, a)
      return st, trainer.skill_state(st)
    _, rtraj = jax.lax.scan(rand_step, many, jax.random.split(k_rand, T))           # [T, K·B, S]
    s0 = trainer.skill_state(start)                                                 # [B, S]
    s = jnp.concatenate([jnp.broadcast_to(s0, (K, 1) + s0.shape), traj], axis=1)
    rs = jnp.concatenate([trainer.skill_state(many)[None], rtraj], axis=0)
    return jnp.swapaxes(s, 1, 2), jnp.swapaxes(rs, 0, 1)

  s, rs = jax.device_get(go(jax.random.PRNGKey(seed)))
  assert s.shape[:3] == (K, episodes, T + 1)
  return {"s": np.asarray(s), "random_s": np.asarray(rs)}


def prediction_errors(skills, zs, s, horizon: int) -> dict:
  """Open-loop error of the skill dynamics over `horizon` steps from every start of the rollouts `s [K, B, T+1, S]`."""
  K, B, T1, S = s.shape
  if horizon >= T1:
    raise ValueError(f"horizon {horizon} must be shorter than the rollouts ({T1 - 1} steps)")
  starts = s[:, :, : T1 - horizon]                                           # [K, B, T', S]
  ends = s[:, :, horizon:]
  Tp = starts.shape[2]
  z = np.broadcast_to(np.asarray(zs)[:, None, None], (K, B, Tp, zs.shape[-1]))

  @jax.jit
  def chain(x, z):
    def step(x, _):
      return skills.predict(x, z), None
    return jax.lax.scan(step, x, None, length=horizon)[0]

  pred = np.asarray(chain(jnp.asarray(starts.reshape(-1, S)), jnp.asarray(z.reshape(-1, z.shape[-1]))))
  err = np.linalg.norm(pred.reshape(starts.shape) - ends, axis=-1)
  still = np.linalg.norm(starts - ends, axis=-1)
  return {"model": float(err.mean()), "no_motion": float(still.mean()),
          "explained": float(1.0 - err.mean() / max(still.mean(), 1e-12)), "horizon": int(horizon)}


def mean_pairwise_distance(x: np.ndarray) -> float:
  """Mean distance between the rows of x [K, S] over all pairs."""
  pairs = list(combinations(range(len(x)), 2))
  return float(np.mean([np.linalg.norm(x[i] - x[j]) for i, j in pairs])) if pairs else 0.0


def summarise(skills, zs, ro: dict, horizon: int) -> dict:
  s, rs = ro["s"], ro["random_s"]
  final = s[:, :, -1]                                                         # [K, B, S]
  disp = np.linalg.norm(s[:, :, -1] - s[:, :, 0], axis=-1)                    # [K, B]
  rdisp = np.linalg.norm(rs[:, -1] - rs[:, 0], axis=-1)
  # both spreads are over independent episodes' end points: the K skills from one start (averaged over the B
  # starts), and the B random-action episodes
  return {
      "skills": [{"z": np.asarray(z).tolist(), "final_mean": f.mean(0).tolist(), "final_std": f.std(0).tolist(),
                  "displacement": float(d.mean())} for z, f, d in zip(np.asarray(zs), final, disp)],
      "spread": float(np.mean([mean_pairwise_distance(final[:, b]) for b in range(final.shape[1])])),
      "spread_random_actions": mean_pairwise_distance(rs[:, -1]),
      "displacement": float(disp.mean()),
      "displacement_random_actions": float(rdisp.mean()),
      "prediction_error": prediction_errors(skills, zs, s, horizon),
  }


def _xy(traj):
  """Plot coordinates of skill-space paths [..., T, S]: the first two coordinates, or (time, s) for one."""
  traj = np.asarray(traj)
  if traj.shape[-1] > 1:
    return traj[..., 0], traj[..., 1]
  return np.broadcast_to(np.arange(traj.shape[-2]), traj.shape[:-1]), traj[..., 0]


def _labels(ax, size: int) -> None:
  ax.set_xlabel("skill space [0]" if size > 1 else "step")
  ax.set_ylabel("skill space [1]" if size > 1 else "skill space [0]")
  if size > 1:
    ax.set_aspect("equal", adjustable="datalim")


def plot(ro: dict, zs, path, title: str = "") -> None:
  """Skill-space trajectories (first two coordinates) of every skill, coloured by the skill's direction, with the
  random-action episodes in grey; written to `path` (PNG) under a temporary name, then renamed."""
  import matplotlib.pyplot as plt

  from doi_jax.figures import save_png  # sets the Agg backend

  s, rs = ro["s"], ro["random_s"]
  zs = np.asarray(zs)
  fig, ax = plt.subplots(figsize=(5.2, 5))
  size = s.shape[-1]
  for b in range(rs.shape[0]):
    ax.plot(*_xy(rs[b]), color="0.75", lw=0.8, label="random actions" if b == 0 else None)
  cmap = plt.get_cmap("hsv")
  for k in range(s.shape[0]):
    angle = (np.arctan2(zs[k, 1], zs[k, 0]) / (2 * np.pi)) % 1.0 if zs.shape[1] > 1 else k / s.shape[0]
    color = "k" if np.allclose(zs[k], 0) else cmap(angle)
    for b in range(s.shape[1]):
      ax.plot(*_xy(s[k, b]), color=color, lw=1.2,
              label=f"z = ({', '.join(f'{v:.2f}' for v in zs[k][:3])})" if b == 0 and k < 12 else None)
  if size > 1:
    ax.scatter([s[0, 0, 0, 0]], [s[0, 0, 0, 1]], color="k", marker="o", zorder=5)
  _labels(ax, size)
  ax.set_title(title or "skills (deterministic), skill-space trajectories")
  ax.legend(fontsize=6, loc="best")
  fig.tight_layout()
  save_png(fig, path)


def plot_plans(result: dict, goals, path, radius: float) -> None:
  """Planned (coloured) and prior-skill (grey) trajectories toward each goal (crosses, success circles)."""
  import matplotlib.pyplot as plt

  from doi_jax.figures import save_png  # sets the Agg backend

  goals = np.asarray(goals)
  fig, ax = plt.subplots(figsize=(5.2, 5))
  cmap = plt.get_cmap("hsv")
  for g in range(goals.shape[0]):
    c = cmap(g / goals.shape[0])
    p, r = result["planned"]["s"][g], result["prior_skills"]["s"][g]
    ax.plot(*_xy(r), color="0.8", lw=0.8, label="a prior skill per replanning" if g == 0 else None)
    ax.plot(*_xy(p), color=c, lw=1.3, label="planned (MPC over skills)" if g == 0 else None)
    if goals.shape[1] > 1:
      ax.plot(goals[g, 0], goals[g, 1], "x", color=c, ms=8)
      ax.add_patch(plt.Circle(goals[g, :2], radius, fill=False, color=c, lw=0.6, ls="--"))
    else:
      ax.axhspan(goals[g, 0] - radius, goals[g, 0] + radius, color=c, alpha=0.15)
  _labels(ax, goals.shape[1])
  ax.set_title("goal reaching with learnt skills")
  ax.legend(fontsize=7, loc="best")
  fig.tight_layout()
  save_png(fig, path)
