"""Env steps/s of our DOMINO trainer vs Brax PPO on the same Solo12 env, in the same run.

Same env, number of envs, unroll length, epochs and minibatches; the ratio is ours / Brax's
steady-state training throughput (compile excluded on both sides: ours times a second jitted
call, Brax reports `training/sps` per epoch and we keep the last).

GPU (the lead):   python experiments/bench_domino.py --num-envs 4096 --iterations 20
CPU smoke:        python experiments/bench_domino.py --num-envs 8 --unroll 4 --iterations 2 --hidden 32

Prints one JSON line and writes it to --out (default bench_domino.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax

from doi_jax import brax_compat  # noqa: E402
from doi_jax.fileio import write_json  # noqa: E402

brax_compat.install()  # before brax.training is imported

import jax.numpy as jnp  # noqa: E402


def bench_ours(env, args) -> dict:
  from doi_jax.domino.config import DominoConfig
  from doi_jax.domino.trainer import Trainer
  cfg = DominoConfig(num_envs=args.num_envs, unroll_length=args.unroll, num_epochs=args.epochs,
                     num_minibatches=args.minibatches, hidden_sizes=tuple(args.hidden))
  tr = Trainer(env, cfg)
  state = tr.init_sharded(jax.random.PRNGKey(0))
  t = time.perf_counter()
  state, m = tr.run(state, args.iterations)
  jax.block_until_ready(m)
  compile_and_first = time.perf_counter() - t
  t = time.perf_counter()
  state, m = tr.run(state, args.iterations)
  jax.block_until_ready(m)
  dt = time.perf_counter() - t
  steps = args.iterations * args.num_envs * args.unroll
  return {"ours_sps": steps / dt, "ours_first_call_s": compile_and_first, "ours_steady_s": dt}


def bench_brax(env, args) -> dict:
  import functools
  from brax.training.agents.ppo import networks as ppo_networks
  from brax.training.agents.ppo import train as ppo
  sps = []
  steps_per_iter = args.num_envs * args.unroll
  t = time.perf_counter()
  ppo.train(
      environment=env, num_timesteps=3 * args.iterations * steps_per_iter, episode_length=250,
      num_envs=args.num_envs, unroll_length=args.unroll, batch_size=args.num_envs // args.minibatches,
      num_minibatches=args.minibatches, num_updates_per_batch=args.epochs, learning_rate=1e-3,
      entropy_cost=0.01, discounting=0.99, normalize_observations=True, num_evals=4, run_evals=False,
      network_factory=functools.partial(ppo_networks.make_ppo_networks,
                                        policy_hidden_layer_sizes=tuple(args.hidden),
                                        value_hidden_layer_sizes=tuple(args.hidden)),
      progress_fn=lambda step, metrics: sps.append(float(metrics.get("training/sps", float("nan")))),
      seed=0)
  return {"brax_sps": sps[-1] if sps else float("nan"), "brax_sps_all": sps,
          "brax_total_s": time.perf_counter() - t}


def main():
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--env", default="solo12_locomotion")
  p.add_argument("--num-envs", type=int, default=4096)
  p.add_argument("--unroll", type=int, default=24)
  p.add_argument("--iterations", type=int, default=20, help="iterations per timed call (ours) / per epoch (Brax)")
  p.add_argument("--epochs", type=int, default=5)
  p.add_argument("--minibatches", type=int, default=4)
  p.add_argument("--hidden", type=int, nargs="+", default=[512, 256, 128])
  p.add_argument("--skip-brax", action="store_true")
  p.add_argument("--out", default="bench_domino.json")
  args = p.parse_args()

  from doi_jax.domino.trainer import make_env
  env = make_env(args.env, (1.0, 0.0, 0.0), 250)
  rec = {"device": str(jax.devices()[0].device_kind), "num_devices": jax.device_count(),
         "jax": jax.__version__, **vars(args)}
  rec.update(bench_ours(env, args))
  if not args.skip_brax:
    rec.update(bench_brax(env, args))
    rec["ratio_ours_over_brax"] = rec["ours_sps"] / rec["brax_sps"]
  print(json.dumps(rec))
  write_json(args.out, rec)  # atomic


if __name__ == "__main__":
  main()
