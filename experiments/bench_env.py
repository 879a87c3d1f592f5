"""Env steps/s of solo12_locomotion next to the bare physics (4 x mjx.step) of the same model, in one run.

  python experiments/bench_env.py                                  # GPU: 1024 / 4096 / 8192 envs
  JAX_PLATFORMS=cpu python experiments/bench_env.py --num-envs 64 256 --steps 20   # small CPU run

Both loops are one jitted `lax.scan` of vmapped steps with random actions (uniform in [-1, 1]); the first call
(compile + warm-up) is excluded; timings end at `block_until_ready`. The overhead ratio is bare rate / env rate
(1.0 = the env costs nothing beyond its physics).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
from mujoco import mjx

from doi_jax.fileio import write_json


def _time(fn, *args, repeats: int) -> float:
  jax.block_until_ready(fn(*args))  # compile + warm-up
  best = float("inf")
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    best = min(best, time.perf_counter() - t0)
  return best


def bench(env_name: str, num_envs: int, steps: int, repeats: int, overrides: dict) -> dict:
  import envs
  from envs.solo12 import constants as C

  env = envs.make(env_name, **overrides)

  @jax.jit
  def env_rollout(state, key):
    def f(carry, k):
      s = carry
      a = jax.random.uniform(k, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
      return jax.vmap(env.step)(s, a), None
    state, _ = jax.lax.scan(f, state, jax.random.split(key, steps))
    return state.obs

  model = env.mjx_model
  default = jnp.asarray(C.DEFAULT_POSE)

  @jax.jit
  def bare_rollout(data, key):
    def f(d, k):
      ctrl = default + C.ACTION_SCALE * jax.random.uniform(k, (num_envs, 12), minval=-1.0, maxval=1.0)
      d = d.replace(ctrl=ctrl)
      for _ in range(C.N_SUBSTEPS):
        d = jax.vmap(mjx.step, in_axes=(None, 0))(model, d)
      return d, None
    data, _ = jax.lax.scan(f, data, jax.random.split(key, steps))
    return data.qpos

  keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
  state = jax.jit(jax.vmap(env.reset))(keys)
  data = state.pipeline_state
  t_env = _time(env_rollout, state, jax.random.PRNGKey(1), repeats=repeats)
  t_bare = _time(bare_rollout, data, jax.random.PRNGKey(1), repeats=repeats)
  env_sps = num_envs * steps / t_env
  bare_sps = num_envs * steps / t_bare
  return {"env": env_name, "num_envs": num_envs, "steps": steps, "env_steps_per_s": env_sps,
          "bare_4x_mjx_step_per_s": bare_sps, "overhead_ratio": bare_sps / env_sps,
          "device": str(jax.devices()[0])}


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--env", default="solo12_locomotion", help="registered env name")
  p.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 8192], help="parallel env counts")
  p.add_argument("--steps", type=int, default=200, help="control steps per timed rollout")
  p.add_argument("--repeats", type=int, default=3, help="timed repeats (best is reported)")
  p.add_argument("--no-lag", action="store_true", help="lag_steps=0")
  p.add_argument("--no-randomize", action="store_true", help="randomize=False")
  p.add_argument("--json", default=None, help="also write the results to this JSON file")
  args = p.parse_args(argv)
  overrides = {}
  if args.no_lag:
    overrides["lag_steps"] = 0
  if args.no_randomize:
    overrides["randomize"] = False
  results = []
  print(f"device: {jax.devices()[0]}  env: {args.env}  steps: {args.steps}  overrides: {overrides}")
  print(f"{'envs':>6} {'env steps/s':>14} {'bare 4x mjx.step/s':>20} {'overhead':>9}")
  for n in args.num_envs:
    r = bench(args.env, n, args.steps, args.repeats, overrides)
    results.append(r)
    print(f"{n:>6} {r['env_steps_per_s']:>14,.0f} {r['bare_4x_mjx_step_per_s']:>20,.0f} {r['overhead_ratio']:>9.2f}",
          flush=True)
  if args.json:
    write_json(args.json, results)  # atomic
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
