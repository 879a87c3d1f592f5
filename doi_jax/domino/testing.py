"""A tiny stand-in for the Solo12 env with the same interface (for fast CPU tests).

`FakeLocomotion` keeps the contract of `envs.make("solo12_locomotion")`: 48-d observation,
12-d action, `reset(rng)` / `step(state, action)` for one env, `state.done` on termination or
time-out, and `info` with truncation, steps, command, projection, phi [7], base_height,
qpos [19], qvel [18]. Dynamics: a point whose velocity follows the mean of the first actions;
it "falls" (terminates) when its height leaves a band, so terminations happen.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.envs.base import State


class FakeLocomotion:
  observation_size = 48
  action_size = 12

  def __init__(self, episode_length: int = 250, fixed_command=(1.0, 0.0, 0.0), **_):
    self.episode_length = episode_length
    self.command = jnp.asarray(fixed_command if fixed_command is not None else (1.0, 0.0, 0.0), jnp.float32)

  def _obs(self, qpos, qvel, last_action):
    vel = qvel[:6]
    obs = jnp.concatenate([vel, jnp.array([0.0, 0.0, -1.0]), qpos[7:19], qvel[6:18], last_action, self.command])
    return obs

  def _info(self, qpos, qvel, steps, truncation, mass):
    return {"truncation": truncation, "steps": steps, "command": self.command,
            "projection": jnp.stack([qvel[0], qvel[1], qvel[5]]),
            "phi": jnp.concatenate([qvel[2:5], qvel[6:10]]), "base_height": qpos[2],
            "qpos": qpos, "qvel": qvel, "obstacle_success": jnp.zeros(()), "mass": mass}

  def reset(self, rng) -> State:
    k1, k2 = jax.random.split(rng)
    qpos = jnp.zeros(19).at[2].set(0.25).at[7:].set(0.1 * jax.random.normal(k1, (12,)))
    qvel = jnp.zeros(18)
    mass = jax.random.uniform(k2, (), minval=0.5, maxval=1.5)   # "domain randomisation"
    info = self._info(qpos, qvel, jnp.zeros((), jnp.int32), jnp.zeros(()), mass)
    return State(pipeline_state=None, obs=self._obs(qpos, qvel, jnp.zeros(12)), reward=jnp.zeros(()),
                 done=jnp.zeros(()), metrics={"tracking": jnp.zeros(())}, info=info)

  def step(self, state: State, action) -> State:
    qpos, qvel, mass = state.info["qpos"], state.info["qvel"], state.info["mass"]
    vx = 0.8 * qvel[0] + 0.2 * 2.0 * jnp.mean(action[:4]) / mass
    vz = 0.5 * qvel[2] + 0.5 * action[4]
    qvel = jnp.concatenate([jnp.stack([vx, 0.2 * action[5], vz, action[6], action[7], 0.1 * action[8]]),
                            action + 0.1 * action[::-1]])
    qpos = qpos.at[0].add(0.02 * vx).at[2].add(0.02 * vz).at[7:].set(0.9 * qpos[7:] + 0.1 * action)
    steps = state.info["steps"] + 1
    fell = jnp.abs(qpos[2] - 0.25) > 0.03
    timeout = (steps >= self.episode_length) & ~fell
    reward = jnp.exp(-((vx - self.command[0]) ** 2) / 0.25)
    done = (fell | timeout).astype(jnp.float32)
    info = self._info(qpos, qvel, steps, timeout.astype(jnp.float32), mass)
    return State(pipeline_state=None, obs=self._obs(qpos, qvel, action), reward=reward, done=done,
                 metrics={"tracking": reward}, info=info)
