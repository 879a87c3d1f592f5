"""Is solo12_locomotion learnable? Brax PPO on the fixed command (1, 0, 0) with domain randomisation on.

  # GPU (the lead): about 50M env steps
  python experiments/ppo_learnability.py --num-timesteps 50000000 --num-envs 4096
  # tiny CPU smoke run (a few seconds of training after compilation)
  JAX_PLATFORMS=cpu python experiments/ppo_learnability.py --smoke

Prints the training wall time and, for a deterministic policy (tanh of the mean) over one evaluation episode of
`--eval-envs` envs, the mean |vx - 1| over the steps before each env's episode ends (vx = noise-free base-frame forward
velocity, info["projection"][0]), the fraction of envs that fell, and the mean episode return.
"""

from __future__ import annotations

import argparse
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np


from doi_jax import brax_compat  # noqa: E402
from doi_jax.fileio import write_json  # noqa: E402

brax_compat.install()  # before brax.training is imported

from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import train as ppo  # noqa: E402

import envs  # noqa: E402
from envs.solo12 import wrap_for_training  # noqa: E402

COMMAND = (1.0, 0.0, 0.0)


def evaluate(env, policy, num_envs: int, seed: int) -> dict:
  """One deterministic-policy episode per env (no auto-reset): tracking error while alive, falls, return."""

  @jax.jit
  def run(keys):
    states = jax.vmap(env.reset)(keys)

    def f(carry, _):
      s, alive = carry
      action, _ = policy(s.obs, jax.random.PRNGKey(0))
      s = jax.vmap(env.step)(s, action)
      err = jnp.abs(s.info["projection"][:, 0] - COMMAND[0])
      out = (err * alive, alive, s.reward * alive, (s.done * (1.0 - s.info["truncation"])) * alive)
      return (s, alive * (1.0 - s.done)), out

    _, (err, alive, reward, fell) = jax.lax.scan(f, (states, jnp.ones(num_envs)), None,
                                                 length=env.config.episode_length)
    return err.sum() / alive.sum(), fell.sum(0).mean(), reward.sum(0).mean(), alive.sum(0).mean()

  err, fell, ret, length = run(jax.random.split(jax.random.PRNGKey(seed), num_envs))
  return {"mean_abs_vx_error": float(err), "fall_fraction": float(fell), "mean_return": float(ret),
          "mean_episode_length": float(length)}


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--num-timesteps", type=int, default=50_000_000, help="PPO environment steps")
  p.add_argument("--num-envs", type=int, default=4096, help="parallel training envs")
  p.add_argument("--batch-size", type=int, default=256, help="PPO minibatch size (in unrolls)")
  p.add_argument("--num-minibatches", type=int, default=32)
  p.add_argument("--unroll-length", type=int, default=20)
  p.add_argument("--num-updates-per-batch", type=int, default=4)
  p.add_argument("--learning-rate", type=float, default=3e-4)
  p.add_argument("--entropy-cost", type=float, default=1e-2)
  p.add_argument("--discounting", type=float, default=0.97)
  p.add_argument("--reward-scaling", type=float, default=0.1,
                 help="rewards are ~1-2 per step (not multiplied by dt); 0.1 keeps value targets O(1)")
  p.add_argument("--num-evals", type=int, default=10, help="brax's periodic evaluations (progress lines)")
  p.add_argument("--eval-envs", type=int, default=128, help="envs of the final deterministic evaluation")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--no-randomize", action="store_true", help="switch domain randomisation off")
  p.add_argument("--smoke", action="store_true", help="tiny sizes for a CPU check that everything runs")
  p.add_argument("--json", default=None, help="also write the result to this JSON file")
  args = p.parse_args(argv)
  if args.smoke:
    args.num_timesteps, args.num_envs, args.batch_size, args.num_minibatches = 2_000, 8, 8, 2
    args.unroll_length, args.num_updates_per_batch, args.num_evals, args.eval_envs = 5, 1, 1, 4

  env = envs.make("solo12_locomotion", fixed_command=COMMAND, randomize=not args.no_randomize)
  network_factory = functools.partial(ppo_networks.make_ppo_networks,
                                      policy_hidden_layer_sizes=(256, 128, 128),
                                      value_hidden_layer_sizes=(256, 256, 128))
  t_start = time.time()

  def progress(step, metrics):
    shown = {k: round(float(v), 3) for k, v in metrics.items()
             if k in ("eval/episode_reward", "eval/episode_tracking_lin_vel", "eval/avg_episode_length")}
    print(f"[{time.time() - t_start:7.1f}s] step {step:>11,} {shown}", flush=True)

  make_policy, params, _ = ppo.train(
      environment=env, num_timesteps=args.num_timesteps, episode_length=env.config.episode_length,
      wrap_env_fn=wrap_for_training, num_envs=args.num_envs, batch_size=args.batch_size,
      num_minibatches=args.num_minibatches, unroll_length=args.unroll_length,
      num_updates_per_batch=args.num_updates_per_batch, learning_rate=args.learning_rate,
      entropy_cost=args.entropy_cost, discounting=args.discounting, reward_scaling=args.reward_scaling,
      normalize_observations=True, clipping_epsilon=0.2, max_grad_norm=1.0, num_evals=args.num_evals,
      num_eval_envs=args.eval_envs, network_factory=network_factory, seed=args.seed, progress_fn=progress)
  train_time = time.time() - t_start
  result = evaluate(env, make_policy(params, deterministic=True), args.eval_envs, args.seed + 1)
  result.update(train_wall_time_s=train_time, num_timesteps=args.num_timesteps, num_envs=args.num_envs,
                device=str(jax.devices()[0]))
  print(f"training wall time {train_time:.1f} s ({args.num_timesteps:,} steps on {result['device']})")
  print(f"deterministic eval over {args.eval_envs} envs: mean |vx - 1| = {result['mean_abs_vx_error']:.3f} m/s, "
        f"falls {result['fall_fraction']:.2f}, return {result['mean_return']:.1f}, "
        f"length {result['mean_episode_length']:.0f}")
  if args.json:
    write_json(args.json, result)  # atomic
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
