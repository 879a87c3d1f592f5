"""A toy with Solo12's start-state problem: does the SMODICE expert leave a rest state that every episode shares?

    python experiments/sticky_start_study.py [--gaps 0 10 20] [--scales 1 4 8 16] [--gp-weights 10 0]

World: a 2-D point mass; observation (x, y, vx, vy, previous action). Every episode starts at rest with a zero
previous action, and rest is *sticky*: below |a| = 0.6 on both axes a resting mass does not move (a gait must be
committed to). Behaviours of D_O (40-step episodes): random actions 50 %, still 25 % (tiny actions: stays at
rest), the expert 5 % (drives to v = (1, 0)), two others 10 % each (to (0.5, ±0.8)). D_E: expert states. Π(s) = v.
For each pre-compute setting (λ_gp, κ = expert_reward_scale, or expert_reward_gap) the `default` DOI config's
pre-compute trains the classifier, V_E, η_E and π_E (3000 BC steps); π_E is rolled out from rest (mean actions) and
the script prints η_E's share per behaviour on all rows and at t = 0, and π_E's mean |vx − 1| over the second half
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

TARGETS = {2: (1.0, 0.0), 3: (0.5, 0.8), 4: (0.5, -0.8)}
SHARES = (0.5, 0.25, 0.05, 0.1, 0.1)  # random, still, expert, up, down
STICK, T = 0.6, 40
RANDOM_AMPLITUDE = [1.0]  # random behaviour's action range (--random-amplitude)


def step(obs: np.ndarray, a: np.ndarray, rng) -> np.ndarray:
  v = obs[2:4]
  if np.linalg.norm(v) < 0.05 and np.max(np.abs(a)) < STICK:
    vel = np.zeros(2)
  else:
    vel = 0.8 * v + 0.5 * a + 0.02 * rng.normal(size=2)
  return np.concatenate([obs[:2] + 0.1 * vel, vel, a])


def behaviour(b: int, obs: np.ndarray, rng) -> np.ndarray:
  if b == 0:
    return RANDOM_AMPLITUDE[0] * rng.uniform(-1, 1, 2)
  if b == 1:
    return np.clip(0.1 * rng.normal(size=2), -1, 1)
  t, v = np.asarray(TARGETS[b]), obs[2:4]
  if np.linalg.norm(v) < 0.05:  # start: a committed push
    return np.clip(np.sign(t) * (np.abs(t) > 0.1) + 0.1 * rng.normal(size=2), -1, 1)
  return np.clip(2.0 * (t - v) + 0.2 * rng.normal(size=2), -1, 1)


def episodes(b: int, n: int, rng) -> dict[str, np.ndarray]:
  rows = {k: [] for k in ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts")}
  for _ in range(n):
    obs = np.zeros(6)
    for t in range(T):
      a = behaviour(b, obs, rng)
      nxt = step(obs, a, rng)
      for k, v in zip(rows, (obs, a, nxt, np.exp(-np.sum((nxt[2:4] - [1, 0]) ** 2) / 0.25), False, t == T - 1)):
        rows[k].append(v)
      obs = nxt
  out = {k: np.asarray(v) for k, v in rows.items()}
  for k in ("observations", "actions", "next_observations", "rewards"):
    out[k] = out[k].astype(np.float32)
  return out


def write_world(out: Path, n: int = 400, seed: int = 0) -> Path:
  from doi_jax.dataset import write_dataset
  rng = np.random.default_rng(seed)
  parts = []
  for b, share in enumerate(SHARES):
    r = episodes(b, max(1, int(n * share)), rng)
    m = len(r["observations"])
    r["infos/skill"], r["infos/is_expert"] = np.full(m, b, np.int32), np.full(m, b == 2)
    parts.append(r)
  out.mkdir(parents=True, exist_ok=True)
  attrs = {"env": "sticky_start_toy", "projection": [2, 3]}
  write_dataset(out / "offline.hdf5", {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, attrs)
  write_dataset(out / "expert.hdf5", {"observations": episodes(2, 50, rng)["observations"]}, attrs)
  return out


def rollout(tr, es, norm, n: int = 32, seed: int = 1) -> tuple[float, float]:
  import jax.numpy as jnp
  from doi_jax.doi.networks import tanh_gaussian_sample
  rng = np.random.default_rng(seed)
  obs, errs = np.zeros((n, 6)), []
  for _ in range(T):
    m, s = tr.policy_net.apply(es.policy.params, jnp.asarray(norm(obs), jnp.float32), jnp.ones((n, 1)))
    a = np.asarray(tanh_gaussian_sample(m, s, None))
    obs = np.stack([step(o, ai, rng) for o, ai in zip(obs, a)])
    errs.append(np.abs(obs[:, 2] - 1.0))
  late = np.asarray(errs)[T // 2:]
  return float(late.mean()), float((late < 0.3).mean())


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--gp-weights", type=float, nargs="+", default=[10.0, 0.0])
  ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 4.0, 8.0, 16.0], help="κ values")
  ap.add_argument("--gaps", type=float, nargs="*", default=[10.0, 20.0], help="expert_reward_gap values (λ_gp 10)")
  ap.add_argument("--expert-value-steps", type=int, default=None, help="V_E steps (default: the config's, 2000)")
  ap.add_argument("--random-amplitude", type=float, default=1.0,
                  help="range of the random behaviour's actions (1: it reaches the target by chance; 0.7: rarely)")
  ap.add_argument("--seed", type=int, default=0)
  args = ap.parse_args(argv)
  RANDOM_AMPLITUDE[0] = args.random_amplitude
  import jax
  from doi_jax.dataset import load_pair
  from doi_jax.doi.config import NAMED
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data
  off, ex = load_pair(write_world(Path(tempfile.mkdtemp()) / "toy", seed=args.seed))
  mesh = make_mesh(1)
  norm = Normalizer.fit(off.observations)
  data = put_data(off, ex, off.projection, norm, mesh)
  t_row = np.arange(off.num_rows) % T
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
    share = [w[beh == b].sum() / w.sum() for b in range(len(SHARES))]
    at0 = [w[(t_row == 0) & (beh == b)].sum() / w[t_row == 0].sum() for b in range(len(SHARES))]
    err, near = rollout(tr, es, norm)
    kappa = float(np.asarray(m["expert_reward/kappa"])[-1])
    print(f"{str(kw):48s} κ {kappa:5.1f}  all {' '.join(f'{x:.2f}' for x in share)}  t=0 "
          f"{' '.join(f'{x:.2f}' for x in at0)}  |vx−1| {err:.2f}  near {near:.0%}  ({time.time() - t0:.0f} s)",
          flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
