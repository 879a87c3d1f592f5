"""Ant (gym Ant-v2, as in D4RL's ant-*-v2) on MJX: brax's `Ant` with backend 'mjx' and gym's 111-d observation.

Model: brax's ant.xml (gym's model, bodies without joints fused into their parents as brax loads it) with brax's
MJX solver settings (Newton, 1 iteration, 4 line-search steps, no implicit Euler damping). 5 physics steps of 10 ms
per control step (dt 0.05 s, gym's frame_skip 5).

Observation (111, gym's layout): qpos[2:] (13: torso z, torso quaternion w x y z, 8 joint angles), qvel (14: torso
linear velocity in the world frame, torso angular velocity, 8 joint velocities), then clip(cfrc_ext, -1, 1) of
gym's 14 bodies (84). brax's own Ant stops at the first 27 (it has no contact forces). The last 84 entries:

- `contact_forces=False` (default): zeros. This is what D4RL's ant-*-v2 datasets hold: they were recorded with
  MuJoCo >= 2.0, which no longer fills cfrc_ext in mj_step (mj_rnePostConstraint is not called), so every
  contact-force entry of those datasets is 0 (D4RL issue #143, gym issue #1541), and their reward has no contact
  cost. Policies and data stay interchangeable with D4RL's; the classifier gets nothing from these entries.
- `contact_forces=True`: the forces gym meant (as on MuJoCo 1.5), from `mjx.rne_postconstraint`, and gym's contact
  cost `contact_cost_weight * |clip(cfrc_ext)|²` in the reward. The model's fused bodies change where a force
  shows: the four hip-capsule bodies (front_left_leg, front_right_leg, back_leg, right_back_leg) are part of the
  torso, so their rows stay 0 and contacts on them count in the torso's row; the world's row is 0 as in MuJoCo.

Reward: x velocity of the torso + 1 (alive) - 0.5 |a|² (- the contact cost). With `heading_deg` h ≠ 0 (not gym's),
the first term is the torso's velocity along (cos h, sin h) instead: an expert for another direction of travel, whose
episodes give an offline mixture behaviour the x-running expert does not have (`doi collect --extra-experts`).
Termination: torso z outside [0.2, 1.0] m (and, as gym, a non-finite state). Reset: gym's qpos0 (torso at 0.75 m,
every joint angle 0; brax's Ant starts from a crouch of its own, torso at 0.55 m, ankles at ±1 rad) + U(±0.1), qvel
N(0, 0.1²). Actions [-1, 1]^8 (torques, gear 150). Episodes end after 1000 steps (`EpisodeLimit`).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
from envs._mjx import mjx  # before brax: quietly (envs/_mjx.py)
import numpy as np
from brax.envs import ant as _brax
from brax.envs.base import State

from doi_jax.errors import UserError

from envs.d4rl import layouts as L
from envs.d4rl.common import D4RLEnv, EpisodeLimit, check_common, check_range, make_config, quiet_brax, sync_mj_model
from envs.d4rl.common import render_frames as _render

NAME = "ant"
OBS_NAMES = L.ANT_OBS_NAMES
OBS_SLICES = L.ANT_OBS_SLICES
OBS_SIZE = len(OBS_NAMES)
ACTION_SIZE = 8
PROJECTION = L.ANT_PROJECTION
PHI = L.ANT_PHI


@dataclasses.dataclass(frozen=True)
class AntConfig:
  """Ant settings (`envs.make("ant", **overrides)` overrides any field); defaults = gym / D4RL."""

  episode_length: int = L.DEFAULT_EPISODE_LENGTH
  """Control steps (50 ms each) before a time-out."""
  ctrl_cost_weight: float = 0.5
  healthy_reward: float = 1.0
  """Reward per step alive."""
  terminate_when_unhealthy: bool = True
  healthy_z_range: tuple[float, float] = (0.2, 1.0)
  """Torso heights (m) of a healthy ant."""
  reset_noise_scale: float = 0.1
  """Half-width of the uniform qpos noise and standard deviation of the qvel noise at reset."""
  contact_forces: bool = False
  """Fill observation[27:111] with the clipped contact forces (and charge the contact cost); False = zeros, as in
  D4RL's ant datasets (see the module docstring)."""
  contact_cost_weight: float = 5e-4
  """gym's 0.5 * 1e-3; used only with contact_forces."""
  heading_deg: float = 0.0
  """Direction (degrees from +x towards +y) whose torso velocity the forward reward measures; 0 = gym's +x."""

  def __post_init__(self):
    check_common(self)
    check_range(self, "healthy_z_range")
    if not np.isfinite(self.heading_deg):
      raise UserError(f"AntConfig.heading_deg: must be a finite angle in degrees (got {self.heading_deg!r})")


def _cfrc_rows(mj_model: mujoco.MjModel) -> np.ndarray:
  """int[nbody]: the row of gym's 14-body cfrc_ext that each body of the (fused) model fills."""
  rows = []
  for b in range(mj_model.nbody):
    name = mj_model.body(b).name
    if name:
      rows.append(L.ANT_BODIES.index(name))
    else:  # the unnamed foot body of leg i, child of aux_i
      rows.append(L.ANT_BODIES.index(mj_model.body(mj_model.body_parentid[b]).name) + 1)
  if len(set(rows)) != len(rows):
    raise ValueError(f"ant: bodies {[mj_model.body(b).name for b in range(mj_model.nbody)]} do not map onto gym's")
  return np.asarray(rows, np.int32)


class Ant(D4RLEnv, _brax.Ant):
  """brax's Ant on MJX with gym's 111-d observation and the D4RLEnv layer."""

  NAME = NAME
  OBSERVATION = ("qpos[2:] (torso z, torso quaternion w x y z, 8 joint angles), qvel (14: torso linear velocity in the "
                 "world frame, torso angular velocity, 8 joint velocities), then 84 contact-force entries that are 0 "
                 "(as in D4RL's ant-v2 files) unless the env was made with contact_forces=True, in gym's Ant-v2 order "
                 "(the names)")

  def __init__(self, config: AntConfig = AntConfig()):
    self.config = config
    self.full_forward_at_reset = config.contact_forces  # the reset observation's forces need the forward pass
    with quiet_brax():
      super().__init__(ctrl_cost_weight=config.ctrl_cost_weight, use_contact_forces=False,
                       healthy_reward=config.healthy_reward,
                       terminate_when_unhealthy=config.terminate_when_unhealthy,
                       healthy_z_range=tuple(config.healthy_z_range), reset_noise_scale=config.reset_noise_scale,
                       exclude_current_positions_from_observation=True, backend="mjx")
    sync_mj_model(self.sys)
    # gym's start pose (the model's qpos0: torso at 0.75 m, joint angles 0), not brax's crouch (init_qpos of the XML)
    self.sys = self.sys.replace(init_q=jnp.asarray(self.sys.mj_model.qpos0, jnp.float32))
    self._rows = _cfrc_rows(self.sys.mj_model)

  def contact_forces(self, pipeline_state) -> jax.Array:
    """f32[84]: clip(cfrc_ext, -1, 1) in gym's 14-body layout (zeros unless config.contact_forces).

    From the contacts and constraint forces that the state's last physics step solved for, i.e. before its final
    integration, as gym's cfrc_ext after mj_step (tests/test_d4rl_envs.py compares it with mj_rnePostConstraint)."""
    if not self.config.contact_forces:
      return jnp.zeros((84,), jnp.float32)
    d = mjx.rne_postconstraint(self.sys, pipeline_state)
    cfrc = d._impl.cfrc_ext if hasattr(d, "_impl") else d.cfrc_ext
    out = jnp.zeros((len(L.ANT_BODIES), 6), jnp.float32).at[self._rows[1:]].set(cfrc[1:])
    return jnp.clip(out, -1.0, 1.0).reshape(-1)

  def _get_obs(self, pipeline_state) -> jax.Array:
    return jnp.concatenate([super()._get_obs(pipeline_state), self.contact_forces(pipeline_state)])

  def step(self, state: State, action: jax.Array) -> State:
    nstate = super().step(state, action)
    if self.config.heading_deg != 0.0:  # brax's forward term is the x velocity: swap it for the one along h
      h = np.radians(self.config.heading_deg)
      m = nstate.metrics
      forward = m["x_velocity"] * np.cos(h) + m["y_velocity"] * np.sin(h)
      nstate = nstate.replace(reward=nstate.reward - m["reward_forward"] + forward,
                              metrics=dict(m, reward_forward=forward, forward_reward=forward))
    if not self.config.contact_forces:
      return nstate
    cost = self.config.contact_cost_weight * jnp.sum(jnp.square(nstate.obs[27:]))
    return nstate.replace(reward=nstate.reward - cost, metrics=dict(nstate.metrics, reward_contact=-cost))


CONFIG = AntConfig


def make(**overrides) -> EpisodeLimit:
  """Ant with `AntConfig` fields overridden, inside its episode limit."""
  cfg = make_config(NAME, AntConfig, overrides)
  return EpisodeLimit(Ant(cfg), cfg.episode_length)


@functools.lru_cache(maxsize=1)
def build_mj_model() -> mujoco.MjModel:
  """The CPU model (brax's ant.xml as brax loads it), for rendering."""
  from brax.io import mjcf
  from etils import epath
  with quiet_brax():
    return mjcf.load_mjmodel(epath.resource_path("brax") / "envs/assets/ant.xml")


def render_frames(qpos: np.ndarray, height: int = 240, width: int = 320, camera: str | int | None = None,
                  fixed_view=None, **unused_scene) -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, 15] (camera None = the torso-tracking camera "track").
  fixed_view: the poses that camera "fixed" keeps in view (default: qpos)."""
  return _render(build_mj_model(), qpos, height, width, camera, fixed_view)
