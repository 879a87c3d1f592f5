"""A toy with Solo12's start-state problem: does the SMODICE expert leave a rest state that every episode shares?

    python experiments/sticky_start_study.py [--gaps 0 10 20] [--scales 1 4 8 16] [--gp-weights 10 0]

World: doi_jax.synthetic's sticky-start toy (a 2-D point mass; every episode starts at rest, which only a
committed push leaves; random, still, expert, up and down behaviours; no coordinate that drifts over an episode).
For each pre-compute setting (λ_gp, κ = expert_reward_scale, or expert_reward_gap) the `default` DOI config's
pre-compute trains the classifier, V_E, η_E and π_E (3000 BC steps); π_E is rolled out from rest (mean actions;
--sampled: sampled) and the script prints η_E's share per behaviour on all rows and at t = 0, and π_E's mean |vx − 1| over the second half
of the episodes with the share of those steps within 0.3 of the target.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from doi_jax.synthetic import STICKY_LENGTH, STICKY_SHARES, sticky_expert_error, write_sticky_start  # noqa: E402

def rollout(tr, es, norm, n: int = 32, seed: int = 1, sampled: bool = False) -> tuple[float, float]:
  """π_E from rest: mean |vx − 1| over the second half of the episodes, and the share of those steps within 0.3."""
  late = sticky_expert_error(tr, es, norm, n, seed, sampled)[STICKY_LENGTH // 2:]
  return float(late.mean()), float((late < 0.3).mean())


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--gp-weights", type=float, nargs="+", default=[10.0, 0.0])
  ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 4.0, 8.0, 16.0], help="κ values")
  ap.add_argument("--gaps", type=float, nargs="*", default=[10.0, 20.0], help="expert_reward_gap values (λ_gp 10)")
  ap.add_argument("--expert-value-steps", type=int, default=None, help="V_E steps (default: the config's, 2000)")
  ap.add_argument("--random-amplitude", type=float, default=1.0,
                  help="range of the random behaviour's actions (1: it reaches the target by chance; 0.7: rarely)")
  ap.add_argument("--sampled", action="store_true", help="roll π_E out with sampled actions, not its mean")
  ap.add_argument("--seed", type=int, default=0)
  args = ap.parse_args(argv)
  import jax
  from doi_jax.dataset import load_pair
  from doi_jax.doi.config import NAMED
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data
  off, ex = load_pair(write_sticky_start(Path(tempfile.mkdtemp()) / "toy", random_amplitude=args.random_amplitude,
                                         seed=args.seed))
  mesh = make_mesh(1)
  norm = Normalizer.fit(off.observations)
  data = put_data(off, ex, off.projection, norm, mesh)
  t_row = np.arange(off.num_rows) % STICKY_LENGTH
  beh = np.asarray(off.infos["skill"])
  settings = [dict(gp_weight=g, expert_reward_scale=k) for g in args.gp_weights for k in args.scales]
  settings += [dict(expert_reward_gap=g) for g in args.gaps]
  print("η_E share per behaviour (random, still, expert, up, down); π_E from rest: |vx − 1| and steps within 0.3")
  for kw in settings:
    cfg = dataclasses.replace(NAMED["default"], seed=args.seed, expert_policy_steps=3000, **kw)
    if args.expert_value_steps:
      cfg = dataclasses.replace(cfg, expert_value_steps=args.expert_value_steps)
    tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
    t0 = time.time()
    es, m, log_eta = jax.jit(tr.precompute)(jax.random.PRNGKey(args.seed), data)
    w = np.exp(np.asarray(log_eta, np.float64))
    share = [w[beh == b].sum() / w.sum() for b in range(len(STICKY_SHARES))]
    at0 = [w[(t_row == 0) & (beh == b)].sum() / w[t_row == 0].sum() for b in range(len(STICKY_SHARES))]
    err, near = rollout(tr, es, norm, sampled=args.sampled)
    kappa = float(np.asarray(m["expert_reward/kappa"])[-1])
    print(f"{str(kw):48s} κ {kappa:5.1f}  all {' '.join(f'{x:.2f}' for x in share)}  t=0 "
          f"{' '.join(f'{x:.2f}' for x in at0)}  |vx−1| {err:.2f}  near {near:.0%}  ({time.time() - t0:.0f} s)",
          flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
