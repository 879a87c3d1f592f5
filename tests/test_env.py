"""Solo12 MJX env: the contract's interface, standing, domain randomisation, lag, episode ends, obstacle, render.

CPU budget: three compiled (reset, rollout) pairs shared through module-scoped fixtures, 4 envs each.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from doi_jax.errors import UserError
from envs.solo12 import OBS_SLICES, PROJECTION_INDICES, constants as C, wrap_for_training

B = 4                 # envs per batch in every rollout
T = 100               # control steps of every rollout of the default env (2 s at 50 Hz)
T_OBSTACLE = 30       # control steps of the obstacle env's rollouts
COMMAND = (1.0, 0.0, 0.0)


def _make_rollout(env, auto_reset: bool = False):
  """Compiled `reset(seed) -> states [B]` and `rollout(states, actions [T, B, 12], base_vx [B]) -> (final, per step
  (obs, reward, done, info, metrics, joint trace))`. base_vx: where finite, the base's x velocity is set to it before
  every step (a robot driven forward). auto_reset: step through `wrap_for_training` (no joint trace then)."""
  wrapped = wrap_for_training(env)
  vreset = jax.jit(wrapped.reset if auto_reset else jax.vmap(env.reset))

  def vstep(s, a):
    if auto_reset:
      return wrapped.step(s, a), jnp.zeros((B, 4, 12))
    return jax.vmap(env.step_with_trace)(s, a)

  def reset(seed: int):
    return vreset(jax.random.split(jax.random.PRNGKey(seed), B))

  @jax.jit
  def rollout(states, actions, base_vx):
    def f(s, a):
      d = s.pipeline_state
      qvel = jnp.where(jnp.isfinite(base_vx)[:, None], d.qvel.at[:, 0].set(base_vx), d.qvel)
      s = s.replace(pipeline_state=d.replace(qvel=qvel))
      s, trace = vstep(s, a)
      return s, (s.obs, s.reward, s.done, s.info, s.metrics, trace)
    return jax.lax.scan(f, states, actions)

  return env, reset, rollout


def _same_start(states):
  """Every env of the batch starts as env 0 does (same pose, same domain parameters)."""
  return jax.tree.map(lambda x: jnp.broadcast_to(x[0], x.shape), states)


NO_DRIVE = jnp.full((B,), jnp.nan)


@pytest.fixture(scope="module")
def default_env():
  """Default config (DR, noise, 15 ms lag on) with a 2 s episode, so a 2 s stand ends in a time-out."""
  return _make_rollout(envs.make("solo12_locomotion", episode_length=T, fixed_command=COMMAND))


@pytest.fixture(scope="module")
def nolag_env():
  """The same without actuator lag."""
  return _make_rollout(envs.make("solo12_locomotion", episode_length=T, fixed_command=COMMAND, lag_steps=0))


@pytest.fixture(scope="module")
def obstacle_env():
  """The 0.6 m box 0.5 m ahead, stepped through the auto-reset training wrapper (which these tests also cover)."""
  return _make_rollout(envs.make("solo12_obstacle", obstacle_height=0.6, obstacle_distance=0.5,
                                 fixed_command=COMMAND), auto_reset=True)


@pytest.fixture(scope="module")
def stand(default_env):
  _, reset, rollout = default_env
  states = reset(0)
  final, out = rollout(states, jnp.zeros((T, B, 12)), NO_DRIVE)
  return states, final, out


# --- interface -------------------------------------------------------------------------------------------------------
def test_contract_layout():
  assert sorted(OBS_SLICES) == sorted(["lin_vel", "ang_vel", "gravity", "joint_pos", "joint_vel", "last_action",
                                       "command"])
  covered = np.concatenate([np.arange(48)[s] for s in OBS_SLICES.values()])
  np.testing.assert_array_equal(np.sort(covered), np.arange(48))
  assert PROJECTION_INDICES == (0, 1, 5)
  with pytest.raises(UserError, match="unknown env"):
    envs.make("solo13")
  with pytest.raises(UserError, match="no_such_field"):
    envs.make("solo12_locomotion", no_such_field=1)


def test_single_env_shapes_under_jit(default_env):
  """Shapes and dtypes of one (unbatched) env, traced as jit would (no compile)."""
  env = default_env[0]
  assert env.observation_size == 48 and env.action_size == 12
  state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  nxt = jax.eval_shape(env.step, state, jax.ShapeDtypeStruct((12,), jnp.float32))
  for s in (state, nxt):
    assert s.obs.shape == (48,) and s.obs.dtype == jnp.float32
    assert s.reward.shape == () and s.done.shape == ()
    expect = {"truncation": ((), jnp.float32), "steps": ((), jnp.int32), "command": ((3,), jnp.float32),
              "projection": ((3,), jnp.float32), "phi": ((7,), jnp.float32), "base_height": ((), jnp.float32),
              "qpos": ((19,), jnp.float32), "qvel": ((18,), jnp.float32), "obstacle_success": ((), jnp.float32)}
    for k, (shape, dtype) in expect.items():
      assert s.info[k].shape == shape and s.info[k].dtype == dtype, k
  assert set(nxt.metrics) == {f.name for f in dataclasses.fields(envs.solo12.RewardConfig)} - {
      "tracking_sigma", "base_height_target"}
  # the switchable variants trace to the same interface: pushes on, no lag, no DR, no noise, sampled commands
  variant = envs.make("solo12_locomotion", pushes=True, lag_steps=0, randomize=False, obs_noise=0.0)
  s0 = jax.eval_shape(variant.reset, jax.random.PRNGKey(0))
  s1 = jax.eval_shape(variant.step, s0, jax.ShapeDtypeStruct((12,), jnp.float32))
  assert s1.obs.shape == (48,) and set(s1.info) == set(nxt.info)
  with pytest.raises(UserError, match="lag_steps"):
    envs.make("solo12_locomotion", lag_steps=-1)


def test_batched_rollout_shapes(stand):
  _, final, (obs, reward, done, info, metrics, trace) = stand
  chex.assert_shape(obs, (T, B, 48))
  chex.assert_type(obs, jnp.float32)
  chex.assert_shape([reward, done, info["truncation"], info["base_height"]], (T, B))
  chex.assert_shape(info["phi"], (T, B, 7))
  chex.assert_shape(info["qpos"], (T, B, 19))
  chex.assert_shape(trace, (T, B, 4, 12))
  chex.assert_tree_all_finite((obs, reward))
  # the reward is the sum of its (scaled) terms, each reported in metrics
  np.testing.assert_allclose(sum(metrics.values()), reward, rtol=1e-5, atol=1e-5)
  # projection = the noise-free observed (vx, vy, wz); the observation carries noise around it
  noisy = obs[..., list(PROJECTION_INDICES)]
  assert float(jnp.max(jnp.abs(noisy - info["projection"]))) <= 0.2 + 1e-5
  np.testing.assert_allclose(obs[..., OBS_SLICES["command"]], np.broadcast_to([1.0, 0.0, 0.0], (T, B, 3)))


# --- standing and episode ends ---------------------------------------------------------------------------------------
def test_stands_two_seconds_then_times_out(stand):
  """Zero action for 2 s (DR, noise, lag on): no termination; the last step is a time-out, marked as truncation."""
  _, _, (_, _, done, info, metrics, _) = stand
  assert float(done[:-1].max()) == 0.0, "fell while standing"
  np.testing.assert_array_equal(done[-1], 1.0)
  np.testing.assert_array_equal(info["truncation"][-1], 1.0)
  np.testing.assert_array_equal(metrics["termination"], 0.0)
  np.testing.assert_array_equal(info["steps"][-1], T)
  assert float(info["base_height"].min()) > 0.18


def test_fall_terminates_without_truncation(default_env):
  """An upside-down start terminates on the first step, and a termination is not a time-out."""
  env, reset, rollout = default_env
  states = reset(1)
  data = states.pipeline_state
  flipped = jnp.array([0.0, 1.0, 0.0, 0.0])  # 180 degrees about x
  qpos = data.qpos.at[:2, 3:7].set(flipped).at[:2, 2].set(0.05)
  states = states.replace(pipeline_state=data.replace(qpos=qpos))
  _, (_, _, done, info, metrics, _) = rollout(states, jnp.zeros((T, B, 12)), NO_DRIVE)
  np.testing.assert_array_equal(done[0], [1.0, 1.0, 0.0, 0.0])
  np.testing.assert_array_equal(info["truncation"][0], 0.0)
  assert float(metrics["termination"][0, 0]) == env.config.reward.termination


# --- domain randomisation, lag, determinism --------------------------------------------------------------------------
def test_randomisation_differs_across_batch(stand):
  states, _, _ = stand
  friction, mass = np.asarray(states.info["friction"]), np.asarray(states.info["added_mass"])
  assert len(set(friction.round(6))) == B and len(set(mass.round(6))) == B
  assert ((0.5 <= friction) & (friction <= 1.5)).all() and ((-0.5 <= mass) & (mass <= 0.5)).all()


def test_friction_and_mass_change_the_dynamics(default_env):
  """Same start, same actions: only the per-env friction / added mass differ, and so do the trajectories."""
  _, reset, rollout = default_env
  states = _same_start(reset(2))
  info = dict(states.info)
  info["friction"] = jnp.array([0.5, 1.5, 1.0, 1.0])
  info["added_mass"] = jnp.array([0.0, 0.0, -0.5, 0.5])
  states = states.replace(info=info)
  actions = jax.random.uniform(jax.random.PRNGKey(3), (T, 1, 12), minval=-1, maxval=1).repeat(B, axis=1)
  _, (_, _, _, out, _, _) = rollout(states, actions, NO_DRIVE)
  qpos = np.asarray(out["qpos"])  # [T, B, 19]
  friction_effect = np.abs(qpos[:, 0] - qpos[:, 1]).max()
  mass_effect = np.abs(qpos[:, 2] - qpos[:, 3]).max()
  assert friction_effect > 1e-3, friction_effect
  assert mass_effect > 1e-3, mass_effect
  # heavier trunk sits lower on the same PD springs
  assert out["base_height"][-1, 3] < out["base_height"][-1, 2]


def test_fixed_seed_reproduces_trajectory(default_env, stand):
  _, reset, rollout = default_env
  _, _, (obs0, *_rest) = stand
  actions = jnp.zeros((T, B, 12))
  _, (obs1, *_) = rollout(reset(0), actions, NO_DRIVE)
  np.testing.assert_array_equal(np.asarray(obs0), np.asarray(obs1))
  _, (obs2, *_) = rollout(reset(5), actions, NO_DRIVE)
  assert np.abs(np.asarray(obs2) - np.asarray(obs0)).max() > 1e-3


def _knee_step_response(env, reset, rollout):
  """Physics-step trace of the FL knee: (step action − zero action) after a settled stand, f32[(T - 20) * 4]."""
  settle = 20
  states = _same_start(reset(4))
  actions = np.zeros((T, B, 12), np.float32)
  knee = C.JOINTS.index("FL_KFE")
  actions[settle:, 1, knee] = 1.0  # env 1: target +0.25 rad from control step `settle` on; env 0: zero action
  _, (_, _, _, _, _, trace) = rollout(states, jnp.asarray(actions), NO_DRIVE)
  trace = np.asarray(trace)[settle:, :, :, knee]  # [T', B, 4]
  return (trace[:, 1] - trace[:, 0]).reshape(-1)  # physics steps after the action is issued


def test_lag_delays_step_response_by_15ms(default_env, nolag_env):
  lagged = _knee_step_response(*default_env)
  direct = _knee_step_response(*nolag_env)
  assert direct[0] > 1e-6, "without lag the target acts in the first physics step"
  np.testing.assert_array_equal(lagged[:3], 0.0)  # 3 physics steps = 15 ms: the PD still sees the old target
  assert lagged[3] > 1e-6
  # the lagged response is the direct one shifted by 3 physics steps (from rest, so nearly exactly)
  np.testing.assert_allclose(lagged[3:23], direct[:20], rtol=0.05, atol=2e-4)


# --- obstacle --------------------------------------------------------------------------------------------------------
def test_box_stops_a_robot_driven_into_it(default_env, obstacle_env):
  """Driven forward at 1.5 m/s, the base passes x = 0.8 on flat ground but never the 0.6 m box's near face (0.5 m)."""
  drive = jnp.full((B,), 1.5)
  _, flat_reset, flat_rollout = default_env
  _, (_, _, _, flat, _, _) = flat_rollout(flat_reset(6), jnp.zeros((T, B, 12)), drive)
  assert float(flat["qpos"][: T_OBSTACLE, :, 0].max()) > 0.8
  np.testing.assert_array_equal(flat["obstacle_success"], 0.0)  # no box, no success

  _, reset, rollout = obstacle_env
  _, (_, _, _, info, _, _) = rollout(reset(6), jnp.zeros((T_OBSTACLE, B, 12)), drive)
  assert float(info["qpos"][..., 0].max()) < 0.5
  np.testing.assert_array_equal(info["obstacle_success"], 0.0)


def test_obstacle_success_flag(obstacle_env):
  """A robot already past the far edge (x > 0.7 m) and standing counts as a success, and it sticks."""
  _, reset, rollout = obstacle_env
  states = reset(7)
  data = states.pipeline_state
  states = states.replace(pipeline_state=data.replace(qpos=data.qpos.at[:, 0].set(1.0)))
  _, (_, _, done, info, _, _) = rollout(states, jnp.zeros((T_OBSTACLE, B, 12)), NO_DRIVE)
  assert float(done.max()) == 0.0
  np.testing.assert_array_equal(info["obstacle_success"], 1.0)


def test_training_wrapper_restarts_a_fallen_env(obstacle_env):
  """wrap_for_training: a fall ends the episode (done, no truncation) and the env restarts from its first state."""
  env, reset, rollout = obstacle_env
  states = reset(8)
  first_qpos = states.info["first_state"].pipeline_state.qpos
  data = states.pipeline_state
  qpos = data.qpos.at[:2, 3:7].set(jnp.array([0.0, 1.0, 0.0, 0.0])).at[:2, 2].set(0.05)  # envs 0, 1 upside down
  states = states.replace(pipeline_state=data.replace(qpos=qpos))
  _, (obs, _, done, info, _, _) = rollout(states, jnp.zeros((T_OBSTACLE, B, 12)), NO_DRIVE)
  np.testing.assert_array_equal(done[0], [1.0, 1.0, 0.0, 0.0])
  np.testing.assert_array_equal(info["truncation"][0], 0.0)
  np.testing.assert_array_equal(info["qpos"][0, :2], first_qpos[:2])  # restored: standing again
  np.testing.assert_array_equal(info["steps"][0], 1)
  np.testing.assert_array_equal(info["steps"][1], [1, 1, 2, 2])  # the restarted episodes count from 1 again
  assert float(done[1:].max()) == 0.0
  np.testing.assert_array_equal(info["episode_done"][0], done[0])


# --- rendering -------------------------------------------------------------------------------------------------------
@pytest.mark.render  # skipped without an OpenGL backend (tests/conftest.py says what to install)
def test_render_frames_shape(stand):
  from envs.solo12 import render_frames
  qpos = np.asarray(stand[2][3]["qpos"][:2, 0])
  frames = render_frames(qpos, height=48, width=64, obstacle_height=0.6)
  assert frames.shape == (2, 48, 64, 3) and frames.dtype == np.uint8
  assert frames.std() > 0  # not a blank image


def test_software_rendering_switches_to_the_fast_settings_on_a_copy(monkeypatch):
  from envs import rendering
  monkeypatch.setenv("MUJOCO_GL", "osmesa")
  monkeypatch.delenv("DOI_RENDER_QUALITY", raising=False)
  assert rendering.software_rendering()
  monkeypatch.setenv("DOI_RENDER_QUALITY", "full")
  assert not rendering.software_rendering()
  monkeypatch.setenv("MUJOCO_GL", "egl")
  monkeypatch.delenv("DOI_RENDER_QUALITY")
  assert not rendering.software_rendering()
  from envs.solo12 import build_mj_model
  m = build_mj_model()
  before = (m.vis.quality.offsamples, m.vis.quality.shadowsize, m.mat_reflectance.copy())
  f = rendering.fast_settings(m)
  assert f.vis.quality.offsamples == 0 and f.vis.quality.shadowsize <= 1024 and not f.mat_reflectance.any()
  assert (m.vis.quality.offsamples, m.vis.quality.shadowsize) == before[:2]
  np.testing.assert_array_equal(m.mat_reflectance, before[2])  # the caller's model is not touched


@pytest.mark.render  # skipped without an OpenGL backend (tests/conftest.py says what to install)
def test_fast_and_full_frames_both_draw_the_robot():
  from envs import rendering
  from envs.solo12 import build_mj_model
  m = build_mj_model()
  q = np.tile(m.qpos0, (1, 1))
  full, fast = (rendering.model_frames(m, q, 48, 64, fast=v) for v in (False, True))
  assert full.shape == fast.shape == (1, 48, 64, 3) and full.std() > 0 and fast.std() > 0
  assert np.abs(full.astype(int) - fast.astype(int)).mean() < 20  # the same scene, drawn more cheaply
  assert not np.array_equal(full, fast)
