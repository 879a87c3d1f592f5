"""What the three D4RL envs share: the episode limit, the layer over brax's env classes, configs, rendering.

Conventions (the same as envs.solo12, so trainers, `wrap_for_training` and collection treat every env alike):
`state.done` is 1 on termination or time-out, `state.info["truncation"]` is 1 on time-out only, `info["steps"]`
(int32) counts control steps; the env never resets itself (an auto-reset wrapper does). Every state's info also has
`qpos`, `qvel` (the MJX state), `base_height` (the torso's world z, m), `projection` (the observation entries of
`PROJECTION`) and `phi` (the entries of `layouts` PHI: the features of the successor representation `doi eval`
compares skills by; the observation's qvel, see envs/d4rl/layouts.py for why).
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from envs._mjx import mjx  # before brax: quietly (envs/_mjx.py)
import numpy as np
from brax.base import Motion, Transform
from brax.envs.base import Env, State, Wrapper
from brax.mjx import pipeline as brax_mjx_pipeline
from brax.mjx.base import State as PipelineState

from doi_jax.errors import UserError
from envs.d4rl.layouts import LAYOUTS


class EpisodeLimit(Wrapper):
  """Ends an episode after `episode_length` control steps: `done` = 1 and `info["truncation"]` = 1 (unless it
  terminated in the same step), `info["steps"]` = steps taken.

  brax's EpisodeWrapper would do the same but also keeps `episode_metrics` / `episode_done` in the info, which the
  project's auto-reset (`envs.solo12.wrap_for_training`, `VmapAutoReset`) owns and strips before every step; this
  wrapper leaves them to it. Past the limit (no reset) every step stays a time-out. The inner env is stepped
  from done = 0, so an env that passes `done` through its step (brax's HalfCheetah) does not turn a time-out
  into a termination.
  """

  def __init__(self, env: Env, episode_length: int):
    super().__init__(env)
    if int(episode_length) < 1:
      raise UserError(f"episode_length must be >= 1 (got {episode_length!r})")
    self.episode_length = int(episode_length)

  def reset(self, rng: jax.Array) -> State:
    state = self.env.reset(rng)
    info = dict(state.info, steps=jnp.zeros((), jnp.int32), truncation=jnp.zeros((), jnp.float32))
    return state.replace(info=info)

  def step(self, state: State, action: jax.Array) -> State:
    # the inner env steps from done = 0, as under brax's AutoResetWrapper: a time-out is not carried over
    nstate = self.env.step(state.replace(done=jnp.zeros_like(state.done)), action)
    steps = state.info["steps"] + 1
    terminated = nstate.done > 0
    timeout = (steps >= self.episode_length) & ~terminated
    info = dict(nstate.info, steps=steps, truncation=timeout.astype(jnp.float32))
    return nstate.replace(done=(terminated | timeout).astype(jnp.float32), info=info)


class D4RLEnv:
  """Mixed in before a brax env class (`class Walker2d(D4RLEnv, brax.envs.walker2d.Walker2d)`).

  On top of brax's reset/step (which give the physics, observation, reward and termination): fixed
  `observation_size` / `action_size` (brax's would run an un-jitted reset to find out), float32 outputs of fixed
  dtype (brax mixes Python floats and weak types into reward / done / metrics, which makes jit retrace), the info
  keys of the module docstring, and a guard: a state with non-finite qpos / qvel ends the episode (done 1) with
  observation and reward zeroed, as gym's Ant-v2 termination (`np.isfinite(state).all()`) does; here for all
  three. Each step starts from done = 0, so the done of the previous step (a time-out, say) is never carried over
  (brax's HalfCheetah step would keep it).

  Reset computes kinematics only (positions, orientations, centres of mass, body velocities: what the observation,
  the info and the first step's forward reward read), not brax's full `mjx.forward`: contacts, constraint forces and
  accelerations of the reset state stay zero. The first `mjx.step` runs the whole forward pass from qpos / qvel
  anyway, so episodes are the same (tests/test_d4rl_envs.py checks them against CPU MuJoCo); the reset program
  traces and compiles in about half the time (per env on a CPU: ~5 s tracing and ~9 s XLA less). An env whose
  reset observation needs forces sets `full_forward_at_reset`.
  """

  NAME: str = ""  # key of layouts.LAYOUTS
  config: Any
  full_forward_at_reset: bool = False

  @property
  def layout(self) -> dict:
    return LAYOUTS[self.NAME]

  @property
  def observation_size(self) -> int:
    return self.layout["obs_size"]

  @property
  def action_size(self) -> int:
    return self.layout["action_size"]

  @property
  def mj_model(self) -> mujoco.MjModel:
    """The CPU model that the MJX system was built from, with the same solver options (for mujoco.mj_step)."""
    return self.sys.mj_model

  def control_mapping(self) -> dict[str, Any]:
    """What a controller outside this simulator must do with an action (`doi export` writes it with the policy)."""
    return {"dt": round(float(self.dt), 6),
            "mapping": (f"actuator control = action (the actuators' order); each actuator's force = gear · control, "
                        f"held for {self._n_frames} physics steps of {float(self.sys.opt.timestep):.6g} s"),
            "physics_dt": round(float(self.sys.opt.timestep), 6),
            "observation": self.OBSERVATION}

  def reset(self, rng: jax.Array) -> State:
    return self._finish(super().reset(rng))

  def pipeline_init(self, q: jax.Array, qd: jax.Array, act: jax.Array | None = None,
                    ctrl: jax.Array | None = None) -> PipelineState:
    """brax's MJX `pipeline.init` with kinematics in place of the full forward pass (see the class docstring)."""
    if self.full_forward_at_reset:
      return super().pipeline_init(q, qd, act, ctrl)
    sys = self.sys
    data = mjx.make_data(sys).replace(qpos=q, qvel=qd)
    if act is not None:
      data = data.replace(act=act)
    if ctrl is not None:
      data = data.replace(ctrl=ctrl)
    data = mjx.com_vel(sys, mjx.com_pos(sys, mjx.kinematics(sys, data)))
    # the rest as brax.mjx.pipeline.init packs it
    x = Transform(pos=data.xpos[1:], rot=data.xquat[1:])
    cvel = Motion(vel=data.cvel[1:, 3:], ang=data.cvel[1:, :3])
    offset = Transform.create(pos=data.xpos[1:, :] - data.subtree_com[sys.body_rootid[1:]])
    xd = offset.vmap().do(cvel)
    args = dict(data.__dict__)
    args["contact"] = brax_mjx_pipeline._reformat_contact(sys, data._impl.contact if hasattr(data, "_impl")
                                                          else data.contact)
    return PipelineState(q=data.qpos, qd=data.qvel, x=x, xd=xd, **args)

  def step(self, state: State, action: jax.Array) -> State:
    # brax's step updates the metrics dict of the state it is given in place: hand it a copy
    inner = state.replace(done=jnp.zeros_like(state.done), metrics=dict(state.metrics), info=dict(state.info))
    return self._finish(super().step(inner, action))

  def _finish(self, state: State) -> State:
    d = state.pipeline_state
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
    obs = jnp.where(finite, f32(state.obs), 0.0)
    metrics = {k: jnp.where(finite, f32(v), 0.0) for k, v in state.metrics.items()}
    info = dict(state.info)
    info.update(qpos=d.qpos, qvel=d.qvel, base_height=f32(d.x.pos[0, 2]),
                projection=obs[jnp.asarray(self.layout["projection"])], phi=obs[jnp.asarray(self.layout["phi"])])
    return state.replace(obs=obs, reward=jnp.where(finite, f32(state.reward), 0.0),
                         done=jnp.where(finite, f32(state.done), 1.0), metrics=metrics, info=info)


def sync_mj_model(sys) -> mujoco.MjModel:
  """Copies the solver options that brax set on the MJX system (`sys.tree_replace({'opt.…': …})`, which leaves
  `sys.mj_model` as loaded) into `sys.mj_model`, so that a CPU `mujoco.mj_step` on it runs the same physics."""
  m = sys.mj_model
  m.opt.timestep = float(sys.opt.timestep)
  m.opt.solver = int(sys.opt.solver)
  m.opt.iterations = int(sys.opt.iterations)
  m.opt.ls_iterations = int(sys.opt.ls_iterations)
  m.opt.disableflags = int(sys.opt.disableflags)
  m.opt.integrator = int(sys.opt.integrator)
  return m


@contextlib.contextmanager
def quiet_brax():
  """Model loading without two warnings that say nothing about these envs.

  brax's MJCF loader warns on every load that brax's own pipelines are unmaintained (these envs use MJX), and
  MuJoCo 4 warns that gym's half_cheetah.xml uses the deprecated compiler attribute `settotalmass` (still applied:
  the model is gym's). MuJoCo's default handler would also append that to MUJOCO_LOG.TXT in the working directory
  at every load. Other MuJoCo warnings while loading become Python warnings.
  """
  previous = mujoco.get_mju_user_warning()

  def on_warning(msg: str) -> None:
    if "settotalmass" not in msg:
      warnings.warn(f"MuJoCo: {msg}", stacklevel=2)

  with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Brax System, piplines and environments are not actively")
    mujoco.set_mju_user_warning(on_warning)
    try:
      yield
    finally:
      mujoco.set_mju_user_warning(previous)


def make_config(env_name: str, config_cls: type, overrides: dict[str, Any]):
  """`config_cls(**overrides)`, with a UserError naming the env and the field for unknown fields or bad values."""
  fields = {f.name: f for f in dataclasses.fields(config_cls)}
  unknown = sorted(set(overrides) - set(fields))
  if unknown:
    raise UserError(f"env {env_name!r}: unknown config field(s) {', '.join(unknown)}; "
                    f"{config_cls.__name__} fields: {', '.join(sorted(fields))}")
  kw = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}  # JSON / CLI give lists
  try:
    return config_cls(**kw)
  except UserError as e:
    raise UserError(f"env {env_name!r}: {e}") from e


def check_range(cfg, field: str) -> None:
  """`cfg.field` must be a (lo, hi) pair with lo < hi."""
  value = getattr(cfg, field)
  if len(value) != 2 or not value[0] < value[1]:
    raise UserError(f"{type(cfg).__name__}.{field}: must be a (lo, hi) pair with lo < hi (got {value!r})")


def check_common(cfg) -> None:
  """Checks the fields every D4RL config has."""
  name = type(cfg).__name__
  if int(cfg.episode_length) < 1:
    raise UserError(f"{name}.episode_length: must be >= 1 control step (got {cfg.episode_length!r})")
  if cfg.reset_noise_scale < 0:
    raise UserError(f"{name}.reset_noise_scale: must be >= 0 (got {cfg.reset_noise_scale!r})")


def render_frames(mj_model: mujoco.MjModel, qpos: np.ndarray, height: int = 240, width: int = 320,
                  camera: str | int | None = None, fixed_view=None) -> np.ndarray:
  """uint8[T, H, W, 3] frames of the poses qpos [T, nq] with mujoco.Renderer on the CPU model (camera None = the
  model's torso-tracking camera "track"). Needs an OpenGL backend (see envs/rendering.py)."""
  from envs.rendering import model_frames
  return model_frames(mj_model, qpos, height, width, "track" if camera is None else camera, fixed_view=fixed_view)
