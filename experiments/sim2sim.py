"""An exported Solo12 policy in plain MuJoCo, driven only by what its `doi export` file says (sim-to-sim).

    python experiments/sim2sim.py --policies FILE [--name expert] [--episodes 8] [--seconds 5] [--out FILE.json]

A robot runs the policy file without this project's simulator: it computes the observation from its sensors,
calls the NumPy policy, and turns the action into joint targets for its PD loop, as the file's `control` entry
says. This script does exactly that in MuJoCo's C simulator (`mujoco.mj_step`, no JAX, no MJX): the observation
is computed from `MjData` by the file's `observation` description, the joint target is default_pose +
action_scale · action, held back by the file's lag (`lag_s`, in physics steps) and sent to the model's position
actuators every physics step. Beside it, the same policy acts in this project's MJX env (`doi eval`'s simulator)
from the same start states (domain randomisation and observation noise off in both). It prints and writes, for
both: mean forward velocity, |mean vx − command|, the time mean of |vx − command| (`doi eval`'s velocity
error), falls, and how far the two trajectories are apart after the first control steps (later, contact events
make two simulators part).

If the two agree, the file says enough to run the policy outside this project's simulator.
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


def observe(qpos: np.ndarray, qvel: np.ndarray, last_action: np.ndarray, command: np.ndarray,
            default_pose: np.ndarray) -> np.ndarray:
  """The 48 observation entries, in the file's order, from the floating base's qpos/qvel (MuJoCo's free joint:
  world-frame linear velocity, base-frame angular velocity)."""
  quat = qpos[3:7]
  return np.concatenate([rotate_inverse(quat, qvel[0:3]), qvel[3:6], rotate_inverse(quat, np.array([0.0, 0.0, -1.0])),
                         qpos[7:] - default_pose, qvel[6:], last_action, command]).astype(np.float32)


class MujocoLoop:
  """The policy file's control loop on a `mujoco.MjModel`: observation → action → lagged targets → mj_step."""

  def __init__(self, mj_model, meta: dict):
    import mujoco
    self.mujoco, self.m = mujoco, mj_model
    c = meta["control"]
    self.default_pose = np.asarray(c["default_pose"], np.float64)
    self.scale = float(c["action_scale"])
    self.substeps = int(round(c["dt"] / c["physics_dt"]))
    self.lag = int(round(c["lag_s"] / c["physics_dt"]))
    self.command = np.asarray(meta["env_settings"].get("fixed_command", (1.0, 0.0, 0.0)), np.float32)
    if abs(mj_model.opt.timestep - c["physics_dt"]) > 1e-9:
      raise ValueError(f"the model steps {mj_model.opt.timestep} s but the file says physics_dt {c['physics_dt']}")

  def reset(self, qpos0: np.ndarray):
    d = self.mujoco.MjData(self.m)
    d.qpos[:] = qpos0
    d.ctrl[:] = self.default_pose
    self.mujoco.mj_forward(self.m, d)
    self.d = d
    self.last_action = np.zeros(len(self.default_pose), np.float32)
    self.pending = [self.default_pose.copy() for _ in range(max(self.lag, 1))]  # targets not yet applied
    return self.observation()

  def observation(self) -> np.ndarray:
    return observe(self.d.qpos, self.d.qvel, self.last_action, self.command, self.default_pose)

  def step(self, action: np.ndarray) -> np.ndarray:
    target = self.default_pose + self.scale * np.asarray(action, np.float64)
    for _ in range(self.substeps):
      if self.lag > 0:
        applied = self.pending.pop(0)
        self.pending.append(target)
      else:
        applied = target
      self.d.ctrl[:] = applied
      self.mujoco.mj_step(self.m, self.d)
    self.last_action = np.asarray(action, np.float32)
    return self.observation()

  def fallen(self) -> bool:
    """Trunk upside down or a non-finite state (the trunk/shoulder floor contacts are checked by the caller)."""
    g = rotate_inverse(self.d.qpos[3:7], np.array([0.0, 0.0, -1.0]))
    return bool(g[2] > 0 or not np.all(np.isfinite(self.d.qpos)))


def body_contacts_floor(m, d, floor: int, bodies: set[int]) -> bool:
  for i in range(d.ncon):
    c = d.contact[i]
    g1, g2 = int(c.geom1), int(c.geom2)
    if c.dist < 0 and ((g1 == floor and g2 in bodies) or (g2 == floor and g1 in bodies)):
      return True
  return False


def run(policy_file: str, name: str, episodes: int, seconds: float, seed: int) -> dict:
  import jax
  import jax.numpy as jnp
  import envs
  from envs.solo12 import constants as C

  pols = deploy.load(policy_file)
  meta = pols.meta
  if meta.get("env") not in ("solo12_locomotion", "solo12_obstacle") or not meta.get("control"):
    raise SystemExit(f"{policy_file}: a Solo12 policy file with a control entry is needed (env {meta.get('env')!r})")
  policy = pols[name]
  settings = {k: v for k, v in meta["env_settings"].items() if k != "randomize"}
  env = envs.make("solo12_locomotion", **{**settings, "randomize": False, "obs_noise": 0.0})
  steps = int(round(seconds / meta["control"]["dt"]))
  loop = MujocoLoop(env.mj_model, meta)
  floor = env.mj_model.geom(C.FLOOR_GEOM).id
  fall_geoms = {env.mj_model.geom(g).id for g in C.FALL_GEOMS}

  reset, step = jax.jit(env.reset), jax.jit(env.step)
  out = {"mujoco": [], "mjx": [], "apart": []}
  t0 = time.time()
  for ep in range(episodes):
    state = reset(jax.random.PRNGKey(seed + ep))
    qpos0 = np.asarray(state.pipeline_state.qpos, np.float64)
    obs_c = loop.reset(qpos0)
    gap = float(np.max(np.abs(obs_c - np.asarray(state.obs))))
    vx_c, vx_j, fell_c, fell_j, apart = [], [], False, False, []
    for t in range(steps):
      if not fell_j:
        a_j = policy(np.asarray(state.obs))
        state = step(state, jnp.asarray(a_j))
        fell_j = bool(state.done) and not bool(state.info["truncation"])
        vx_j.append(float(state.info["projection"][0]))
      if not fell_c:
        obs_c = loop.step(policy(obs_c))
        vx_c.append(float(obs_c[0]))
        fell_c = loop.fallen() or body_contacts_floor(loop.m, loop.d, floor, fall_geoms)
      if t < 25 and not (fell_c or fell_j):
        apart.append(float(np.max(np.abs(loop.d.qpos - np.asarray(state.pipeline_state.qpos)))))
    for key, vx, fell in (("mujoco", vx_c, fell_c), ("mjx", vx_j, fell_j)):
      out[key].append({"mean_vx": float(np.mean(vx)), "abs_vx_error": float(abs(np.mean(vx) - loop.command[0])),
                       "vel_err": float(np.mean(np.abs(np.asarray(vx) - loop.command[0]))),
                       "fell": fell, "steps": len(vx)})
    out["apart"].append({"reset_obs_gap": gap, "qpos_gap_by_step": apart})
  summary = {"policies": str(policy_file), "name": name, "episodes": episodes, "seconds": seconds,
             "command": loop.command.tolist(), "lag_physics_steps": loop.lag, "wall_s": round(time.time() - t0, 1)}
  for key in ("mujoco", "mjx"):
    vx = np.array([e["mean_vx"] for e in out[key]])
    summary[key] = {"mean_vx": float(vx.mean()), "abs_vx_error": float(np.mean([e["abs_vx_error"] for e in out[key]])),
                    "vel_err": float(np.mean([e["vel_err"] for e in out[key]])),
                    "falls": int(sum(e["fell"] for e in out[key]))}
  gaps = [a["qpos_gap_by_step"] for a in out["apart"]]
  summary["qpos_gap_after"] = {str(k): float(np.max([g[k - 1] for g in gaps if len(g) >= k]))
                               for k in (1, 5, 10, 25) if any(len(g) >= k for g in gaps)}
  summary["reset_obs_gap"] = float(max(a["reset_obs_gap"] for a in out["apart"]))
  summary["episodes_detail"] = out
  return summary


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--policies", required=True, help="a Solo12 policy file written by `doi export`")
  p.add_argument("--name", default="expert", help="the policy to run (default: expert)")
  p.add_argument("--episodes", type=int, default=8)
  p.add_argument("--seconds", type=float, default=5.0)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", help="write the summary here (JSON)")
  a = p.parse_args(argv)
  try:
    s = run(a.policies, a.name, a.episodes, a.seconds, a.seed)
  except (deploy.PolicyFileError, KeyError) as e:
    print(f"sim2sim: error: {e}", file=sys.stderr)
    return 2
  for key, what in (("mujoco", "MuJoCo (C), the file's loop"), ("mjx", "MJX env (doi eval)")):
    r = s[key]
    print(f"{what:<30} mean vx {r['mean_vx']:.3f} m/s, |mean vx - {s['command'][0]:g}| {r['abs_vx_error']:.3f}, "
          f"mean |vx - {s['command'][0]:g}| {r['vel_err']:.3f} (as doi eval), falls {r['falls']}/{s['episodes']}")
  print(f"largest |qpos| gap between the two after 1/5/10/25 control steps: "
        + ", ".join(f"{v:.2g}" for v in s["qpos_gap_after"].values()) + f"; at reset (observation) "
        f"{s['reset_obs_gap']:.2g}")
  if a.out:
    from doi_jax.fileio import write_json
    write_json(a.out, s)
  return 0


if __name__ == "__main__":
  sys.exit(main())
