"""Multi-GPU scaling of the `paper` DOI and DOMINO configs: 1 device vs the first n devices.

    python experiments/bench_scaling.py --devices 1 2 4 8 --out bench_scaling.json     # GPU host
    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu \\
      python experiments/bench_scaling.py --tiny --devices 1 2 4                       # CPU smoke

For every n in --devices (clipped to the devices present; 1 is always run, it is the baseline):

  DOI     the `paper` config on the synthetic data of bench_doi.py (1M rows, obs 48, act 12), the
          whole ε sweep of the config vmapped (--doi-sweep to change), on make_mesh(n) (the first
          n devices). One step = one outer step (3 phases × K gradient steps). The pre-compute is
          not timed; a fixed, random log η_E stands in for it.
  DOMINO  the `paper` config (4096 envs, unroll 24, 512-256-128) on the Solo12 MJX env, on
          Trainer(..., devices=jax.devices()[:n]). One step = one training iteration.

  strong  same global batch (DOI batch_size) / same number of envs as on 1 device;
  weak    batch_size × n / num_envs × n (the DOI dataset stays the same size: it is replicated).

Per run: compile time, wall time per step, steps/s, samples/s (DOI: rows seen by the gradient
steps, 3·K·B·E per outer step; DOMINO: env steps, num_envs·unroll per iteration), speed-up =
samples/s ÷ samples/s of the 1-device run (strong: t_1 / t_n; weak: n·t_1 / t_n) and scaling
efficiency = speed-up / n.

Agreement: every strong run starts from the same initial state and keys as the 1-device run;
after its first (warm-up) call — --doi-outer outer steps, --domino-iterations iterations — its
results are compared with the 1-device run's: DOI the metrics of every outer step (σ(μ_z),
φ_z, η statistics over the statistics rows, losses; the state's max |Δ| is reported, not checked:
Adam turns noise in a ~0 gradient into a full-size step), DOMINO the actor/critic parameters
and the metrics of every iteration. Only the order of floating-point
reductions differs, so they should agree to `|x_n − x_1| ≤ tol·(1 + |x_1|)` for every entry
(--doi-tol, --domino-tol; NaN must be NaN on both). The max abs difference is printed.

NCCL_NVLS_ENABLE=0 is set before JAX is imported (NVLink multicast stays off).
Writes --out (JSON). Exit status 1 if an agreement check fails.
"""

from __future__ import annotations

import os

os.environ["NCCL_NVLS_ENABLE"] = "0"  # before jax (and so NCCL) is loaded: no NVLink multicast

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_doi import synthetic  # noqa: E402  (the same synthetic dataset as bench_doi.py)
from doi_jax.fileio import write_json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402


def _host(tree):
  return jax.tree.map(lambda x: np.asarray(x, np.float64), jax.device_get(tree))


def max_abs_diff(a, b, tol: float) -> tuple[float, bool]:
  """(max |a − b| over all leaves, every entry within tol·(1 + |a|) and NaN where a is NaN)."""
  worst, ok = 0.0, True
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    if x.shape != y.shape:
      return float("inf"), False
    nx, ny = np.isnan(x), np.isnan(y)
    if (nx != ny).any():
      worst, ok = float("inf"), False
      continue
    d = np.abs(np.where(nx, 0.0, x - y))
    if d.size:
      worst = max(worst, float(d.max()))
      ok &= bool((d <= tol * (1.0 + np.abs(np.where(nx, 0.0, x)))).all())
  return worst, ok


# ------------------------------------------------------------------------------------------ DOI
def doi_run(cfg, off, ex, n: int, sweep: int, outer: int) -> dict:
  """Compile + warm-up call (the agreement sample) + one timed call of `outer` outer steps."""
  from jax.sharding import NamedSharding, PartitionSpec as P
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data, stack
  mesh = make_mesh(n)
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
  rows = off.observations.shape[0]
  tr = Trainer(cfg, off.observations.shape[1], off.actions.shape[1], len(off.projection), rows, mesh)
  # A fixed stand-in for the pre-computed log η_E (normalised: mean η_E = 1), the same for every n.
  le = np.random.default_rng(1).normal(scale=0.5, size=rows)
  le = (le - np.log(np.mean(np.exp(le)))).astype(np.float32)
  log_eta_e = jax.device_put(le, NamedSharding(mesh, P()))
  key = jax.random.PRNGKey(0)
  eps = jnp.asarray(cfg.epsilon[:sweep] if sweep <= len(cfg.epsilon) else np.linspace(0.0, 4.0, sweep),
                    jnp.float32)
  fs = jnp.full((sweep,), jnp.nan)
  st = stack(tr.init_doi(key), sweep)
  f = jax.jit(lambda s, start: tr.run_chunk(s, eps, fs, log_eta_e, data, start, key, outer), donate_argnums=0)
  t = time.perf_counter()
  c = f.lower(st, jnp.int32(0)).compile()
  compile_s = time.perf_counter() - t
  st, m = c(st, jnp.int32(0))
  jax.block_until_ready((st, m))
  # Checked: the metrics (σ(μ), φ and η statistics over the statistics rows, losses). The raw
  # parameters are only reported: Adam turns reduction-order noise in a ~0 gradient (e.g. the
  # value head's bias, whose DICE gradient nearly cancels) into a full-size step of either sign.
  sample = {"checked": _host(m), "reported": _host(st)}
  t = time.perf_counter()
  st, m = c(st, jnp.int32(outer))
  jax.block_until_ready((st, m))
  dt = (time.perf_counter() - t) / outer
  del st, m, data, c
  return {"compile_s": compile_s, "step_s": dt, "steps_per_s": 1.0 / dt,
          "samples_per_s": 3 * cfg.grad_steps * cfg.batch_size * sweep / dt,
          "batch_size": cfg.batch_size, "sweep": sweep, "_sample": sample}


# --------------------------------------------------------------------------------------- DOMINO
def domino_run(env, cfg, n: int, iterations: int) -> dict:
  """Compile + first call (the agreement sample) + one timed call of `iterations` iterations."""
  from doi_jax.domino.trainer import Trainer
  tr = Trainer(env, cfg, devices=jax.devices()[:n])
  state = tr.init_sharded(jax.random.PRNGKey(0))
  t = time.perf_counter()
  state, m = tr.run(state, iterations)
  jax.block_until_ready((state, m))
  first_s = time.perf_counter() - t
  sample = {"checked": {"params": _host(state.params), "metrics": _host(m)}, "reported": None}
  t = time.perf_counter()
  state, m = tr.run(state, iterations)
  jax.block_until_ready((state, m))
  dt = (time.perf_counter() - t) / iterations
  del state, m, tr
  return {"compile_s": first_s, "step_s": dt, "steps_per_s": 1.0 / dt,
          "samples_per_s": cfg.num_envs * cfg.unroll_length / dt,
          "num_envs": cfg.num_envs, "unroll": cfg.unroll_length, "_sample": sample}


# ---------------------------------------------------------------------------------------- driver
def scale(name: str, counts: list[int], run_one, tol: float, size_key: str) -> list[dict]:
  """Strong rows for every n, weak rows for n > 1; speed-up / efficiency / agreement vs n = 1."""
  rows = []
  base = None
  for mode in ("strong", "weak"):
    for n in counts:
      if mode == "weak" and n == 1:
        continue  # identical to the strong 1-device run
      print(f"[{name}] {mode} n={n} ...", flush=True)
      r = run_one(n, n if mode == "weak" else 1)
      sample = r.pop("_sample")
      r.update(bench=name, mode=mode, devices=n)
      if n == 1:
        base, base_sample = r, sample
      r["speedup"] = r["samples_per_s"] / base["samples_per_s"]
      r["efficiency"] = r["speedup"] / n
      if mode == "strong" and n > 1:
        r["max_abs_diff"], r["agree"] = max_abs_diff(base_sample["checked"], sample["checked"], tol)
        r["tol"] = tol
        if sample["reported"] is not None:
          r["max_abs_diff_state"] = max_abs_diff(base_sample["reported"], sample["reported"], tol)[0]
      rows.append(r)
      print(f"[{name}] {mode} n={n}: {r['step_s'] * 1e3:.1f} ms/step, {size_key}={r[size_key]}, "
            f"speed-up {r['speedup']:.2f}×" + (f", max |Δ| {r['max_abs_diff']:.2e}" if "agree" in r else "")
            + (f" (state, not checked: {r['max_abs_diff_state']:.2e})" if "max_abs_diff_state" in r else ""),
            flush=True)
  return rows


def print_table(rows: list[dict]) -> None:
  head = (f"{'bench':<7}{'mode':<7}{'n':>3}{'global size':>13}{'compile s':>11}{'ms/step':>11}{'steps/s':>10}"
          f"{'samples/s':>13}{'speed-up':>10}{'eff.':>7}  agreement (max |Δ| vs n=1, tol)")
  print("\n" + head + "\n" + "-" * len(head))
  for r in rows:
    size = r.get("batch_size", r.get("num_envs"))
    agree = (f"{r['max_abs_diff']:.2e} ≤ {r['tol']:g}·(1+|x|): {'OK' if r['agree'] else 'FAIL'}"
             if "agree" in r else ("baseline" if r["devices"] == 1 else "-"))
    if "max_abs_diff_state" in r:
      agree += f" (state {r['max_abs_diff_state']:.1e}, not checked)"
    print(f"{r['bench']:<7}{r['mode']:<7}{r['devices']:>3}{size:>13}{r['compile_s']:>11.1f}"
          f"{r['step_s'] * 1e3:>11.2f}{r['steps_per_s']:>10.2f}{r['samples_per_s']:>13.4g}"
          f"{r['speedup']:>9.2f}×{r['efficiency']:>7.2f}  {agree}")


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--devices", type=int, nargs="+", default=[1, 2, 4, 8])
  ap.add_argument("--only", choices=("doi", "domino"), help="run one of the two benchmarks")
  ap.add_argument("--rows", type=int, default=1_000_000)
  ap.add_argument("--doi-sweep", type=int, default=None, help="ε entries vmapped (default: the config's ε sweep)")
  ap.add_argument("--doi-outer", type=int, default=3, help="outer steps per call (warm-up/agreement, then timed)")
  ap.add_argument("--doi-tol", type=float, default=1e-4)
  ap.add_argument("--domino-env", default=None, help="default solo12_locomotion (--tiny: fake, the test env)")
  ap.add_argument("--domino-iterations", type=int, default=5,
                  help="iterations per call (warm-up/agreement, then timed)")
  ap.add_argument("--domino-tol", type=float, default=1e-3)
  ap.add_argument("--tiny", action="store_true", help="CPU smoke test: tiny data, nets, envs and steps")
  ap.add_argument("--out", default="bench_scaling.json")
  args = ap.parse_args(argv)

  present = jax.device_count()
  counts = sorted({1, *(n for n in args.devices if 1 <= n <= present)})
  skipped = sorted(n for n in set(args.devices) if n > present)
  if skipped:
    print(f"only {present} devices present: skipping n = {skipped}", flush=True)
  res = {"jax": jax.__version__, "backend": jax.default_backend(),
         "device_kind": jax.devices()[0].device_kind, "devices_present": present, "device_counts": counts,
         "NCCL_NVLS_ENABLE": os.environ.get("NCCL_NVLS_ENABLE"), "tiny": args.tiny, "rows": []}

  if args.only in (None, "doi"):
    from doi_jax.doi.config import NAMED
    cfg = NAMED["paper"]
    rows_n, expert_rows, episode = args.rows, 10_000, 250
    if args.tiny:  # the same shrink as bench_doi.py --tiny
      rows_n, expert_rows, args.doi_outer = 4000, 500, 2
      cfg = dataclasses.replace(cfg, grad_steps=5, batch_size=64, value_hidden=(32, 32), policy_hidden=(32, 32),
                                disc_hidden=(32, 32), classifier_hidden=(32, 32))
    sweep = args.doi_sweep or len(cfg.epsilon)
    off, ex = synthetic(rows_n, 48, 12, episode, expert_rows)
    res["doi"] = {"config": "paper", "tiny": args.tiny, "rows": rows_n, "batch_size": cfg.batch_size,
                  "grad_steps": cfg.grad_steps, "sweep": sweep, "outer_per_call": args.doi_outer,
                  "matmul_precision": cfg.matmul_precision, "tol": args.doi_tol}
    with jax.default_matmul_precision(cfg.matmul_precision):  # as bench_doi/train.py, for DOI only
      rows = scale("DOI", counts,
                   lambda n, k: doi_run(dataclasses.replace(cfg, batch_size=cfg.batch_size * k), off, ex, n,
                                        sweep, args.doi_outer),
                   args.doi_tol, "batch_size")
    res["rows"] += rows
    del off, ex

  if args.only in (None, "domino"):
    from doi_jax.domino.config import NAMED as DNAMED
    from doi_jax.domino.trainer import make_env
    dcfg = DNAMED["paper"].domino
    env_name = args.domino_env or ("fake" if args.tiny else "solo12_locomotion")
    if args.tiny:
      dcfg = dataclasses.replace(dcfg, num_envs=16, unroll_length=4, hidden_sizes=(32,), num_epochs=2,
                                 num_minibatches=2)
      args.domino_iterations = 2
    env = make_env(env_name, (1.0, 0.0, 0.0), 250)
    res["domino"] = {"config": "paper", "tiny": args.tiny, "env": env_name, "num_envs": dcfg.num_envs,
                     "unroll": dcfg.unroll_length, "hidden": list(dcfg.hidden_sizes),
                     "iterations_per_call": args.domino_iterations, "tol": args.domino_tol}
    rows = scale("DOMINO", counts,
                 lambda n, k: domino_run(env, dataclasses.replace(dcfg, num_envs=dcfg.num_envs * k), n,
                                         args.domino_iterations),
                 args.domino_tol, "num_envs")
    res["rows"] += rows

  print_table(res["rows"])
  failed = any(r.get("agree") is False for r in res["rows"])
  what = ([f"DOI: metrics after {args.doi_outer} outer steps, tol {args.doi_tol:g}"] if "doi" in res else []) + \
         ([f"DOMINO: params + metrics after {args.domino_iterations} iterations, tol {args.domino_tol:g}"]
          if "domino" in res else [])
  print(f"\nagreement: {'FAIL' if failed else 'OK'} (strong runs vs n=1; " + "; ".join(what)
        + "; entry-wise |Δ| ≤ tol·(1+|x_1|))")
  write_json(args.out, res)  # atomic
  print(f"wrote {args.out}")
  return 1 if failed else 0


if __name__ == "__main__":
  sys.exit(main())
