"""Benchmark: the `paper` DOI config in JAX vs a plain PyTorch DOI step, same device, same run.

    .venv/bin/python experiments/bench_doi.py                 # GPU: 1M rows, obs 48, act 12
    .venv/bin/python experiments/bench_doi.py --tiny          # CPU smoke test

Measures (JAX): compile time, the pre-compute (classifier, V_E, π_E) wall time, outer steps/s
and gradient steps/s (3 phases × K per outer step) for one ε and for a 4-ε vmapped sweep, and
the projected wall time of the full config (pre-compute + N_outer outer steps). PyTorch: the
same outer step (experiments/torch_doi.py), one ε, timed after one warm-up step. Prints the
ratios and writes --out (JSON). Without torch it says so and times JAX alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doi_jax.fileio import write_json  # noqa: E402


def synthetic(rows: int, obs_dim: int, act_dim: int, episode: int, expert_rows: int, seed: int = 0):
  """Random data of the paper's shape (speed only): episodes of `episode` steps, time-outs."""
  rng = np.random.default_rng(seed)
  obs = rng.normal(size=(rows, obs_dim)).astype(np.float32)
  nxt = np.roll(obs, -1, axis=0)
  timeouts = (np.arange(rows) % episode) == episode - 1
  init = np.zeros(rows, bool)
  init[0] = True
  init[1:] = timeouts[:-1]
  off = SimpleNamespace(observations=obs, next_observations=nxt,
                        actions=np.tanh(rng.normal(size=(rows, act_dim))).astype(np.float32),
                        terminals=np.zeros(rows, bool), timeouts=timeouts, init_mask=init,
                        projection=np.array([0, 1, 5][: min(3, obs_dim)]))
  ex = SimpleNamespace(observations=(rng.normal(size=(expert_rows, obs_dim)) + 0.5).astype(np.float32))
  return off, ex


def bench_jax(cfg, off, ex, sweep: int, timed_outer: int, precompute: bool) -> dict:
  import jax
  import jax.numpy as jnp
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data, stack
  jax.config.update("jax_default_matmul_precision", cfg.matmul_precision)
  mesh = make_mesh()
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
  tr = Trainer(cfg, off.observations.shape[1], off.actions.shape[1], len(off.projection),
               off.observations.shape[0], mesh)
  out = {"devices": [str(d) for d in jax.devices()], "jax": jax.__version__}
  key = jax.random.PRNGKey(0)
  if precompute:
    t = time.perf_counter()
    pre = jax.jit(tr.precompute).lower(key, data).compile()
    out["precompute_compile_s"] = time.perf_counter() - t
    t = time.perf_counter()
    _, _, log_eta_e = pre(key, data)
    log_eta_e.block_until_ready()
    out["precompute_s"] = time.perf_counter() - t
  else:
    log_eta_e = jnp.zeros(tr.num_rows)
  for e in sorted({1, sweep}):
    eps = jnp.linspace(0.0, 4.0, e) if e > 1 else jnp.ones(1)
    fs = jnp.full((e,), jnp.nan)
    st = stack(tr.init_doi(key), e)
    f = jax.jit(lambda s, start: tr.run_chunk(s, eps, fs, log_eta_e, data, start, key, timed_outer),
                donate_argnums=0)
    t = time.perf_counter()
    c = f.lower(st, jnp.int32(0)).compile()
    compile_s = time.perf_counter() - t
    st, m = c(st, jnp.int32(0))  # warm-up (first run allocates)
    jax.block_until_ready(m)
    t = time.perf_counter()
    st, m = c(st, jnp.int32(timed_outer))
    jax.block_until_ready((st, m))
    dt = (time.perf_counter() - t) / timed_outer
    out[f"sweep{e}"] = {"compile_s": compile_s, "outer_step_s": dt, "outer_steps_per_s": 1 / dt,
                        "grad_steps_per_s": 3 * cfg.grad_steps / dt,
                        "grad_steps_per_s_x_entries": 3 * cfg.grad_steps * e / dt,
                        "projected_run_s": out.get("precompute_s", 0.0) + cfg.outer_steps * dt}
  return out


def bench_torch(cfg, off, ex, timed_outer: int) -> dict:
  try:
    import torch
  except ImportError:
    return {"skipped": "torch is not installed (pip install torch into a separate venv to compare)"}
  sys.path.insert(0, str(Path(__file__).resolve().parent))
  from torch_doi import TorchDOI
  dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
  if cfg.matmul_precision == "highest":  # same arithmetic as JAX's "highest": no TF32
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
  mean, std = off.observations.mean(0), off.observations.std(0) + 1e-6
  t = lambda x, dt=torch.float32: torch.as_tensor(np.asarray(x), dtype=dt, device=dev)
  obs, nxt = t((off.observations - mean) / std), t((off.next_observations - mean) / std)
  doi = TorchDOI(cfg, obs, nxt, t(off.actions), t(~off.terminals), obs[:, torch.as_tensor(off.projection)],
                 t(np.flatnonzero(off.init_mask), torch.long), torch.zeros(obs.shape[0], device=dev), dev)
  doi.outer_step()  # warm-up
  sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
  sync()
  t0 = time.perf_counter()
  for _ in range(timed_outer):
    doi.outer_step()
  sync()
  dt = (time.perf_counter() - t0) / timed_outer
  return {"torch": torch.__version__, "device": str(dev), "outer_step_s": dt, "outer_steps_per_s": 1 / dt,
          "grad_steps_per_s": 3 * cfg.grad_steps / dt,
          "projected_sweep4_run_s (4 sequential runs)": 4 * cfg.outer_steps * dt}


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--rows", type=int, default=1_000_000)
  ap.add_argument("--obs-dim", type=int, default=48)
  ap.add_argument("--act-dim", type=int, default=12)
  ap.add_argument("--episode", type=int, default=250)
  ap.add_argument("--expert-rows", type=int, default=10_000)
  ap.add_argument("--config", default="paper")
  ap.add_argument("--sweep", type=int, default=4, help="ε entries of the vmapped sweep")
  ap.add_argument("--outer", type=int, default=3, help="timed outer steps")
  ap.add_argument("--ratio-rows", type=int, default=None,
                  help="override the config's ratio_rows (statistics rows per outer step)")
  ap.add_argument("--matmul-precision", choices=["highest", "high", "default"], default=None,
                  help="override the config's matmul_precision (high/default allow TF32 on GPUs)")
  ap.add_argument("--no-precompute", action="store_true")
  ap.add_argument("--no-torch", action="store_true")
  ap.add_argument("--tiny", action="store_true", help="CPU smoke test: tiny data, nets and steps")
  ap.add_argument("--out", default="bench_doi.json")
  args = ap.parse_args(argv)
  from doi_jax.doi.config import NAMED
  cfg = NAMED[args.config]
  if args.tiny:
    args.rows, args.expert_rows, args.outer = 4000, 500, 2
    cfg = dataclasses.replace(cfg, grad_steps=5, batch_size=64, value_hidden=(32, 32), policy_hidden=(32, 32),
                              disc_hidden=(32, 32), classifier_hidden=(32, 32), classifier_steps=20,
                              expert_value_steps=20, expert_policy_steps=20)
  if args.ratio_rows is not None:
    cfg = dataclasses.replace(cfg, ratio_rows=args.ratio_rows)
  if args.matmul_precision is not None:
    cfg = dataclasses.replace(cfg, matmul_precision=args.matmul_precision)
  off, ex = synthetic(args.rows, args.obs_dim, args.act_dim, args.episode, args.expert_rows)
  res = {"rows": args.rows, "obs_dim": args.obs_dim, "act_dim": args.act_dim, "config": args.config,
         "batch_size": cfg.batch_size, "grad_steps": cfg.grad_steps, "outer_steps": cfg.outer_steps,
         "num_skills": cfg.num_skills, "disdain_members": cfg.disdain_members,
         "matmul_precision": cfg.matmul_precision, "ratio_rows": cfg.ratio_rows}
  # PyTorch first: once JAX's CPU thread pool exists it competes with PyTorch's CPU threads (this
  # skews the CPU smoke test by ~50×; on a GPU either order gives the same numbers).
  try:
    res["torch"] = {"skipped": "--no-torch"} if args.no_torch else bench_torch(cfg, off, ex, args.outer)
  except Exception as e:  # the baseline must not take the JAX measurement down with it
    res["torch"] = {"skipped": f"PyTorch baseline failed: {type(e).__name__}: {e}"}
  res["jax"] = bench_jax(cfg, off, ex, args.sweep, args.outer, not args.no_precompute)
  j, tt = res["jax"], res["torch"]
  print(json.dumps(res, indent=2))
  s1, sn = j["sweep1"], j[f"sweep{args.sweep}"]
  print(f"\nJAX 1 ε: {s1['outer_step_s']:.3f} s/outer step, {s1['grad_steps_per_s']:.0f} grad steps/s; "
        f"projected {s1['projected_run_s'] / 60:.1f} min for {cfg.outer_steps} outer steps")
  print(f"JAX {args.sweep}-ε vmapped: {sn['outer_step_s']:.3f} s/outer step "
        f"({sn['outer_step_s'] / s1['outer_step_s']:.2f}× one ε for {args.sweep}× the work); "
        f"projected {sn['projected_run_s'] / 60:.1f} min")
  if "outer_step_s" in tt:
    print(f"PyTorch 1 ε: {tt['outer_step_s']:.3f} s/outer step -> JAX speed-up {tt['outer_step_s'] / s1['outer_step_s']:.2f}× "
          f"(1 ε), {args.sweep * tt['outer_step_s'] / sn['outer_step_s']:.2f}× ({args.sweep}-ε sweep vs {args.sweep} "
          f"sequential PyTorch runs)")
  else:
    print(f"PyTorch baseline skipped: {tt['skipped']}")
  write_json(args.out, res)  # atomic
  return 0


if __name__ == "__main__":
  sys.exit(main())
