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
from pathlib import Path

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
  uniform random actions (from the same starts, cycled): {"s": [K, B, T+1, S], "random_s": [K·B, T+1, S],
  "qpos": [K, B, T+1, nq] (the skills' whole poses, for videos)}. An episode that terminates stays where it ended."""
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
        return st, (trainer.skill_state(st), st.info["qpos"])
      _, traj = jax.lax.scan(step, start, None, length=T)
      return traj

    traj, qpos = jax.vmap(skill_episode)(zs)                                        # [K, T, B, S], [K, T, B, nq]

    many = jax.tree.map(lambda x: jnp.concatenate([x] * K, axis=0), start)          # [K·B]

    def rand_step(st, k):
      a = jax.random.uniform(k, (K * episodes, env.action_size), minval=-1.0, maxval=1.0)
      st = jax.vmap(lambda s_, a_: step_until_done(env, s_, a_))(st, a)
      return st, trainer.skill_state(st)
    _, rtraj = jax.lax.scan(rand_step, many, jax.random.split(k_rand, T))           # [T, K·B, S]

    def with_start(x0, x):                                                          # [B, D], [K, T, B, D]
      return jnp.swapaxes(jnp.concatenate([jnp.broadcast_to(x0, (K, 1) + x0.shape), x], axis=1), 1, 2)
    rs = jnp.concatenate([trainer.skill_state(many)[None], rtraj], axis=0)
    return (with_start(trainer.skill_state(start), traj), jnp.swapaxes(rs, 0, 1),
            with_start(start.info["qpos"], qpos))

  s, rs, qpos = jax.device_get(go(jax.random.PRNGKey(seed)))
  assert s.shape[:3] == (K, episodes, T + 1)
  return {"s": np.asarray(s), "random_s": np.asarray(rs), "qpos": np.asarray(qpos)}


def skill_label(z) -> str:
  """A skill's name in figures and videos: z = (0.71, -0.71) (its first three coordinates)."""
  z = np.asarray(z)
  z = np.where(np.abs(z) < 0.005, 0.0, z)  # no "-0.00"
  return f"z = ({', '.join(f'{v:.2f}' for v in z[:3])}{', ...' if z.size > 3 else ''})"


def video_fps(env) -> float:
  """Frames per second of the videos: the env's control rate, kept within [10, 60] (point2d's step is 1 s)."""
  dt = float(getattr(env, "dt", 0.02) or 0.02)
  return float(np.clip(1.0 / dt, 10.0, 60.0))


def _scene(env, camera: str, qpos) -> dict:
  """The renderer's keyword arguments: the env's own (`render_scene()`, e.g. point2d's walls) and, unless the
  renderer's default tracking camera, the camera; "fixed" keeps every clip's poses `qpos [..., nq]` in view, so
  that all clips share one view (the skills start at the same place of the frame)."""
  scene = env.render_scene() if hasattr(env, "render_scene") else {}
  if camera == "track":
    return scene
  return {**scene, "camera": camera, "fixed_view": np.asarray(qpos).reshape(-1, np.shape(qpos)[-1])}


def frame_steps(steps: int, stride: int) -> np.ndarray:
  """The steps of an episode of `steps` states that become video frames: every `stride`-th, and the last."""
  idx = np.arange(0, steps, stride)
  return idx if idx[-1] == steps - 1 else np.append(idx, steps - 1)


def plan_video(skills, result: dict, goals, path, radius: float, fmt_opts) -> None:
  """The planned episodes toward the first (up to) 9 goals in one grid, each labelled with its goal (point2d draws
  the goal and its success circle), written to `path`."""
  from doi_jax import video

  env = skills.trainer.env
  stride = fmt_opts.video_stride
  goals = np.asarray(goals)
  qpos = np.asarray(result["planned"]["qpos"])                                   # [G, T+1, nq]
  scene = _scene(env, fmt_opts.camera, qpos[:9])
  steps = frame_steps(qpos.shape[1], stride)
  clips = []
  for g in range(min(9, goals.shape[0])):
    goal_q = np.full(qpos.shape[-1], np.nan)             # the goal in qpos coordinates: NaN off the skill space
    goal_q[list(skills.cfg.skill_space)] = goals[g]
    (frames,) = video.render_clips(qpos[g:g + 1, steps], fmt_opts.render_height, fmt_opts.render_width,
                                   env_name=skills.cfg.env, goal=goal_q, goal_radius=radius, **scene)
    clips.append(video.label(frames, "goal " + skill_label(goals[g])[4:]))
  video.write_video(path, video.grid(clips, int(np.ceil(np.sqrt(len(clips))))), fps=video_fps(env) / stride)


def make_videos(skills, zs, qpos, folder, fmt: str = "mp4", height: int = 240, width: int = 320,
                stride: int = 1, camera: str = "track") -> list[str]:
  """One clip per skill (episode 0 of `qpos [K, B, T+1, nq]`, every `stride`-th step, labelled with its z) and
  `all_skills`, every skill in one grid, written into `folder`; returns the file names. RuntimeError where the env
  has no renderer."""
  from doi_jax import video

  env = skills.trainer.env
  first = np.asarray(qpos)[:, 0]                                                 # episode 0 of each skill
  fps = video_fps(env) / stride
  raw = video.render_clips(first[:, frame_steps(first.shape[1], stride)], height, width, env_name=skills.cfg.env,
                           **_scene(env, camera, first))
  folder = Path(folder)
  folder.mkdir(parents=True, exist_ok=True)
  clips, made = [], []
  for k, (z, frames) in enumerate(zip(np.asarray(zs), raw)):
    clip = video.label(frames, skill_label(z))
    video.write_video(folder / f"skill{k}.{fmt}", clip, fps=fps)
    made.append(f"skill{k}.{fmt}")
    clips.append(clip)
  video.write_video(folder / f"all_skills.{fmt}", video.grid(clips, int(np.ceil(np.sqrt(len(clips))))), fps=fps)
  made.append(f"all_skills.{fmt}")
  return made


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
      # with one skill there are no pairs: no spread (None)
      "spread": (float(np.mean([mean_pairwise_distance(final[:, b]) for b in range(final.shape[1])]))
                 if final.shape[0] > 1 else None),
      "spread_random_actions": mean_pairwise_distance(rs[:, -1]) if rs.shape[0] > 1 else None,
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
              label=skill_label(zs[k]) if b == 0 and k < 12 else None)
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
