"""An exported policy in plain MuJoCo, driven only by what its `doi export` file says (sim-to-sim).

    python experiments/sim2sim.py --policies FILE [--name expert] [--episodes 8] [--seconds 5] [--out FILE.json]

A robot runs the policy file without this project's simulator: it computes the observation from its sensors,
calls the NumPy policy, and turns the action into actuator commands, as the file's `control` entry says. This
script does that in MuJoCo's C simulator (`mujoco.mj_step`, no JAX, no MJX), computing the observation from
`MjData` by the file's `observation` description:
- Solo12: `doi_jax.deploy.JointTargetController`, the robot's side (sensor readings → observation → policy →
  joint targets default_pose + action_scale · action), then, as the robot's plant, the file's actuator lag
  (`lag_s`, in physics steps) before the model's position actuators, every physics step;
- walker2d, halfcheetah, ant: the action as the actuators' control, held for dt / physics_dt physics steps.
Beside it, the same policy acts in this project's MJX env (`doi eval`'s simulator) from the same start states
(Solo12's domain randomisation and observation noise off in both). It prints and writes, for both: mean forward
velocity, the time mean of |vx − command| (Solo12, `doi eval`'s velocity error), falls (the env's termination
rule), and how far the two trajectories are apart after the first control steps (later, contact events make two
simulators part).

The script uses the project's MuJoCo model and the MJX env's start states; the observation and the control loop
are written out below from the file's `observation` and `control` entries, as a robot's code would be (the
`observe` functions follow the descriptions; the control constants are read from the file). If the two
simulators agree, the file says enough to run the policy outside this project's simulator.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
  sys.path.insert(0, str(ROOT))

from doi_jax import deploy  # noqa: E402  (NumPy only)


def rotate_inverse(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
  """v (world frame) in the frame of the unit quaternion quat = (w, x, y, z)."""
  w, xyz = quat[0], quat[1:]
  t = 2.0 * np.cross(xyz, v)
  return v - w * t + np.cross(xyz, t)


def solo12_readings(qpos: np.ndarray, qvel: np.ndarray) -> dict:
  """What a Solo12's state estimator and encoders give, from MuJoCo's floating base (free joint: world-frame linear
  velocity, base-frame angular velocity) and joints, as the file's observation description names them."""
  quat = qpos[3:7]
  return {"lin_vel": rotate_inverse(quat, qvel[0:3]), "ang_vel": qvel[3:6],
          "gravity": rotate_inverse(quat, np.array([0.0, 0.0, -1.0])), "joint_angles": qpos[7:],
          "joint_vel": qvel[6:]}


def observe_d4rl(env: str, qpos: np.ndarray, qvel: np.ndarray, torso_z: float) -> np.ndarray:
  """gym's v2 observation of walker2d / halfcheetah / ant, as the file's description has it."""
  if env == "walker2d":
    return np.concatenate([[torso_z], qpos[2:], np.clip(qvel, -10.0, 10.0)]).astype(np.float32)
  if env == "halfcheetah":
    return np.concatenate([qpos[1:], qvel]).astype(np.float32)
  if env == "ant":
    return np.concatenate([qpos[2:], qvel, np.zeros(84)]).astype(np.float32)
  raise ValueError(f"no observation for env {env!r}")


class MujocoLoop:
  """The policy file's control loop on a `mujoco.MjModel`, one control step per `step()`.

  Solo12: `deploy.JointTargetController` (the robot's side: sensor readings → observation → policy → joint
  targets) and, as the robot's plant, the file's actuator lag before the model's position actuators. The D4RL
  robots: the observation by the file's description, the action as the motors' control."""

  def __init__(self, mj_model, policies: deploy.PolicySet, name: str):
    import mujoco
    meta = policies.meta
    self.mujoco, self.m, self.env = mujoco, mj_model, meta["env"]
    c = meta["control"]
    self.solo12 = "default_pose" in c
    self.substeps = int(round(c["dt"] / c["physics_dt"]))
    if abs(mj_model.opt.timestep - c["physics_dt"]) > 1e-9:
      raise ValueError(f"the model steps {mj_model.opt.timestep} s but the file says physics_dt {c['physics_dt']}")
    if self.solo12:
      self.controller = deploy.JointTargetController(policies, name)
      self.default_pose = np.asarray(c["default_pose"], np.float64)
      self.lag = int(round(c["lag_s"] / c["physics_dt"]))
      self.command = self.controller.command
    else:
      self.policy = policies[name]
      self.lag, self.command = 0, None

  def reset(self, qpos0: np.ndarray, qvel0: np.ndarray) -> np.ndarray:
    """Starts an episode at (qpos0, qvel0); returns the first observation."""
    d = self.mujoco.MjData(self.m)
    d.qpos[:], d.qvel[:] = qpos0, qvel0
    if self.solo12:
      d.ctrl[:] = self.default_pose
      self.controller.reset()
      self.pending = [self.default_pose.copy() for _ in range(max(self.lag, 1))]  # targets not yet applied
    self.mujoco.mj_forward(self.m, d)
    self.d = d
    return self.observation()

  def observation(self) -> np.ndarray:
    if self.solo12:
      return self.controller.observation(**solo12_readings(self.d.qpos, self.d.qvel))
    return observe_d4rl(self.env, self.d.qpos, self.d.qvel, float(self.d.xpos[1, 2]))  # body 1: the torso

  def step(self) -> None:
    """One control step: the policy acts on the current state, then the physics steps."""
    if self.solo12:
      target = self.controller(**solo12_readings(self.d.qpos, self.d.qvel)).astype(np.float64)
    else:
      target = np.asarray(self.policy(self.observation()), np.float64)
    for _ in range(self.substeps):
      if self.lag > 0:
        applied = self.pending.pop(0)
        self.pending.append(target)
      else:
        applied = target
      self.d.ctrl[:] = applied
      self.mujoco.mj_step(self.m, self.d)

  def forward_velocity(self) -> float:
    """Solo12: the base's x velocity in its own frame (the observation's first entry); else the torso's world x."""
    return float(solo12_readings(self.d.qpos, self.d.qvel)["lin_vel"][0]) if self.solo12 else float(self.d.qvel[0])


def terminated(loop: MujocoLoop, config, fall_geoms: set[int] | None, floor: int | None) -> bool:
  """The env's termination rule on the MuJoCo state (as its docstring states it)."""
  q = loop.d.qpos
  if not np.all(np.isfinite(q)) or not np.all(np.isfinite(loop.d.qvel)):
    return True
  if loop.solo12:
    if rotate_inverse(q[3:7], np.array([0.0, 0.0, -1.0]))[2] > 0:
      return True
    for i in range(loop.d.ncon):
      c = loop.d.contact[i]
      g1, g2 = int(c.geom1), int(c.geom2)
      if c.dist < 0 and ((g1 == floor and g2 in fall_geoms) or (g2 == floor and g1 in fall_geoms)):
        return True
    return False
  if not getattr(config, "terminate_when_unhealthy", False):
    return False  # halfcheetah: only the time-out
  lo, hi = config.healthy_z_range
  height = loop.d.xpos[1, 2] if loop.env == "walker2d" else q[2]  # the torso's world z
  healthy = lo < height < hi if loop.env == "walker2d" else lo <= height <= hi
  if loop.env == "walker2d":
    healthy = healthy and config.healthy_angle_range[0] < q[2] < config.healthy_angle_range[1]
  return not healthy


SOLO12 = ("solo12_locomotion", "solo12_obstacle")
D4RL = ("walker2d", "halfcheetah", "ant")


def run(policy_file: str, name: str, episodes: int, seconds: float, seed: int) -> dict:
  import jax
  import jax.numpy as jnp
  import envs

  pols = deploy.load(policy_file)
  meta = pols.meta
  if meta.get("env") not in SOLO12 + D4RL or not meta.get("control"):
    raise SystemExit(f"{policy_file}: a policy file of {', '.join(SOLO12 + D4RL)} with a control entry is needed "
                     f"(env {meta.get('env')!r})")
  policy = pols[name]
  settings = {k: v for k, v in meta["env_settings"].items() if k != "randomize"}
  if meta["env"] in SOLO12 and "fixed_command" not in settings:
    raise SystemExit(f"{policy_file}: records no command of its data (exported without the dataset); export again "
                     "with `doi export --data DIR`")
  if meta["env"] in SOLO12:
    from envs.solo12 import constants as C
    env = envs.make("solo12_locomotion", **{**settings, "randomize": False, "obs_noise": 0.0})
    floor = env.mj_model.geom(C.FLOOR_GEOM).id
    fall_geoms = {env.mj_model.geom(g).id for g in C.FALL_GEOMS}
  else:
    env = envs.make(meta["env"], **settings)
    floor = fall_geoms = None
  config = getattr(env, "config", None)
  steps = int(round(seconds / meta["control"]["dt"]))
  loop = MujocoLoop(env.mj_model, pols, name)

  reset, step = jax.jit(env.reset), jax.jit(env.step)
  out = {"mujoco": [], "mjx": [], "apart": []}
  t0 = time.time()
  for ep in range(episodes):
    state = reset(jax.random.PRNGKey(seed + ep))
    ps = state.pipeline_state
    obs_c = loop.reset(np.asarray(ps.qpos, np.float64), np.asarray(ps.qvel, np.float64))
    gap = float(np.max(np.abs(obs_c - np.asarray(state.obs))))
    vx_c, vx_j, fell_c, fell_j, apart = [], [], False, False, []
    for t in range(steps):
      if not fell_j:
        state = step(state, jnp.asarray(policy(np.asarray(state.obs))))
        fell_j = bool(state.done) and not bool(state.info["truncation"])
        vx_j.append(float(state.info["projection"][0]) if loop.solo12 else float(state.pipeline_state.qvel[0]))
      if not fell_c:
        loop.step()
        vx_c.append(loop.forward_velocity())
        fell_c = terminated(loop, config, fall_geoms, floor)
      if t < 25 and not (fell_c or fell_j):  # the gap after control step t + 1
        apart.append(float(np.max(np.abs(loop.d.qpos - np.asarray(state.pipeline_state.qpos)))))
    for key, vx, fell in (("mujoco", vx_c, fell_c), ("mjx", vx_j, fell_j)):
      rec = {"mean_vx": float(np.mean(vx)), "fell": fell, "steps": len(vx)}
      if loop.solo12:
        rec["abs_vx_error"] = float(abs(np.mean(vx) - loop.command[0]))
        rec["vel_err"] = float(np.mean(np.abs(np.asarray(vx) - loop.command[0])))
      out[key].append(rec)
    out["apart"].append({"reset_obs_gap": gap, "qpos_gap_by_step": apart})
  summary = {"policies": str(policy_file), "name": name, "env": meta["env"], "episodes": episodes,
             "seconds": seconds, "command": None if loop.command is None else loop.command.tolist(),
             "lag_physics_steps": loop.lag, "wall_s": round(time.time() - t0, 1)}
  for key in ("mujoco", "mjx"):
    eps = out[key]
    summary[key] = {"mean_vx": float(np.mean([e["mean_vx"] for e in eps])),
                    "falls": int(sum(e["fell"] for e in eps)), "steps": float(np.mean([e["steps"] for e in eps]))}
    if loop.solo12:
      summary[key].update(abs_vx_error=float(np.mean([e["abs_vx_error"] for e in eps])),
                          vel_err=float(np.mean([e["vel_err"] for e in eps])))
  gaps = [a["qpos_gap_by_step"] for a in out["apart"]]
  # the largest gap over the first k control steps, over the episodes that got that far
  summary["qpos_gap_within"] = {str(k): float(np.max([np.max(g[:k]) for g in gaps if len(g) >= k]))
                                for k in (1, 5, 10, 25) if any(len(g) >= k for g in gaps)}
  summary["reset_obs_gap"] = float(max(a["reset_obs_gap"] for a in out["apart"]))
  summary["episodes_detail"] = out
  return summary


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--policies", required=True,
                 help="a policy file written by `doi export` (solo12_locomotion, walker2d, halfcheetah or ant)")
  p.add_argument("--name", default="expert", help="the policy to run (default: expert)")
  p.add_argument("--episodes", type=int, default=8)
  p.add_argument("--seconds", type=float, default=5.0)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", help="write the summary here (JSON)")
  a = p.parse_args(argv)
  if a.episodes < 1 or not a.seconds > 0:
    p.error(f"--episodes must be >= 1 and --seconds > 0 (got {a.episodes}, {a.seconds})")
  import contextlib
  import io
  with contextlib.redirect_stdout(io.StringIO()):  # MJX's notice about its optional GPU backend
    import mujoco.mjx  # noqa: F401
  try:
    s = run(a.policies, a.name, a.episodes, a.seconds, a.seed)
  except (deploy.PolicyFileError, KeyError) as e:
    print(f"sim2sim: error: {e.args[0] if isinstance(e, KeyError) else e}", file=sys.stderr)
    return 2
  for key, what in (("mujoco", "MuJoCo (C), the file's loop"), ("mjx", "MJX env (doi eval)")):
    r = s[key]
    err = "" if s["command"] is None else (
        f"|mean vx - {s['command'][0]:g}| {r['abs_vx_error']:.3f}, mean |vx - {s['command'][0]:g}| "
        f"{r['vel_err']:.3f} (as doi eval), ")
    print(f"{what:<30} mean vx {r['mean_vx']:.3f} m/s, {err}falls {r['falls']}/{s['episodes']} "
          f"(mean {r['steps']:.0f} steps)")
  within = s["qpos_gap_within"]
  print(f"largest |qpos| gap between the two within the first {'/'.join(within)} control steps: "
        + ", ".join(f"{v:.2g}" for v in within.values()) + f"; at reset (observation) {s['reset_obs_gap']:.2g}")
  if a.out:
    from doi_jax.fileio import write_json
    write_json(a.out, s)
  return 0


if __name__ == "__main__":
  sys.exit(main())
