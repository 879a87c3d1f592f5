"""Latency of one action from an exported policy: NumPy (`doi_jax.deploy`) against the trained JAX policy (jitted).

    python experiments/bench_deploy.py --policies FILE --run RUN [--name expert] [--calls 2000] [--repeats 5]

A robot asks for one action per control step (Solo12: every 20 ms) from one observation, so what matters is the
time of a single call, batch 1, on the robot's CPU. Both are timed in this run on the same observations, from the
dataset's own observation statistics: the NumPy policy as `deploy.load(FILE)[NAME](obs)`, and the JAX policy as
`doi_jax.load_run(RUN)`'s `expert_apply` / `policy_apply` under `jax.jit` (compiled before timing, result
blocked on); for a Solo12 file also the whole robot-side step, `deploy.JointTargetController` (sensor readings →
joint targets). Prints the median and 99th percentile per call over `repeats` rounds of `calls` calls, and the
ratio. The jitted JAX call's latency can differ between processes: run the script a few times.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
  sys.path.insert(0, str(ROOT))


def time_calls(fn, observations: np.ndarray) -> np.ndarray:
  """Seconds per call of fn(obs) for each observation, in order."""
  out = np.empty(len(observations))
  for i, o in enumerate(observations):
    t = time.perf_counter()
    fn(o)
    out[i] = time.perf_counter() - t
  return out


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--policies", required=True, help="a file written by `doi export`")
  p.add_argument("--run", required=True, help="the `doi train` run it was exported from")
  p.add_argument("--name", default="expert")
  p.add_argument("--calls", type=int, default=2000)
  p.add_argument("--repeats", type=int, default=5)
  p.add_argument("--out", help="write the figures here (JSON)")
  a = p.parse_args(argv)

  import jax
  import jax.numpy as jnp
  from doi_jax import deploy, load_run

  try:
    pols = deploy.load(a.policies)
    pol = pols[a.name]
  except (deploy.PolicyFileError, KeyError) as e:
    print(f"bench_deploy: error: {e.args[0] if isinstance(e, KeyError) else e}", file=sys.stderr)
    return 2
  from doi_jax.errors import UserError
  try:
    trained = load_run(a.run)
  except UserError as e:
    print(f"bench_deploy: error: {e}", file=sys.stderr)
    return 2
  info = pol.info
  if info.get("kind") == "expert":
    jax_fn = jax.jit(lambda o: trained.expert_apply(o))
  else:
    eps = [i for i, e in enumerate(trained.epsilons.tolist()) if info.get("epsilon") is not None
           and abs(e - info["epsilon"]) < 1e-9]
    if not eps:
      raise SystemExit(f"{a.name}: no sweep entry of ε {info.get('epsilon')} in {a.run}")
    e, z = eps[0], int(info["skill"])
    jax_fn = jax.jit(lambda o: trained.policy_apply(o, e, z))
  rng = np.random.default_rng(0)
  obs = (pol.obs_mean + pol.obs_std * rng.standard_normal((a.calls, pol.obs_dim))).astype(np.float32)
  np.testing.assert_allclose(pol(obs[:8]), np.asarray(jax_fn(jnp.asarray(obs[:8]))), atol=1e-4)

  def numpy_call(o):
    return pol(o)

  def jax_call(o):
    return np.asarray(jax_fn(o))  # to NumPy: the robot needs the action on the host

  jax_call(obs[0])  # compile for a single observation
  res = {"numpy": [], "jax_jit": []}
  ctrl = None
  if "default_pose" in (pols.meta.get("control") or {}) and (pols.meta.get("env_settings") or {}).get("fixed_command"):
    ctrl = deploy.JointTargetController(pols, a.name)  # the whole robot-side step: readings -> joint targets
    res["controller"] = []
    g = rng.standard_normal((a.calls, 3)) * 0.1 + np.array([0.0, 0.0, -1.0])
    readings = [{"lin_vel": o[0:3], "ang_vel": o[3:6], "gravity": gi / np.linalg.norm(gi),
                 "joint_angles": o[9:21] + ctrl.default_pose, "joint_vel": o[21:33]} for o, gi in zip(obs, g)]
  for _ in range(a.repeats):  # interleaved, so that a noisy moment hits all
    res["numpy"].append(time_calls(numpy_call, obs))
    res["jax_jit"].append(time_calls(jax_call, obs))
    if ctrl is not None:
      res["controller"].append(time_calls(lambda r: ctrl(**r), readings))
  summary = {"policies": a.policies, "name": a.name, "calls": a.calls, "repeats": a.repeats,
             "layers": [int(w.shape[1]) for w, _ in pol.layers], "obs_dim": pol.obs_dim,
             "device": str(jax.devices()[0])}
  for k, v in res.items():
    t = np.concatenate(v)
    summary[k] = {"median_us": float(np.median(t) * 1e6), "p99_us": float(np.percentile(t, 99) * 1e6),
                  "round_medians_us": [float(np.median(x) * 1e6) for x in v]}
  summary["jax_over_numpy_median"] = summary["jax_jit"]["median_us"] / summary["numpy"]["median_us"]
  print(f"{a.name}: MLP {pol.obs_dim} → {' → '.join(map(str, summary['layers']))}, batch 1, "
        f"{a.repeats} × {a.calls} calls on {summary['device']}")
  for k, label in (("numpy", "NumPy (doi_jax.deploy)"), ("jax_jit", "JAX, jitted"),
                   ("controller", "JointTargetController")):
    if k in summary:
      print(f"  {label:<24} median {summary[k]['median_us']:8.1f} µs   p99 {summary[k]['p99_us']:8.1f} µs")
  print(f"  JAX / NumPy (median): {summary['jax_over_numpy_median']:.2f}")
  if a.out:
    Path(a.out).write_text(json.dumps(summary, indent=1) + "\n")
  return 0


if __name__ == "__main__":
  sys.exit(main())
