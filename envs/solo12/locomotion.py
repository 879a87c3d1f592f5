"""Solo12 velocity-tracking locomotion on MuJoCo MJX, in the `brax.envs.base.Env` interface.

One env per call (batch with `jax.vmap`); `reset(rng)` and `step(state, action)` are pure. No auto-reset inside
(brax convention): `state.done` is 1 on termination or time-out and `state.info["truncation"]` is 1 on time-out only.
Use `wrap_for_training` (not brax's `envs.training.wrap`) when a trainer wants auto-reset: brax's EpisodeWrapper
counts `info["steps"]` a second time and would cut episodes to half length.

Control step (50 Hz) = 4 physics steps of 5 ms, a `lax.scan` of `mjx.step`:
  joint target = DEFAULT_POSE + 0.25 * action, delayed by `lag_steps` physics steps through a ring buffer kept in
  `state.info["target_buffer"]` (15 ms actuator lag of the paper), then PD (Kp 5, Kd 0.1, |tau| <= 2.5 N m) by the
  XML's position actuators (the XML's header says why Euler with 2 solver iterations is enough).

Reward = sum of the terms of `RewardConfig` (scale * term), each scaled term also in `state.metrics`:
  tracking_lin_vel  exp(-|v_xy - c_xy|^2 / tracking_sigma)      base-frame planar velocity vs command (positive)
  tracking_ang_vel  exp(-(w_z - c_wz)^2 / tracking_sigma)       yaw rate vs command (positive)
  lin_vel_z         v_z^2                                       vertical base velocity (world)
  ang_vel_xy        w_x^2 + w_y^2                               roll / pitch rates (base frame)
  orientation       g_x^2 + g_y^2                               tilt: projected gravity off the z axis
  base_height       (z - base_height_target)^2
  torques           sum tau^2                                   actuator torques of the last physics step
  action_rate       sum (a - a_prev)^2
  feet_air_time     sum_feet (t_air - 0.1 s) at touch-down      rewards steps over shuffling (only when moving)
  feet_slip         sum_feet contact * |v_foot_xy|^2
  stand_still       sum |q - q_default| when |command| < 0.05
  termination       1 on termination (not on time-out)
Penalty scales are negative and small against the two positive tracking kernels, so being alive pays from the
first PPO iteration on.

Termination: trunk or shoulder geom in contact with the floor, the trunk upside down (projected gravity z > 0), or
a non-finite state. Obstacle variant: a box across the path ahead; `info["obstacle_success"]` becomes 1 (and stays)
once the base passes the box's far edge without termination.

Domain randomisation (per env, sampled in reset, kept in `state.info`): floor friction and added trunk mass, applied
in step with `mjx.Model.tree_replace`. Under `jax.vmap` only those two fields of the model become batched: this is
the vmapped-model-with-in_axes-only-on-randomised-fields pattern (MuJoCo Playground), without copying the model.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from envs._mjx import mjx  # before brax: quietly (envs/_mjx.py)
import numpy as np
from brax.envs.base import Env, State

from doi_jax.errors import UserError
from envs.solo12 import constants as C


@dataclasses.dataclass(frozen=True)
class RewardConfig:
  """Reward scales (0 switches a term off) and kernel widths; see the module docstring for each term."""

  tracking_lin_vel: float = 1.5
  """Positive: exp kernel on the planar base velocity error."""
  tracking_ang_vel: float = 0.8
  """Positive: exp kernel on the yaw-rate error."""
  lin_vel_z: float = -2.0
  """Vertical base velocity squared."""
  ang_vel_xy: float = -0.05
  """Roll and pitch rates squared."""
  orientation: float = -5.0
  """Squared horizontal components of the projected gravity."""
  base_height: float = -10.0
  """Squared error of the base height to `base_height_target`."""
  torques: float = -5e-4
  """Sum of squared joint torques."""
  action_rate: float = -0.01
  """Sum of squared action changes between control steps."""
  feet_air_time: float = 0.3
  """Air time beyond 0.1 s, paid at touch-down, only while the command asks for motion."""
  feet_slip: float = -0.1
  """Squared horizontal speed of feet in contact."""
  stand_still: float = -0.5
  """Joint deviation from the default pose under a (near) zero command."""
  termination: float = -1.0
  """Paid once on a fall (not on time-out)."""
  tracking_sigma: float = 0.25
  """Width of the tracking kernels (on the squared error, legged_gym convention)."""
  base_height_target: float = 0.25
  """Target base height (m), from the lab config."""


@dataclasses.dataclass(frozen=True)
class LocomotionConfig:
  """Configuration of the Solo12 locomotion env (`envs.make(name, **overrides)` overrides any field)."""

  episode_length: int = 250
  """Control steps (50 Hz) before a time-out; 250 = 5 s as in the paper's datasets."""
  command_vx: tuple[float, float] = (-0.5, 1.5)
  """Range (lo, hi) of the sampled forward velocity command, m/s (base frame)."""
  command_vy: tuple[float, float] = (-0.5, 0.5)
  """Range of the sampled lateral velocity command, m/s."""
  command_wz: tuple[float, float] = (-1.0, 1.0)
  """Range of the sampled yaw-rate command, rad/s."""
  fixed_command: tuple[float, float, float] | None = None
  """(vx, vy, wz) used for every episode instead of sampling; collection uses (1.0, 0.0, 0.0)."""
  obs_noise: float = 1.0
  """Scale of the lab's uniform observation noise levels (constants.NOISE_LEVELS); 0 = noise-free observations."""
  randomize: bool = True
  """Domain randomisation of floor friction and trunk mass (per env, sampled in reset)."""
  friction_range: tuple[float, float] = (0.5, 1.5)
  """Uniform range of the floor's sliding friction coefficient."""
  added_mass_range: tuple[float, float] = (-0.5, 0.5)
  """Uniform range of the mass (kg) added to the trunk (nominal 1.25 kg)."""
  pushes: bool = False
  """Random horizontal velocity kicks of the base (lab config)."""
  push_interval: int = 100
  """Control steps between pushes (the lab's 15 s would never fire in a 5 s episode)."""
  push_velocity: float = 0.5
  """Each push adds U[-v, v] m/s to the base's x and y velocity."""
  lag_steps: int = 3
  """Actuator lag in physics steps (5 ms each); 3 = the paper's 15 ms, 0 = no lag."""
  init_noise: float = 0.05
  """Half-width (rad) of the uniform noise on the initial joint angles; 0 = always the default pose."""
  obstacle_height: float | None = None
  """Height (m) of a box across the path ahead; None = flat floor. `doi eval`'s obstacle test uses 0.1 m, low enough
  to step over: a box 0.3 m high is taller than the base and no policy that walks straight passes it."""
  obstacle_width: float | None = None
  """Lateral extent (m) of the box; None = equal to obstacle_height (a square face to the robot)."""
  obstacle_distance: float = 1.0
  """x (m) of the box's near face; the robot starts at x = 0 facing +x."""
  obstacle_depth: float = 0.2
  """Extent (m) of the box along x."""
  reward: RewardConfig = RewardConfig()
  """Reward scales."""

  def __post_init__(self):
    def bad(field, why):
      raise UserError(f"LocomotionConfig.{field}: {why} (got {getattr(self, field)!r})")
    if self.episode_length < 1:
      bad("episode_length", "must be >= 1")
    if self.lag_steps < 0:
      bad("lag_steps", "must be >= 0 physics steps")
    if self.push_interval < 1:
      bad("push_interval", "must be >= 1 control step")
    if self.obs_noise < 0:
      bad("obs_noise", "must be >= 0")
    for f in ("command_vx", "command_vy", "command_wz", "friction_range", "added_mass_range"):
      lo_hi = getattr(self, f)
      if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
        bad(f, "must be a (lo, hi) pair with lo <= hi")
    if self.fixed_command is not None and len(self.fixed_command) != 3:
      bad("fixed_command", "must be (vx, vy, wz) or None")
    if self.obstacle_height is not None and self.obstacle_height <= 0:
      bad("obstacle_height", "must be > 0 m or None")
    if self.obstacle_width is not None and self.obstacle_width <= 0:
      bad("obstacle_width", "must be > 0 m or None")


def obstacle_geom_xml(height: float, width: float | None, distance: float, depth: float) -> str:
  """The MJCF geom of the obstacle box (collides with the robot like the floor does)."""
  width = height if width is None else width
  return (f'<geom name="obstacle" type="box" pos="{distance + depth / 2} 0 {height / 2}" '
          f'size="{depth / 2} {width / 2} {height / 2}" contype="1" conaffinity="2" condim="1" '
          f'friction="1 0.005 0.0001" rgba="0.8 0.55 0.2 1"/>')


def build_mj_model(obstacle_height: float | None = None, obstacle_width: float | None = None,
                   obstacle_distance: float = 1.0, obstacle_depth: float = 0.2) -> mujoco.MjModel:
  """The CPU MuJoCo model of solo12.xml, with the obstacle box when `obstacle_height` is set."""
  xml = C.XML_PATH.read_text()
  if obstacle_height is not None:
    xml = xml.replace("<!--OBSTACLE-->",
                      obstacle_geom_xml(obstacle_height, obstacle_width, obstacle_distance, obstacle_depth))
  return mujoco.MjModel.from_xml_string(xml)


def standing_qpos(mj_model: mujoco.MjModel) -> np.ndarray:
  """f32[19]: default joint pose with the base placed so that the lowest foot just touches the floor."""
  data = mujoco.MjData(mj_model)
  data.qpos[:] = mj_model.qpos0
  data.qpos[2] = 0.0
  data.qpos[7:] = C.DEFAULT_POSE
  mujoco.mj_kinematics(mj_model, data)
  foot_radius = mj_model.geom_size[mj_model.geom(C.FEET[0]).id, 0]
  lowest = min(data.site(f).xpos[2] for f in C.FEET)
  qpos = np.array(data.qpos, np.float32)
  qpos[2] = -lowest + foot_radius + 1e-3
  return qpos


def _quat_rotate_inverse(quat: jax.Array, v: jax.Array) -> jax.Array:
  """Rotates world-frame v into the frame of the unit quaternion (w, x, y, z)."""
  w, xyz = quat[0], quat[1:]
  t = 2.0 * jnp.cross(xyz, v)
  return v - w * t + jnp.cross(xyz, t)


class Solo12Locomotion(Env):
  """Solo12 velocity tracking (and the obstacle variant) on MJX; see the module docstring."""

  def __init__(self, config: LocomotionConfig = LocomotionConfig()):
    self.config = config
    cfg = config
    self.mj_model = build_mj_model(cfg.obstacle_height, cfg.obstacle_width, cfg.obstacle_distance,
                                   cfg.obstacle_depth)
    self.mjx_model = mjx.put_model(self.mj_model)
    m = self.mj_model
    self._floor = m.geom(C.FLOOR_GEOM).id
    self._trunk_body = m.body(C.TRUNK_BODY).id
    self._foot_sites = np.array([m.site(f).id for f in C.FEET])
    self._init_qpos = jnp.asarray(standing_qpos(m))
    self._default_pose = jnp.asarray(C.DEFAULT_POSE)
    self._noise = jnp.asarray(C.noise_vector(cfg.obs_noise))
    self._nominal_friction = np.asarray(m.geom_friction)
    self._nominal_mass = np.asarray(m.body_mass)
    self._far_edge = (cfg.obstacle_distance + cfg.obstacle_depth) if cfg.obstacle_height is not None else np.inf
    # Geom ids whose contacts matter; the contact list itself is read in step (MJX fills `contact.geom` with
    # constants, so the masks below fold away under jit).
    self._fall_geoms = jnp.asarray([m.geom(g).id for g in C.FALL_GEOMS])
    self._foot_geoms = jnp.asarray([m.geom(f).id for f in C.FEET])

  # --- brax Env interface -------------------------------------------------------------------------------------------
  @property
  def observation_size(self) -> int:
    return C.OBS_SIZE

  @property
  def action_size(self) -> int:
    return C.ACTION_SIZE

  @property
  def backend(self) -> str:
    return "mjx"

  def control_mapping(self) -> dict[str, Any]:
    """What a controller outside this simulator must do with an action (`doi export` writes it with the policy)."""
    lag_s = self.config.lag_steps * C.PHYSICS_DT
    return {
        "dt": C.CTRL_DT,
        "mapping": (f"joint position target = default_pose + {C.ACTION_SCALE} · action (joint_order; the actuators "
                    f"clip it to their ctrlrange), sent "
                    f"{lag_s * 1000:g} ms later (the actuator lag the policies were trained with) to each joint's "
                    f"PD: torque = kp (target − q) − kd q̇, clipped to ±{C.TORQUE_LIMIT} N m, at "
                    f"{1 / C.PHYSICS_DT:g} Hz"),
        "joint_order": list(C.JOINTS),
        "default_pose": [round(float(v), 6) for v in C.DEFAULT_POSE],
        "action_scale": C.ACTION_SCALE,
        "lag_s": lag_s,
        "physics_dt": C.PHYSICS_DT,
        "observation": ("lin_vel and ang_vel: the base's linear (m/s) and angular (rad/s) velocity in the base "
                        "frame; gravity: the unit vector (0, 0, -1) of the world in the base frame; joint_pos: joint "
                        "angles minus default_pose and joint_vel (rad/s), both in joint_order; last_action: the "
                        "previous action (0 at the start); command: (vx, vy, wz) to track, in the base frame"),
    }

  def reset(self, rng: jax.Array) -> State:
    cfg = self.config
    rng, k_cmd, k_q, k_fric, k_mass, k_obs = jax.random.split(rng, 6)
    qpos = self._init_qpos.at[7:].add(
        jax.random.uniform(k_q, (C.ACTION_SIZE,), minval=-cfg.init_noise, maxval=cfg.init_noise))
    if cfg.randomize:
      friction = jax.random.uniform(k_fric, (), minval=cfg.friction_range[0], maxval=cfg.friction_range[1])
      added_mass = jax.random.uniform(k_mass, (), minval=cfg.added_mass_range[0], maxval=cfg.added_mass_range[1])
    else:
      friction = jnp.asarray(self._nominal_friction[self._floor, 0], jnp.float32)
      added_mass = jnp.zeros((), jnp.float32)
    model = self._randomized_model(friction, added_mass)
    data = mjx.make_data(self.mjx_model)
    data = data.replace(qpos=qpos, ctrl=self._default_pose)
    data = mjx.forward(model, data)
    command = self._sample_command(k_cmd)
    zero = jnp.zeros((), jnp.float32)
    info = {
        "rng": rng,
        "steps": jnp.zeros((), jnp.int32),
        "truncation": zero,
        "command": command,
        "last_action": jnp.zeros(C.ACTION_SIZE, jnp.float32),
        "target_buffer": jnp.tile(self._default_pose, (max(cfg.lag_steps, 1), 1)),
        "friction": friction,
        "added_mass": added_mass,
        "feet_air_time": jnp.zeros(4, jnp.float32),
        "last_contact": jnp.ones(4, jnp.float32),
        "obstacle_success": zero,
    }
    info.update(self._kinematic_info(data, jnp.zeros((4, 3), jnp.float32)))
    obs = self._observe(data, info, k_obs)
    metrics = {name: zero for name in self._reward_names()}
    return State(pipeline_state=data, obs=obs, reward=zero, done=zero, metrics=metrics, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    return self.step_with_trace(state, action)[0]

  def step_with_trace(self, state: State, action: jax.Array) -> tuple[State, jax.Array]:
    """`step`, plus the joint angles after each physics substep f32[4, 12] (for tests of the lag)."""
    cfg = self.config
    info = dict(state.info)
    rng, k_push, k_obs = jax.random.split(info["rng"], 3)
    action = jnp.asarray(action, jnp.float32)
    model = self._randomized_model(info["friction"], info["added_mass"])
    data = state.pipeline_state
    if cfg.pushes:
      kick = jax.random.uniform(k_push, (2,), minval=-cfg.push_velocity, maxval=cfg.push_velocity)
      do_push = (info["steps"] > 0) & (info["steps"] % cfg.push_interval == 0)
      data = data.replace(qvel=data.qvel.at[:2].add(jnp.where(do_push, kick, 0.0)))
    target = self._default_pose + C.ACTION_SCALE * action
    foot_pos_before = data.site_xpos[self._foot_sites]
    data, buffer, joint_trace = self._physics(model, data, target, info["target_buffer"])
    info["target_buffer"] = buffer
    info["rng"] = rng

    # Contacts: per foot (for air time and slip) and falls.
    contact = data._impl.contact
    g1, g2 = contact.geom[:, 0], contact.geom[:, 1]
    is_fall = (((g1 == self._floor) & jnp.isin(g2, self._fall_geoms))
               | ((g2 == self._floor) & jnp.isin(g1, self._fall_geoms)))
    fell = jnp.any(is_fall & (contact.dist < 0.0))
    touching = (contact.dist < 1e-3)[:, None]
    of_foot = (g1[:, None] == self._foot_geoms[None]) | (g2[:, None] == self._foot_geoms[None])  # [ncon, 4]
    foot_contact = jnp.any(of_foot & touching, axis=0).astype(jnp.float32)  # f32[4], floor or obstacle
    gravity = _quat_rotate_inverse(data.qpos[3:7], jnp.array([0.0, 0.0, -1.0]))
    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    terminated = fell | (gravity[2] > 0.0) | ~finite

    foot_vel = (data.site_xpos[self._foot_sites] - foot_pos_before) / C.CTRL_DT  # mean over the control step
    kin = self._kinematic_info(data, foot_vel)
    # Feet air time (legged_gym): a touch-down after a swing pays (air time - 0.1 s).
    contact_filt = jnp.maximum(foot_contact, info["last_contact"])  # debounce a one-step contact loss
    first_contact = (info["feet_air_time"] > 0.0) * contact_filt
    air_time = info["feet_air_time"] + C.CTRL_DT
    terms = self._reward_terms(data, info, action, gravity, kin, foot_vel, foot_contact, first_contact, air_time,
                               terminated)
    info["feet_air_time"] = air_time * (1.0 - contact_filt)
    info["last_contact"] = foot_contact
    scales = dataclasses.asdict(cfg.reward)
    metrics = {name: scales[name] * value for name, value in terms.items()}
    reward = sum(metrics.values())

    steps = info["steps"] + 1
    timeout = (steps >= cfg.episode_length) & ~terminated
    done = terminated | timeout
    info["steps"] = steps
    info["truncation"] = timeout.astype(jnp.float32)
    info["last_action"] = action
    passed = (data.qpos[0] > self._far_edge) & ~terminated
    info["obstacle_success"] = jnp.maximum(state.info["obstacle_success"], passed.astype(jnp.float32))
    info.update(kin)
    obs = self._observe(data, info, k_obs)
    obs = jnp.where(finite, obs, 0.0)  # a diverged env ends now; keep NaNs out of the learner's batch
    reward = jnp.where(finite, reward, 0.0)
    return state.replace(pipeline_state=data, obs=obs, reward=reward, done=done.astype(jnp.float32),
                         metrics=metrics, info=info), joint_trace

  # --- pieces -------------------------------------------------------------------------------------------------------
  def _randomized_model(self, friction: jax.Array, added_mass: jax.Array) -> mjx.Model:
    """The model with this env's floor friction and trunk mass.

    Only `geom_friction` and `body_mass` depend on per-env values, so under vmap only they are batched: the
    vmapped-model-with-in_axes-only-on-randomised-fields pattern."""
    geom_friction = jnp.asarray(self._nominal_friction).at[self._floor, 0].set(friction)
    body_mass = jnp.asarray(self._nominal_mass).at[self._trunk_body].add(added_mass)
    return self.mjx_model.tree_replace({"geom_friction": geom_friction, "body_mass": body_mass})

  def _physics(self, model: mjx.Model, data: mjx.Data, target: jax.Array,
               buffer: jax.Array) -> tuple[mjx.Data, jax.Array, jax.Array]:
    """4 physics steps; the PD sees the target of `lag_steps` physics steps ago (ring buffer of past targets)."""
    lag = self.config.lag_steps

    def substep(carry, _):
      data, buffer = carry
      if lag > 0:
        applied = buffer[0]
        buffer = jnp.concatenate([buffer[1:], target[None]], axis=0)
      else:
        applied = target
      data = mjx.step(model, data.replace(ctrl=applied))
      return (data, buffer), data.qpos[7:]

    # The per-substep joint angles are dropped by jit's dead-code elimination when unused (plain `step`).
    (data, buffer), joint_trace = jax.lax.scan(substep, (data, buffer), None, length=C.N_SUBSTEPS)
    return data, buffer, joint_trace

  def _kinematic_info(self, data: mjx.Data, foot_vel: jax.Array) -> dict[str, jax.Array]:
    """Noise-free quantities for the info dict: projection, phi, base height, qpos, qvel."""
    lin_vel = _quat_rotate_inverse(data.qpos[3:7], data.qvel[0:3])
    ang_vel = data.qvel[3:6]  # free joint angular velocity is already in the base frame
    projection = jnp.stack([lin_vel[0], lin_vel[1], ang_vel[2]])
    phi = jnp.concatenate([data.qvel[2:3], ang_vel[0:2], foot_vel[:, 2]])
    return {"projection": projection, "phi": phi, "base_height": data.qpos[2], "qpos": data.qpos,
            "qvel": data.qvel}

  def _observe(self, data: mjx.Data, info: dict[str, Any], key: jax.Array) -> jax.Array:
    """f32[48] in the layout of constants.OBS_SLICES, with uniform noise of half-width NOISE_LEVELS * obs_noise."""
    obs = jnp.concatenate([
        _quat_rotate_inverse(data.qpos[3:7], data.qvel[0:3]),
        data.qvel[3:6],
        _quat_rotate_inverse(data.qpos[3:7], jnp.array([0.0, 0.0, -1.0])),
        data.qpos[7:] - self._default_pose,
        data.qvel[6:],
        info["last_action"],
        info["command"],
    ])
    if self.config.obs_noise > 0:
      obs = obs + self._noise * jax.random.uniform(key, obs.shape, minval=-1.0, maxval=1.0)
    return obs

  def _sample_command(self, key: jax.Array) -> jax.Array:
    cfg = self.config
    if cfg.fixed_command is not None:
      return jnp.asarray(cfg.fixed_command, jnp.float32)
    lo = jnp.array([cfg.command_vx[0], cfg.command_vy[0], cfg.command_wz[0]], jnp.float32)
    hi = jnp.array([cfg.command_vx[1], cfg.command_vy[1], cfg.command_wz[1]], jnp.float32)
    return jax.random.uniform(key, (3,), minval=lo, maxval=hi)

  @staticmethod
  def _reward_names() -> tuple[str, ...]:
    return ("tracking_lin_vel", "tracking_ang_vel", "lin_vel_z", "ang_vel_xy", "orientation", "base_height",
            "torques", "action_rate", "feet_air_time", "feet_slip", "stand_still", "termination")

  def _reward_terms(self, data, info, action, gravity, kin, foot_vel, foot_contact, first_contact, air_time,
                    terminated) -> dict[str, jax.Array]:
    rcfg = self.config.reward
    command = info["command"]
    lin_vel = _quat_rotate_inverse(data.qpos[3:7], data.qvel[0:3])
    ang_vel = data.qvel[3:6]
    moving = (jnp.linalg.norm(command) > 0.05).astype(jnp.float32)
    terms = {
        "tracking_lin_vel": jnp.exp(-jnp.sum(jnp.square(lin_vel[:2] - command[:2])) / rcfg.tracking_sigma),
        "tracking_ang_vel": jnp.exp(-jnp.square(ang_vel[2] - command[2]) / rcfg.tracking_sigma),
        "lin_vel_z": jnp.square(data.qvel[2]),
        "ang_vel_xy": jnp.sum(jnp.square(ang_vel[:2])),
        "orientation": jnp.sum(jnp.square(gravity[:2])),
        "base_height": jnp.square(data.qpos[2] - rcfg.base_height_target),
        "torques": jnp.sum(jnp.square(data.actuator_force)),
        "action_rate": jnp.sum(jnp.square(action - info["last_action"])),
        "feet_air_time": jnp.sum((air_time - 0.1) * first_contact) * moving,
        "feet_slip": jnp.sum(foot_contact * jnp.sum(jnp.square(foot_vel[:, :2]), axis=-1)),
        "stand_still": jnp.sum(jnp.abs(data.qpos[7:] - self._default_pose)) * (1.0 - moving),
        "termination": terminated.astype(jnp.float32),
    }
    assert tuple(terms) == self._reward_names()
    return terms
