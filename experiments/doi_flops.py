"""FLOPs of one DOI outer step, from XLA's cost analysis of the compiled program (compile only).

    python experiments/doi_flops.py                  # paper config, 1M rows × 48 obs (bench_doi's data)

XLA counts a loop body once, whatever its trip count, so the outer step is compiled with K = 1
gradient step per phase, twice: with `ratio_rows` = eval_chunk = 65,536 and with both halved.
The difference is half the statistics pass; the rest is one gradient step of each phase. Prints
statistics-pass FLOPs, FLOPs per gradient step of the three phases, and the paper outer step's
total (statistics + K × step). FLOP counts do not depend on the backend; run it on a CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def outer_step_flops(cfg, data, dims, num_rows) -> float:
  import jax
  import jax.numpy as jnp
  from doi_jax.doi.trainer import Trainer, make_mesh, stack
  tr = Trainer(cfg, *dims, num_rows, make_mesh())
  eps, fs = jnp.ones(1), jnp.full((1,), jnp.nan)
  st = stack(tr.init_doi(jax.random.PRNGKey(0)), 1)
  fn = jax.jit(lambda s: tr.run_chunk(s, eps, fs, jnp.zeros(num_rows), data, jnp.int32(0),
                                      jax.random.PRNGKey(0), 1))
  cost = fn.lower(st).compile().cost_analysis()
  return float((cost[0] if isinstance(cost, list) else cost)["flops"])


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--rows", type=int, default=1_000_000)
  ap.add_argument("--config", default="paper")
  args = ap.parse_args(argv)
  import jax
  from bench_doi import synthetic
  from doi_jax.doi.config import NAMED
  from doi_jax.doi.trainer import Normalizer, make_mesh, put_data
  cfg = NAMED[args.config]
  jax.config.update("jax_default_matmul_precision", cfg.matmul_precision)
  off, ex = synthetic(args.rows, 48, 12, 250, 10_000)
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), make_mesh())
  dims = (48, 12, len(off.projection))
  s = cfg.ratio_rows
  full = outer_step_flops(dataclasses.replace(cfg, grad_steps=1), data, dims, args.rows)
  half = outer_step_flops(dataclasses.replace(cfg, grad_steps=1, ratio_rows=s // 2, eval_chunk=s // 2),
                          data, dims, args.rows)
  stats = 2 * (full - half)
  step = full - stats
  total = stats + cfg.grad_steps * step
  print(f"statistics pass ({s} rows): {stats / 1e9:.1f} GFLOP; one gradient step of each phase: "
        f"{step / 1e9:.2f} GFLOP; `{args.config}` outer step (K = {cfg.grad_steps}): {total / 1e12:.3f} TFLOP per ε")
  return 0


if __name__ == "__main__":
  sys.exit(main())
