"""Hyper-parameters of off-DADS (online skill discovery with skill dynamics) and of planning over its skills.

Sources: Sharma et al., "Dynamics-Aware Unsupervised Discovery of Skills" (DADS, ICLR 2020) and "Emergent
Real-World Robotic Skills via Unsupervised Off-Policy Reinforcement Learning" (off-DADS, RSS 2020), and the
authors' public Ant x-y configuration (replay buffer, 4-component skill dynamics with fixed variance, SAC with a fixed
entropy weight 0.1, importance-sampling clip 10, 100 prior samples for the reward, MPC with horizon 1, 50 candidates,
10 MPPI refinements; it holds each skill for 10 steps, our default 5). `default` is point2d on a 2-core CPU (a few minutes); `ant` is the papers' Ant x-y
set-up for one GPU; `smoke` is for tests.
"""

from __future__ import annotations

import dataclasses
from typing import Tuple


@dataclasses.dataclass(frozen=True)
class DadsConfig:
  """Off-DADS: SAC on the intrinsic reward of a learnt skill dynamics q(Δs | s, z), both trained off-policy."""

  env: str = "point2d"
  """Environment name of the registry (`envs.make`): point2d, ant, halfcheetah, walker2d, solo12_locomotion, or one
  you registered."""
  episode_length: int = 100
  """Steps per episode (passed to the env as `episode_length`)."""
  env_kwargs: str = ""
  """Other env config fields, as a JSON object, e.g. '{"terminate_when_unhealthy": false}'."""
  skill_dim: int = 2
  """Size of the continuous skill z, drawn uniformly from [-1, 1]^skill_dim at every episode start."""
  skill_space: Tuple[int, ...] = (0, 1)
  """Indices of the generalised coordinates (`info["qpos"]`) that the skill dynamics sees and predicts: DADS's
  "x-y prior" is (0, 1) for the ant and the point. Skills differ in how they move these coordinates."""
  num_envs: int = 16
  """Environments stepped in parallel."""
  steps_per_iteration: int = 32
  """Env steps per environment and iteration (collected with the current policy, then trained on)."""
  num_iterations: int = 250
  """Training iterations (collection + skill-dynamics steps + SAC steps)."""
  warmup_iterations: int = 4
  """Iterations that only collect (DADS's initial collection) before any update."""
  buffer_size: int = 100_000
  """Replay buffer capacity (transitions; the oldest are dropped)."""
  hidden_sizes: Tuple[int, ...] = (128, 128)
  """Hidden layers of the SAC actor and critics."""
  # skill dynamics
  dynamics_hidden: Tuple[int, ...] = (128, 128)
  """Hidden layers of the skill dynamics."""
  num_components: int = 4
  """Mixture components of q(Δs | s, z) (each a Gaussian with unit variance on the normalised Δs)."""
  dynamics_lr: float = 3e-4
  """Adam step size of the skill dynamics."""
  dynamics_steps: int = 8
  """Skill-dynamics gradient steps per iteration."""
  dynamics_batch: int = 256
  """Transitions per skill-dynamics step."""
  is_clip: float = 10.0
  """Importance weights π(a|s,z)/β(a|s,z) of the replayed transitions are clipped to [1/is_clip, is_clip] and
  normalised to mean 1 over the batch (off-DADS); 1 trains the dynamics on the replay without correction."""
  prior_samples: int = 100
  """L: skills drawn from the prior for the reward's denominator (DADS eq. 6)."""
  # SAC
  sac_steps: int = 32
  """SAC gradient steps per iteration (critic, actor, target)."""
  sac_batch: int = 256
  """Transitions per SAC step (their intrinsic rewards are recomputed with the current skill dynamics)."""
  learning_rate: float = 3e-4
  """Adam step size of the actor and critics."""
  gamma: float = 0.99
  """Discount."""
  tau: float = 0.005
  """Polyak rate of the target critics."""
  alpha: float = 0.1
  """Entropy weight (fixed, as DADS; see --auto-alpha)."""
  auto_alpha: bool = False
  """Tune the entropy weight to the target entropy −action_size instead (SAC v2)."""
  reward_scale: float = 1.0
  """The intrinsic reward is multiplied by this for SAC."""
  # host loop
  log_every: int = 10
  """Iterations between records of metrics.jsonl (one jitted lax.scan runs gcd(log_every, checkpoint_every,
  num_iterations) iterations)."""
  checkpoint_every: int = 50
  """Iterations between checkpoints (the whole state, replay buffer included; only the latest is kept)."""
  seed: int = 0
  """Training seed."""


@dataclasses.dataclass(frozen=True)
class PlanConfig:
  """Model-predictive control over skills (DADS's latent-space planning): at every replanning, MPPI over sequences
  of `horizon` skills, each held for `primitive_steps` env steps and predicted with the skill dynamics; the first
  skill of the plan runs, then it plans again."""

  horizon: int = 1
  """Skills per planned sequence."""
  primitive_steps: int = 5
  """Env steps each skill is held for (in the plan and in the env). The authors' Ant set-up holds each for 10; on
  point2d, whose skills move 1 m in 10 steps, 10 overshoots the goals (final distance 0.57 against 0.29 m)."""
  candidates: int = 50
  """Skill sequences sampled per refinement."""
  refine_steps: int = 10
  """MPPI refinements per replanning."""
  mppi_gamma: float = 10.0
  """Sharpness of the MPPI weights exp(γ · (return − max return))."""
  init_std: float = 1.0
  """Standard deviation of the candidates around the plan's mean (skills are clipped to [-1, 1])."""
  smoothing: float = 0.9
  """Weight of the refined mean against the previous one (DADS's β)."""
  goals: int = 16
  """Goals (episodes) when --goal gives none: evenly spaced on a circle of radius --goal-distance around the origin
  (a 1-D skill space: alternately at +goal_distance and -goal_distance)."""
  goal_distance: float = 3.0
  """Distance of those goals from the start (skill-space units, m for x-y)."""
  success_radius: float = 0.5
  """An episode succeeds when it ends within this distance of its goal."""
  seed: int = 0
  """Planning seed."""


def _default() -> DadsConfig:
  return DadsConfig()


def _ant() -> DadsConfig:
  # The papers' Ant x-y set-up: 200-step episodes, 512-unit networks, 2-D skills on the x-y coordinates, a
  # replay buffer; 128 envs on a GPU instead of one robot, with the update-to-data ratio of the authors' config
  # (64 SAC and 8 dynamics steps per 500 env steps ≈ 0.13: here 4096 steps per iteration, 512 SAC steps).
  # The ant does not end its episodes when it flips or jumps (terminate_when_unhealthy off): the intrinsic reward is
  # often negative early on, and an episode that can end would reward ending it.
  return DadsConfig(env="ant", episode_length=200, env_kwargs='{"terminate_when_unhealthy": false}', num_envs=128, steps_per_iteration=32, num_iterations=2000,
                    warmup_iterations=2, buffer_size=500_000, hidden_sizes=(512, 512), dynamics_hidden=(512, 512),
                    dynamics_steps=64, sac_steps=512, log_every=10, checkpoint_every=100)


def _smoke() -> DadsConfig:
  return DadsConfig(episode_length=20, num_envs=4, steps_per_iteration=5, num_iterations=6, warmup_iterations=1,
                    buffer_size=1000, hidden_sizes=(16,), dynamics_hidden=(16,), dynamics_steps=2, dynamics_batch=16,
                    prior_samples=8, sac_steps=2, sac_batch=16, log_every=2, checkpoint_every=2)


NAMED = {"default": _default(), "ant": _ant(), "smoke": _smoke()}
