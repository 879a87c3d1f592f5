"""D4RL locomotion envs (walker2d, halfcheetah, ant) on MJX, and the env registry (`envs.register` / `envs.make`).

CPU budget: MJX programs are slow to build on a CPU (per env ~7 s of tracing, then XLA). So every env has ONE
compiled program, `jit(vmap(reset) + scan(vmap(step)))` over B = 4 envs and T = 10 steps, built once for the module
(`rollouts`) and read by every rollout test. Two things bring the three builds from ~85 s to ~40 s on 2 cores:
XLA's CPU optimisations are off for these programs (`FAST_XLA`: they run 10 steps, so building them is what costs;
~2x less XLA time), and each env's XLA compile runs in a background thread (XLA releases the GIL) while the next env
is traced. The whole file: ~55 s on an idle 2-core machine.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from brax.envs.base import Env, State

import envs
from doi_jax.errors import UserError
from envs.d4rl import LAYOUTS, layouts as L
from envs.d4rl.common import EpisodeLimit, make_config

NAMES = ("walker2d", "halfcheetah", "ant")
BUILD_ORDER = ("halfcheetah", "walker2d", "ant")  # longest XLA compile first: ant's compiles while nothing is traced
B = 4        # envs per batch: 0 and 1 share a reset key, 2 and 3 start perturbed (PERTURB)
T = 10       # control steps per rollout (the ant, dropped from 0.75 m, touches down within them)
EP = 4       # episode_length override: the rollouts run past the time limit
FAST_XLA = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}
NQ = {"walker2d": 9, "halfcheetah": 9, "ant": 15}
NV = {"walker2d": 9, "halfcheetah": 9, "ant": 14}
DT = {"walker2d": 0.008, "halfcheetah": 0.05, "ant": 0.05}  # gym's frame_skip × timestep

# Envs 2 and 3 of each batch: (qpos index, offset added after reset, terminates at the first step)
PERTURB = {
    "walker2d": [(2, 1.5, True),        # torso pitch ~1.5 rad, outside (-1, 1)
                 (1, 1.0, True)],       # torso at ~2.25 m, above 2.0
    "halfcheetah": [(2, math.pi, False),  # flipped onto its back: halfcheetah never terminates
                    (1, 1.0, False)],     # 1 m up in the air: neither
    "ant": [(2, 0.6, True),             # torso at ~1.35 m, above 1.0
            (7, math.nan, True)],       # a non-finite state: ends (gym's isfinite check), obs and reward zeroed
}


def _rollout_fn(env, name):
  idx = jnp.asarray([0, 0] + [i for i, _, _ in PERTURB[name]])
  off = jnp.asarray([0.0, 0.0] + [o for _, o, _ in PERTURB[name]], jnp.float32)

  def rollout(keys, actions):
    s0 = jax.vmap(env.reset)(keys)
    d = s0.pipeline_state
    start = s0.replace(pipeline_state=d.replace(qpos=d.qpos.at[jnp.arange(B), idx].add(off)))

    def f(s, a):
      s = jax.vmap(env.step)(s, a)
      return s, (s.obs, s.reward, s.done, s.info, s.metrics, s.pipeline_state)
    final, traj = jax.lax.scan(f, start, actions)
    return s0, final, traj
  return rollout


@pytest.fixture(scope="module")
def rollouts():
  """name -> dict(env, s0, final, traj = (obs, reward, done, info, metrics, pipeline_state) [T, B, ...],
  again = a second run, actions [T, B, A])."""
  return build_rollouts()


def build_rollouts() -> dict:
  keys = jax.random.split(jax.random.PRNGKey(0), 3)
  keys = jnp.stack([keys[0], keys[0], keys[1], keys[2]])
  out, pending = {}, {}
  with ThreadPoolExecutor(2) as pool:
    for name in BUILD_ORDER:
      env = envs.make(name, episode_length=EP)
      actions = jax.random.uniform(jax.random.PRNGKey(1), (T, B, env.action_size), minval=-1.0, maxval=1.0)
      actions = actions.at[:, 1].set(actions[:, 0])  # env 1 repeats env 0
      lowered = jax.jit(_rollout_fn(env, name)).lower(keys, actions)
      pending[name] = pool.submit(lowered.compile, FAST_XLA)
      out[name] = dict(env=env, actions=actions)
    for name in NAMES:
      run = pending[name].result()
      s0, final, traj = jax.device_get(run(keys, out[name]["actions"]))
      again = jax.device_get(run(keys, out[name]["actions"]))
      out[name].update(s0=s0, final=final, traj=traj, again=again)
  return out


# --- interface, shapes, determinism -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_sizes_and_bounds(rollouts, name):
  env = rollouts[name]["env"]  # envs.make(name, episode_length=EP)
  lay = LAYOUTS[name]
  assert isinstance(env, Env) and isinstance(env, EpisodeLimit) and env.backend == "mjx"
  assert env.observation_size == lay["obs_size"] == {"walker2d": 17, "halfcheetah": 17, "ant": 111}[name]
  assert env.action_size == lay["action_size"] == {"walker2d": 6, "halfcheetah": 6, "ant": 8}[name]
  assert env.episode_length == EP
  np.testing.assert_allclose(float(env.dt), DT[name], rtol=1e-6)
  m = env.unwrapped.mj_model
  assert m.nu == env.action_size and m.nq == NQ[name] and m.nv == NV[name]
  np.testing.assert_array_equal(m.actuator_ctrlrange, np.tile(L.ACTION_RANGE, (m.nu, 1)))
  assert m.actuator_ctrllimited.all()
  # the CPU model runs the MJX system's solver options (brax sets them on the system only)
  sys = env.unwrapped.sys
  for f in ("timestep", "iterations", "ls_iterations", "solver", "disableflags", "integrator"):
    assert float(getattr(m.opt, f)) == float(getattr(sys.opt, f)), f


@pytest.mark.parametrize("name", NAMES)
def test_shapes_under_jit_and_vmap(rollouts, name):
  r = rollouts[name]
  n_obs, n_act = r["env"].observation_size, r["env"].action_size
  s0, (obs, reward, done, info, metrics, _) = r["s0"], r["traj"]
  chex.assert_shape(s0.obs, (B, n_obs))
  chex.assert_shape(obs, (T, B, n_obs))
  chex.assert_shape([s0.reward, s0.done], (B,))
  chex.assert_shape([reward, done, info["truncation"], info["base_height"]], (T, B))
  chex.assert_shape(info["qpos"], (T, B, NQ[name]))
  chex.assert_shape(info["qvel"], (T, B, NV[name]))
  chex.assert_shape(info["projection"], (T, B, len(LAYOUTS[name]["projection"])))
  chex.assert_type([s0.obs, obs, reward, done, info["truncation"], info["qpos"]], np.float32)
  chex.assert_type([s0.info["steps"], info["steps"]], np.int32)
  assert set(s0.info) == set(r["final"].info) == {"steps", "truncation", "qpos", "qvel", "base_height", "projection",
                                                  "phi"}
  assert set(s0.metrics) == set(metrics) and all(np.asarray(v).dtype == np.float32 for v in metrics.values())
  assert r["actions"].shape == (T, B, n_act)
  # reset: nothing done yet; the info's projection is the observation's PROJECTION entries
  np.testing.assert_array_equal(s0.done, 0.0)
  np.testing.assert_array_equal(s0.info["steps"], 0)
  np.testing.assert_array_equal(info["projection"], obs[..., np.asarray(LAYOUTS[name]["projection"])])
  # φ of doi eval's successor representation: the observation's qvel entries (walker2d's clipped ones)
  phi = LAYOUTS[name]["phi"]
  assert [LAYOUTS[name]["obs_names"][i] for i in phi] == list(LAYOUTS[name]["phi_names"])
  assert all(n.endswith("_vel") or n[:7] in ("torso_v", "torso_w") for n in LAYOUTS[name]["phi_names"])
  assert len(phi) == NV[name]
  np.testing.assert_array_equal(info["phi"], obs[..., np.asarray(phi)])


@pytest.mark.parametrize("name", NAMES)
def test_determinism(rollouts, name):
  r = rollouts[name]
  # the same key gives the same episode (envs 0 and 1), bit for bit; another key another start
  for leaf in jax.tree.leaves(r["s0"]):     # [B, ...]
    np.testing.assert_array_equal(leaf[0], leaf[1])
  for leaf in jax.tree.leaves(r["traj"]):   # [T, B, ...]
    np.testing.assert_array_equal(leaf[:, 0], leaf[:, 1])
  assert not np.allclose(r["s0"].obs[0], r["s0"].obs[2])
  # running the compiled program again gives the same result
  for a, b in zip(jax.tree.leaves((r["s0"], r["final"], r["traj"])), jax.tree.leaves(r["again"])):
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", NAMES)
def test_reset_matches_gym(rollouts, name):
  """Reset states are gym's: the model's qpos0 + noise of the documented scale; the observation is gym's layout."""
  r = rollouts[name]
  cfg = r["env"].unwrapped.config
  q, v, obs = r["s0"].info["qpos"], r["s0"].info["qvel"], r["s0"].obs
  qpos0 = r["env"].unwrapped.mj_model.qpos0  # gym's (the ant's too, not brax's crouch)
  assert np.all(np.abs(q - qpos0) <= cfg.reset_noise_scale + 1e-6)
  if name == "walker2d":
    assert np.all(np.abs(v) <= cfg.reset_noise_scale + 1e-6)
    expect = np.concatenate([q[:, 1:], np.clip(v, -10, 10)], axis=1)
    expect[:, 0] += 1.25  # torso height = world z: the torso body sits 1.25 m above its rootz joint's zero
  elif name == "halfcheetah":
    expect = np.concatenate([q[:, 1:], v], axis=1)
  else:
    expect = np.concatenate([q[:, 2:], v, np.zeros((B, 84))], axis=1)
  np.testing.assert_allclose(obs, expect, rtol=0, atol=1e-6)


# --- termination and the episode limit --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_termination(rollouts, name):
  obs, reward, done, info, _, _ = rollouts[name]["traj"]
  for env_i, (_, _, terminates) in zip((2, 3), PERTURB[name]):
    assert done[0, env_i] == float(terminates), (name, env_i)
    assert info["truncation"][0, env_i] == 0.0
  if name == "ant":  # the non-finite state: observation and reward zeroed
    np.testing.assert_array_equal(obs[:, 3], 0.0)
    np.testing.assert_array_equal(reward[:, 3], 0.0)
  # the unperturbed envs stay healthy for the T steps; their obs stay finite
  assert np.all(np.isfinite(obs[:, :3]))
  np.testing.assert_array_equal(done[: EP - 1, :2], 0.0)


@pytest.mark.parametrize("name", NAMES)
def test_episode_limit(rollouts, name):
  """episode_length steps end in a time-out: done and truncation 1; past the limit (no reset) every step is one.
  The step after a time-out starts from done = 0 (brax's HalfCheetah would carry the done over as a termination)."""
  _, _, done, info, _, _ = rollouts[name]["traj"]
  np.testing.assert_array_equal(info["steps"][:, 0], np.arange(1, T + 1))
  expect = (np.arange(1, T + 1) >= EP).astype(np.float32)
  for i in (0, 1):
    np.testing.assert_array_equal(done[:, i], expect)
    np.testing.assert_array_equal(info["truncation"][:, i], expect)
  if name == "halfcheetah":  # never terminates: the perturbed ones time out too
    np.testing.assert_array_equal(info["truncation"][:, 2:], np.stack([expect] * 2, axis=1))


def test_default_episode_length_is_1000():
  assert L.DEFAULT_EPISODE_LENGTH == 1000
  assert envs.make("halfcheetah").episode_length == 1000
  from envs.d4rl.ant import AntConfig
  from envs.d4rl.walker2d import Walker2dConfig
  assert Walker2dConfig().episode_length == AntConfig().episode_length == 1000


@dataclasses.dataclass(frozen=True)
class _Line(Env):
  """A cheap env that passes `done` through its step as brax's HalfCheetah does (and never terminates)."""

  def reset(self, rng):
    zero = jnp.zeros((), jnp.float32)
    return State(pipeline_state=None, obs=jnp.zeros(1), reward=zero, done=zero, metrics={"x": zero})

  def step(self, state, action):
    return state.replace(obs=state.obs + action, reward=action[0], metrics={"x": state.obs[0]})

  observation_size = 1
  action_size = 1
  backend = "none"


def test_episode_limit_under_auto_reset():
  """EpisodeLimit inside the project's auto-reset (`wrap_for_training`): episodes of exactly episode_length steps,
  back to back; it leaves VmapAutoReset's own info keys (episode_metrics, episode_done) alone."""
  from envs.solo12 import wrap_for_training
  env = wrap_for_training(EpisodeLimit(_Line(), 3))
  state = env.reset(jax.random.split(jax.random.PRNGKey(0), 2))
  assert {"steps", "truncation", "first_state", "episode_metrics", "episode_done"} <= set(state.info)
  step = jax.jit(env.step)
  done, trunc, steps = [], [], []
  for _ in range(7):
    state = step(state, jnp.ones((2, 1)))
    done.append(state.done[0]), trunc.append(state.info["truncation"][0]), steps.append(state.info["steps"][0])
  np.testing.assert_array_equal(done, [0, 0, 1, 0, 0, 1, 0])
  np.testing.assert_array_equal(trunc, done)
  np.testing.assert_array_equal(steps, [1, 2, 3, 1, 2, 3, 1])
  with pytest.raises(UserError, match="episode_length"):
    EpisodeLimit(_Line(), 0)


# --- MJX against CPU MuJoCo -------------------------------------------------------------------------------------------
# float32 MJX against float64 MuJoCo (mj_step) on the same mj_model (same solver options), from the same start with
# the same ctrl. Measured over the T = 10 control steps (40-50 physics steps, contacts and joint limits active):
# |Δqpos| <= 8e-6 and |Δqvel| <= 1.2e-4 with |qvel| up to ~25, i.e. ~5e-6 relative: float32 round-off (1.2e-7)
# growing over the steps through the constraint solver. The tolerances leave >10x margin over that and are far below
# a wrong model: the ant's CPU model with its XML's solver options instead of brax's MJX ones (4 Newton iterations
# instead of 1, 50 line-search steps instead of 4, implicit damping on) is off by 0.47 in qpos and 12 in qvel.
QPOS_ATOL, QVEL_ATOL = 1e-4, 2e-3


def _cpu_rollout(m: mujoco.MjModel, qpos, qvel, actions, n_frames):
  d = mujoco.MjData(m)
  d.qpos[:], d.qvel[:] = qpos, qvel
  qs, vs = [], []
  for a in actions:
    d.ctrl[:] = a
    for _ in range(n_frames):
      mujoco.mj_step(m, d)
    qs.append(d.qpos.copy())
    vs.append(d.qvel.copy())
  return np.stack(qs), np.stack(vs)


def _n_frames(env) -> int:
  return int(round(float(env.dt) / env.mj_model.opt.timestep))


@pytest.mark.parametrize("name", NAMES)
def test_mjx_matches_cpu_mujoco(rollouts, name):
  r = rollouts[name]
  env = r["env"].unwrapped
  s0, info = r["s0"], r["traj"][3]
  for i in ((0, 2) if name == "halfcheetah" else (0,)):  # halfcheetah: also the flipped one (other contacts)
    q0 = np.asarray(s0.info["qpos"][i], np.float64)
    if i == 2:
      q0[PERTURB[name][0][0]] += PERTURB[name][0][1]
    q, v = _cpu_rollout(env.mj_model, q0, np.asarray(s0.info["qvel"][i], np.float64),
                        np.asarray(r["actions"][:, i], np.float64), _n_frames(env))
    np.testing.assert_allclose(info["qpos"][:, i], q, rtol=0, atol=QPOS_ATOL, err_msg=f"{name} env {i} qpos")
    np.testing.assert_allclose(info["qvel"][:, i], v, rtol=0, atol=QVEL_ATOL, err_msg=f"{name} env {i} qvel")


# --- ant contact forces -----------------------------------------------------------------------------------------------
def test_ant_contact_forces(rollouts):
  """Default: observation[27:] is 0, as in D4RL's ant datasets. contact_forces=True: clip(cfrc_ext, -1, 1) in gym's
  14-body rows, as CPU MuJoCo's mj_rnePostConstraint after the same physics steps gives it (measured: within 7e-6),
  on every step of env 0's rollout; the ant, dropped from 0.75 m, touches down on its feet within it."""
  from envs.d4rl.ant import _cfrc_rows
  r = rollouts["ant"]
  np.testing.assert_array_equal(r["traj"][0][..., 27:], 0.0)
  env = envs.make("ant", contact_forces=True).unwrapped  # the same model: reuse the default env's states
  states = jax.tree.map(lambda x: x[:, 0], r["traj"][5])  # env 0's pipeline state after each step
  cf = np.asarray(jax.jit(jax.vmap(env.contact_forces), compiler_options=FAST_XLA)(states)).reshape(T, 14, 6)
  m, rows = env.mj_model, _cfrc_rows(env.mj_model)
  info, s0 = r["traj"][3], r["s0"]
  for t in range(T):
    d = mujoco.MjData(m)
    d.qpos[:] = s0.info["qpos"][0] if t == 0 else info["qpos"][t - 1, 0]
    d.qvel[:] = s0.info["qvel"][0] if t == 0 else info["qvel"][t - 1, 0]
    d.ctrl[:] = r["actions"][t, 0]
    for _ in range(_n_frames(env)):
      mujoco.mj_step(m, d)
    mujoco.mj_rnePostConstraint(m, d)
    expect = np.zeros((14, 6))
    expect[rows[1:]] = d.cfrc_ext[1:]
    np.testing.assert_allclose(cf[t], np.clip(expect, -1.0, 1.0), rtol=0, atol=1e-4, err_msg=f"step {t}")
  touching = sorted({L.ANT_BODIES[b] for t in range(T) for b in np.nonzero(np.abs(cf[t]).sum(axis=1))[0]})
  assert touching and set(touching) <= {"front_left_foot", "front_right_foot", "back_left_foot", "back_right_foot"}


def test_ant_heading_rewards_the_velocity_along_it():
  """heading_deg h: the forward term of the reward is the torso's velocity along (cos h, sin h), the rest as gym's;
  0 (the default) is gym's x velocity. One step of a compiled program (the ant's step, no scan)."""
  h = 120.0
  env = envs.make("ant", heading_deg=h)
  assert envs.make("ant").unwrapped.config.heading_deg == 0.0
  s = env.reset(jax.random.PRNGKey(3))
  a = jnp.linspace(-0.8, 0.8, 8)
  n = jax.jit(env.step, compiler_options=FAST_XLA)(s, a)
  m = {k: float(v) for k, v in n.metrics.items()}
  along = m["x_velocity"] * math.cos(math.radians(h)) + m["y_velocity"] * math.sin(math.radians(h))
  assert abs(m["x_velocity"]) + abs(m["y_velocity"]) > 1e-3  # the step moved the torso
  assert m["reward_forward"] == pytest.approx(along, abs=1e-5) and m["forward_reward"] == m["reward_forward"]
  assert float(n.reward) == pytest.approx(along + m["reward_survive"] + m["reward_ctrl"], abs=1e-5)
  with pytest.raises(UserError, match="heading_deg: must be a finite angle"):
    envs.make("ant", heading_deg=float("inf"))


# --- layouts ----------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_layout_matches_model(name):
  mod = envs.d4rl.module(name)
  m = mod.build_mj_model()
  lay = LAYOUTS[name]
  assert mod.OBS_SIZE == len(mod.OBS_NAMES) == lay["obs_size"] and mod.PROJECTION == lay["projection"]
  assert len(set(mod.OBS_NAMES)) == len(mod.OBS_NAMES)
  covered = np.concatenate([np.arange(lay["obs_size"])[s] for s in mod.OBS_SLICES.values()])
  np.testing.assert_array_equal(np.sort(covered), np.arange(lay["obs_size"]))
  joints = [m.joint(j).name for j in range(m.njnt)]
  if name == "ant":
    assert joints[1:] == list(L.ANT_HINGES)
    assert mod.OBS_NAMES[5:13] == tuple(f"{j}_pos" for j in joints[1:])
    proj = ("torso_vx", "torso_vy", "torso_z")
  else:
    assert tuple(joints) == {"walker2d": L.WALKER2D_JOINTS, "halfcheetah": L.HALFCHEETAH_JOINTS}[name]
    assert mod.OBS_NAMES[:8] == tuple(f"{j}_pos" for j in joints[1:])
    assert mod.OBS_NAMES[8:] == tuple(f"{j}_vel" for j in joints)
    proj = ("rootx_vel", "rootz_pos", "rooty_pos")
  assert tuple(mod.OBS_NAMES[i] for i in mod.PROJECTION) == proj
  assert len(lay["obs_low"]) == lay["obs_size"] and all(lo < hi for lo, hi in zip(lay["obs_low"], lay["obs_high"]))


# --- configs and the registry -----------------------------------------------------------------------------------------
def test_d4rl_config_errors():
  with pytest.raises(UserError, match=r"env 'walker2d': unknown config field\(s\) no_such_field"):
    envs.make("walker2d", no_such_field=1)
  with pytest.raises(UserError, match=r"env 'ant'.*fixed_command.*AntConfig fields"):
    envs.make("ant", fixed_command=(1.0, 0.0, 0.0))  # a Solo12 field
  with pytest.raises(UserError, match=r"env 'halfcheetah'.*episode_length"):
    envs.make("halfcheetah", episode_length=0)
  with pytest.raises(UserError, match=r"env 'walker2d'.*healthy_z_range"):
    envs.make("walker2d", healthy_z_range=(2.0, 0.8))
  with pytest.raises(UserError, match="unknown env 'hopper'; known: solo12_locomotion, solo12_obstacle, walker2d"):
    envs.make("hopper")
  from envs.d4rl.ant import AntConfig
  assert make_config("ant", AntConfig, {"healthy_z_range": [0.3, 1.0]}).healthy_z_range == (0.3, 1.0)  # JSON lists


def test_builtin_registry():
  assert envs.names()[:5] == ("solo12_locomotion", "solo12_obstacle", "walker2d", "halfcheetah", "ant")
  assert envs.NAMES == envs.names()
  for name in NAMES:
    # the classifier sees the whole state (ant: qpos and qvel), the discriminator the task-level torso entries
    assert envs.projection(name) == list(LAYOUTS[name]["classifier_projection"])
    assert envs.projection(name) == list(range({"ant": 27}.get(name, 17)))
    assert envs.disc_projection(name) == list(LAYOUTS[name]["projection"])
    assert envs.projection_attrs(name) == {"projection": envs.projection(name),
                                           "disc_projection": envs.disc_projection(name)}
    assert envs.observation_names(name) == list(LAYOUTS[name]["obs_names"])
    assert callable(envs.render_fn(name))
  # the override names, so that a caller can pass e.g. Solo12's fixed_command only where it exists
  assert "episode_length" in envs.config_fields("walker2d") and "fixed_command" not in envs.config_fields("ant")
  assert {"fixed_command", "randomize", "episode_length"} <= envs.config_fields("solo12_obstacle")
  assert "contact_forces" in envs.config_fields("ant")
  # Solo12's lookups give what `doi collect` writes today
  from doi_jax.collect import _projection_and_names
  for name in ("solo12_locomotion", "solo12_obstacle"):
    assert envs.disc_projection(name) is None  # the discriminator sees Π(s), as before the option
    assert ({"projection": envs.projection(name)}, envs.observation_names(name)) == _projection_and_names(name)


@dataclasses.dataclass(frozen=True)
class _PointMass(Env):
  """A user's env: a point on a line pushed by the action, episodes of `horizon` steps."""

  mass: float = 1.0
  horizon: int = 3

  def reset(self, rng):
    x = jax.random.uniform(rng, (), minval=-1.0, maxval=1.0)
    zero = jnp.zeros((), jnp.float32)
    return State(pipeline_state=None, obs=jnp.stack([x, zero]), reward=zero, done=zero,
                 info={"steps": jnp.zeros((), jnp.int32), "truncation": zero})

  def step(self, state, action):
    x, v = state.obs
    v = v + action[0] / self.mass
    steps = state.info["steps"] + 1
    timeout = (steps >= self.horizon).astype(jnp.float32)
    return state.replace(obs=jnp.stack([x + v, v]), reward=-jnp.abs(x + v), done=timeout,
                         info={"steps": steps, "truncation": timeout})

  observation_size = 2
  action_size = 1
  backend = "none"


def test_register_a_user_env():
  def make_point(mass: float = 1.0, horizon: int = 3):
    return _PointMass(mass=mass, horizon=horizon)

  envs.register("test_point", make_point, projection=(0,), obs_names=("x", "v"), description="a test env")
  try:
    assert "test_point" in envs.names() and "test_point" in envs.NAMES
    env = envs.make("test_point", mass=2.0)
    assert env.mass == 2.0
    s = jax.jit(env.step)(jax.jit(env.reset)(jax.random.PRNGKey(0)), jnp.ones(1))
    np.testing.assert_allclose(s.obs[1], 0.5)
    assert envs.projection("test_point") == [0] and envs.observation_names("test_point") == ["x", "v"]
    assert envs.render_fn("test_point") is None and envs.spec("test_point").description == "a test env"
    assert envs.config_fields("test_point") == {"mass", "horizon"}  # from the factory's signature
    with pytest.raises(UserError, match=r"env 'test_point': unknown config field\(s\) weight; accepted: horizon, mass"):
      envs.make("test_point", weight=1.0)
    with pytest.raises(UserError, match="already registered"):
      envs.register("test_point", make_point)
    assert envs.disc_projection("test_point") is None and envs.projection_attrs("test_point") == {"projection": [0]}
    envs.register("test_point", make_point, projection=(0, 1), disc_projection=lambda: (1,), replace=True)
    assert envs.projection_attrs("test_point") == {"projection": [0, 1], "disc_projection": [1]}
    with pytest.raises(UserError, match=r"env 'test_point': disc_projection must be observation indices"):
      envs.register("test_point", make_point, disc_projection=(-1,), replace=True)
    with pytest.raises(UserError, match=r"envs.register\('test_point'\): disc_projection index 2 is out of range"):
      envs.register("test_point", make_point, disc_projection=(2,), obs_names=("x", "v"), replace=True)
    with pytest.raises(UserError, match=r"env 'test_point': projection repeats indices: \[0, 0\]"):
      envs.register("test_point", make_point, projection=(0, 0), replace=True)
    envs.register("test_point", lambda: _PointMass(horizon=5), replace=True)  # replaced; lazy lookups unset
    assert envs.make("test_point").horizon == 5 and envs.projection("test_point") is None
  finally:
    envs.unregister("test_point")
  assert "test_point" not in envs.names()
  with pytest.raises(UserError, match="unknown env 'test_point'"):
    envs.make("test_point")
  with pytest.raises(UserError, match="already registered"):
    envs.register("walker2d", make_point)  # built-ins are not replaced by accident


def test_register_checks_its_input():
  with pytest.raises(UserError, match="name must be"):
    envs.register("has space", lambda: None)
  with pytest.raises(UserError, match="factory must be callable"):
    envs.register("x_env", 3)
  with pytest.raises(UserError, match="out of range"):
    envs.register("x_env", lambda: None, projection=(0, 2), obs_names=("a", "b"))
  with pytest.raises(UserError, match="ints >= 0"):
    envs.register("x_env", lambda: None, projection=(0.5,))
  assert "x_env" not in envs.names()


# --- rendering --------------------------------------------------------------------------------------------------------
@pytest.mark.render  # skipped without an OpenGL backend (tests/conftest.py says what to install)
@pytest.mark.parametrize("name", NAMES)
def test_render_frames(name):
  m = envs.d4rl.module(name).build_mj_model()
  qpos = np.stack([m.qpos0, m.qpos0 + 0.1])
  frames = envs.render_fn(name)(qpos, height=48, width=64)
  assert frames.shape == (2, 48, 64, 3) and frames.dtype == np.uint8
  assert frames.std() > 1.0  # a scene, not a blank image
