"""Hyper-parameters of the DOMINO-style diverse PPO trainer and of the data collection.

Sources: the DOI paper's Supplementary C (how its offline data were collected) and the authors'
lab configuration for Solo12. `default` is sized for `make collect` on a 2-core CPU (every stage runs, in
minutes); `paper` is the paper's scale for one GPU.
"""

from __future__ import annotations

import dataclasses
from typing import Tuple


@dataclasses.dataclass(frozen=True)
class DominoConfig:
  """Diverse on-policy trainer: PPO + successor-feature repulsion + Lagrange constraint."""

  num_envs: int = 4096
  """Parallel environments (sharded over the devices present; must divide evenly)."""
  unroll_length: int = 24
  """Environment steps per environment and training iteration."""
  num_iterations: int = 2000
  """Training iterations (one iteration = rollout + GAE + PPO epochs + Lagrange + SF update)."""
  num_skills: int = 5
  """K skills; skill 0 is the target skill (extrinsic reward only). Env i has skill i mod K."""
  num_epochs: int = 5
  """PPO epochs over each rollout."""
  num_minibatches: int = 4
  """Minibatches per epoch (num_envs * unroll_length must be divisible by it)."""
  learning_rate: float = 1e-3
  """Adam step size (initial value when adaptive)."""
  adaptive_lr: bool = True
  """Adapt the step size on the policy KL (rsl_rl schedule: ×/÷ 1.5 outside [kl/2, 2·kl])."""
  desired_kl: float = 0.01
  """Target KL between the rollout policy and the updated one (adaptive step size)."""
  lr_bounds: Tuple[float, float] = (1e-5, 1e-2)
  """Range the adaptive step size is kept in."""
  clip_eps: float = 0.2
  """PPO ratio clip."""
  value_clip: float = 0.2
  """Value clipping around the rollout values (0 = unclipped)."""
  entropy_coef: float = 0.01
  """Entropy bonus weight."""
  value_coef: float = 1.0
  """Value loss weight."""
  reward_scale: float = 0.02
  """Rewards are multiplied by this for the critic (legged_gym's ×dt convention: value targets of
  order 1 so that value clipping does not stall the critic); advantages are standardised."""
  max_grad_norm: float = 1.0
  """Global gradient-norm clip."""
  gamma: float = 0.99
  """Discount."""
  gae_lambda: float = 0.95
  """GAE λ."""
  hidden_sizes: Tuple[int, ...] = (512, 256, 128)
  """Hidden layers of actor and critic (separate networks)."""
  activation: str = "elu"
  """Hidden activation: elu | relu | tanh | swish."""
  action_dist: str = "tanh"
  """'tanh': tanh-squashed Gaussian; 'clip': Gaussian clipped to [-1, 1] in the env (rsl_rl)."""
  init_std: float = 1.0
  """Initial standard deviation of the (state-independent) Gaussian."""
  reset_per_iteration: bool = True
  """Draw one batch of reset states per iteration for the envs that end in it (cheaper than a
  reset per step; collection always resets per step)."""
  obs_clip: float = 5.0
  """Normalised observations are clipped to ±this."""
  sf_decay: float = 0.99
  """EMA decay of the per-skill mean features ψ̄_z."""
  phi_transform: str = "abs"
  """Map applied to the env features before averaging: 'abs' (|φ|) or 'identity'. The features are
  velocities whose time-average is ~0 for any bounded gait, so ψ̄ of raw φ barely separates skills;
  |φ| measures how much each body part moves (gait height/frequency, body sway)."""
  intrinsic_scale: float = 1.0
  """Scale of the intrinsic reward φ̂·(ψ̄_z − ψ̄_j*)/‖ψ̄_z − ψ̄_j*‖ (φ̂ standardised features)."""
  alpha: float = 0.9
  """Optimality ratio: constraint v̄_z ≥ α·v̄_0 for z ≥ 1."""
  value_decay: float = 0.9
  """EMA decay of the per-skill extrinsic returns v̄_z."""
  lagrange_lr: float = 1e-2
  """Adam step size of the Lagrange logits λ_z."""
  lagrange_init: float = 0.0
  """Initial λ_z (σ(0) = 0.5: equal extrinsic and intrinsic weight)."""
  lagrange_clip: float = 5.0
  """λ_z is clipped to ±this (σ stays in [0.007, 0.993])."""
  checkpoint_iters: Tuple[int, ...] = (0, 50, 100, 500, 1500, 2000)
  """Iterations whose policies are saved for the dataset mixture (0 = before any update)."""
  resume_every: int = 100
  """Iterations between full-state checkpoints for resuming (only the latest is kept)."""
  log_every: int = 10
  """Iterations per jitted lax.scan between host-side logging."""
  seed: int = 0
  """Training seed."""


@dataclasses.dataclass(frozen=True)
class CollectConfig:
  """`doi collect`: train DOMINO, then write offline.hdf5 (checkpoint mixture) and expert.hdf5."""

  env: str = "solo12_locomotion"
  """Environment name for `envs.make` (the command is fixed, DR on)."""
  command: Tuple[float, float, float] = (1.0, 0.0, 0.0)
  """Fixed command (vx, vy, ωz) for training and collection."""
  episode_length: int = 250
  """Steps per episode (a time-out ends it)."""
  domino: DominoConfig = DominoConfig()
  """Trainer hyper-parameters. With `domino_checkpoints`, only checkpoint_iters is used, and the policy fields
  (hidden_sizes, activation, action_dist, num_skills, obs_clip) are taken from the folder where it records them."""
  domino_checkpoints: str = ""
  """Draw the episodes from a finished DOMINO training folder instead of training one: the path of the `training/`
  folder of an earlier `doi collect` (policies/<iteration>/, done.json), e.g. to re-collect a dataset of another
  size or seed in seconds, or the name of a set under doi_jax/checkpoints/ where the package has one (a wrong name
  lists those present). '' trains DOMINO here."""
  offline_episodes: int = 4000
  """Rows of offline.hdf5 = offline_episodes × episode_length (1/160 of them expert rows)."""
  expert_episodes: int = 4000
  """Rows of expert.hdf5 = expert_episodes × episode_length."""
  expert_fraction: float = 1.0 / 160.0
  """Share of offline rows that come from the expert (paper: 1/160)."""
  expert_skill: int = 0
  """Skill of the last checkpoint whose deterministic policy is the expert: 0 is DOMINO's target skill (task reward
  alone, the paper's expert); another skill where the target skill has not learnt the task in the run at hand."""
  mixture: Tuple[float, ...] = (1 / 2, 1 / 4, 1 / 8, 1 / 16, 1 / 32, 1 / 32)
  """Share of the non-expert offline rows from each checkpoint, in checkpoint order."""
  collect_envs: int = 1024
  """Episode windows rolled out in parallel per chunk (one lax.scan + one host transfer each)."""
  seed: int = 0
  """Collection seed (rollout keys are derived from it and the chunk index)."""


def _default() -> CollectConfig:
  # Draws from the shipped set solo12_cpu: DOMINO by the paper's recipe at 2048 envs × 160 iterations, trained on
  # 2 CPU cores in 31 min (doi_jax/checkpoints/solo12_cpu/MANIFEST.json has the command). Its target skill 0
  # still stands at iteration 160 while skills 1 and 3 walk (tracking error 0.15 / 0.11), so skill 3 is the expert.
  # 1280 offline episodes (320k rows, 8 of them expert episodes) are collected in ≈ 80 s on 2 cores.
  # `--domino-checkpoints ''` retrains the set from scratch with the same fields.
  return CollectConfig(
      domino=DominoConfig(
          num_envs=2048, num_iterations=160, checkpoint_iters=(0, 16, 40, 80, 140, 160), resume_every=20,
          log_every=5),
      domino_checkpoints="solo12_cpu", expert_skill=3, offline_episodes=1280, expert_episodes=40, collect_envs=40)


def _paper() -> CollectConfig:
  return CollectConfig(
      domino=DominoConfig(), offline_episodes=4000, expert_episodes=4000, collect_envs=1000)


def _smoke() -> CollectConfig:
  # Tests: tiny everything.
  return CollectConfig(
      domino=DominoConfig(
          num_envs=10, unroll_length=8, num_iterations=5, hidden_sizes=(16,), num_epochs=2,
          num_minibatches=2, checkpoint_iters=(0, 1, 2, 3, 4, 5), resume_every=2, log_every=2),
      episode_length=20, offline_episodes=32, expert_episodes=4, collect_envs=8)


NAMED = {"default": _default(), "paper": _paper(), "smoke": _smoke()}
