"""How much of η_E's mass lands on the data's expert rows, against the classifier's gradient penalty.

    python experiments/expert_ratio_study.py --data data/default --config default --gp-weights 10 1 0.1 0
    python experiments/expert_ratio_study.py --synthetic --gp-weights 10 1 0.1 0     # point mass, 1/160 expert

Runs only the pre-compute of `doi train` (state classifier → R_E → V_E → η_E) once per λ_gp, on a
dataset whose offline file marks its expert rows in `infos/is_expert`, and prints per λ_gp: the
share of η_E's mass (η_E has mean 1 over D_O) on the expert rows and on each `infos/checkpoint`
or `infos/skill` group, the classifier's final accuracy, and R_E's range; `--reward-scales`
tries R_E = κ · logit, `--oracle-gaps` an oracle reward (no classifier). Writes --out (JSON).

`--knn K` (default 64; 0 skips) adds two yardsticks that need no classifier training
(doi_jax/doi/diagnostics.py): the *Π ceiling* E_{Π~D_E}[P(is_expert | Π)] — the share η_E gets on
the expert rows when it equals d_E(Π)/d_O(Π) exactly — and Phase 1 solved with the k-NN
estimate of log d_E(Π)/d_O(Π) as the reward (the best a state classifier can do, dynamics
included). If the classifier's share is near these, the data, not the learner, limits it.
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

from doi_jax.errors import UserError  # noqa: E402
from doi_jax.fileio import write_json  # noqa: E402


def _phase1_ratios(tr, data, reward, key):
  """Phase 1 of the pre-compute (V_E, then log η over D_O) with a given reward [N] instead of R_E."""
  value, _ = tr.scan_steps(tr.steps["expert_value"], tr.init_expert(key).value,
                           lambda k: tr.value_batch(data, k, lambda i: reward[i][None]), key,
                           tr.cfg.expert_value_steps)
  return tr.single_log_ratios(value.params, reward, data)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--data", help="dataset folder (offline.hdf5 with infos/is_expert, expert.hdf5)")
  ap.add_argument("--synthetic", action="store_true",
                  help="point-mass data: 800 episodes × 50 steps, 1/160 of them expert (5 episodes)")
  ap.add_argument("--config", default="default")
  ap.add_argument("--gp-weights", type=float, nargs="*", default=[10.0, 1.0, 0.1, 0.0])
  ap.add_argument("--classifier-steps", type=int, default=None, help="override the config's")
  ap.add_argument("--expert-value-steps", type=int, default=None, help="override the config's")
  ap.add_argument("--reward-scales", type=float, nargs="+", default=[1.0],
                  help="κ values (expert_reward_scale) to try with each λ_gp")
  ap.add_argument("--oracle-gaps", type=float, nargs="*", default=[],
                  help="also solve Phase 1 with the oracle reward R = GAP · infos/is_expert (no classifier): "
                       "how far R_E must separate the expert rows for η_E to move its mass there")
  ap.add_argument("--knn", type=int, default=64,
                  help="k of the k-NN yardsticks in Π space (Π ceiling, k-NN reward oracle); 0 skips them")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--out", default="expert_ratio_study.json")
  args = ap.parse_args(argv)
  if bool(args.data) == args.synthetic:
    ap.error("give exactly one of --data DIR and --synthetic")
  if args.knn < 0:
    ap.error(f"--knn must be ≥ 0, got {args.knn}")

  try:
    return study(args)
  except UserError as e:  # a bad dataset folder or option: the message names it
    print(f"expert_ratio_study: {e}", file=sys.stderr)
    return 2


def study(args) -> int:
  import jax
  import jax.numpy as jnp
  from doi_jax import configs
  from doi_jax.dataset import load_pair
  from doi_jax.doi.config import NAMED
  from doi_jax.doi.trainer import Normalizer, Trainer, make_mesh, put_data
  data_dir = args.data
  if args.synthetic:
    from doi_jax.synthetic import write_synthetic
    data_dir = write_synthetic(tempfile.mkdtemp(), n_episodes=800, episode_length=50,
                               expert_fraction=1 / 160, n_expert_episodes=100, seed=args.seed)
  off, ex = load_pair(data_dir)
  if "is_expert" not in off.infos:
    raise UserError(f"{data_dir}/offline.hdf5 has no infos/is_expert: nothing to measure")
  is_exp = np.asarray(off.infos["is_expert"]).astype(bool)
  if args.knn > off.num_rows:
    raise UserError(f"--knn {args.knn}: more neighbours than {data_dir}/offline.hdf5 has rows ({off.num_rows})")
  groups = {k: np.asarray(off.infos[k]).astype(np.int64) for k in ("checkpoint", "skill")
            if k in off.infos and off.infos[k].ndim == 1 and len(np.unique(off.infos[k])) <= 64}
  base = configs.pick(NAMED, args.config)
  for name in ("classifier_steps", "expert_value_steps"):
    if getattr(args, name) is not None:
      base = dataclasses.replace(base, **{name: getattr(args, name)})
  jax.config.update("jax_default_matmul_precision", base.matmul_precision)
  mesh = make_mesh()
  data = put_data(off, ex, off.projection, Normalizer.fit(off.observations), mesh)
  results = {"data": str(data_dir), "config": args.config, "classifier_steps": base.classifier_steps,
             "expert_value_steps": base.expert_value_steps, "rows": int(off.num_rows),
             "expert_row_share": float(is_exp.mean()), "runs": []}
  print(f"{data_dir}: {off.num_rows} rows, expert rows {is_exp.mean():.4%}")
  for gp, kappa in [(g, k) for g in args.gp_weights for k in args.reward_scales]:
    cfg = dataclasses.replace(base, gp_weight=gp, expert_reward_scale=kappa, seed=args.seed)
    cfg.validate()
    tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
    t = time.time()
    es, m, log_eta_e = jax.jit(tr.precompute)(jax.random.PRNGKey(args.seed), data)
    eta = np.exp(np.asarray(log_eta_e, np.float64))
    r_e = np.asarray(tr.expert_reward(es, data))
    run = {"gp_weight": gp, "expert_reward_scale": kappa, "seconds": time.time() - t,
           "eta_expert_share_on_expert_rows": float(eta[is_exp].sum() / eta.size),
           "classifier_accuracy_last": float(np.asarray(m["classifier/accuracy"])[-100:].mean()),
           "reward_expert_rows_mean": float(r_e[is_exp].mean()),
           "reward_other_rows_mean": float(r_e[~is_exp].mean()),
           "reward_p5_p95": [float(np.percentile(r_e, 5)), float(np.percentile(r_e, 95))]}
    for k, lab in groups.items():
      run[f"eta_expert_share_by_{k}"] = {int(b): float(eta[lab == b].sum() / eta.size) for b in np.unique(lab)}
    results["runs"].append(run)
    print(f"λ_gp {gp:g}, κ {kappa:g}: η_E mass on expert rows {run['eta_expert_share_on_expert_rows']:.1%}; "
          f"classifier accuracy {run['classifier_accuracy_last']:.3f}; mean R_E expert rows "
          f"{run['reward_expert_rows_mean']:.2f} vs others {run['reward_other_rows_mean']:.2f} "
          f"({run['seconds']:.0f} s)", flush=True)
  for gap in args.oracle_gaps:
    tr = Trainer(dataclasses.replace(base, seed=args.seed), off.obs_dim, off.act_dim, len(off.projection),
                 off.num_rows, mesh)
    r = jnp.asarray(is_exp, jnp.float32) * gap
    t = time.time()
    eta = np.exp(np.asarray(jax.jit(lambda k: _phase1_ratios(tr, data, r, k))(jax.random.PRNGKey(args.seed)),
                            np.float64))
    run = {"oracle_gap": gap, "seconds": time.time() - t,
           "eta_expert_share_on_expert_rows": float(eta[is_exp].sum() / eta.size)}
    results["runs"].append(run)
    print(f"oracle R = {gap:g}·is_expert: η mass on expert rows {run['eta_expert_share_on_expert_rows']:.1%}",
          flush=True)
  if args.knn:
    results["knn"] = knn_yardsticks(base, off, ex, is_exp, data, mesh, args)
  write_json(Path(args.out), results)  # atomic: no half-written file
  return 0


def knn_yardsticks(base, off, ex, is_exp, data, mesh, args) -> dict:
  """The Π ceiling and the k-NN-reward Phase 1 (see the module doc)."""
  import jax
  import jax.numpy as jnp
  from doi_jax.doi.diagnostics import expert_row_ceiling, knn_log_ratio, projected
  from doi_jax.doi.trainer import Trainer
  p_off, p_ex = projected(off, ex)
  t = time.time()
  ceiling = expert_row_ceiling(p_off, is_exp, p_ex, k=args.knn, seed=args.seed)
  reward = knn_log_ratio(p_off, p_ex, p_off, k=args.knn)
  knn_s = time.time() - t
  tr = Trainer(dataclasses.replace(base, seed=args.seed), off.obs_dim, off.act_dim, len(off.projection),
               off.num_rows, mesh)
  r = jnp.asarray(reward, jnp.float32)
  eta = np.exp(np.asarray(jax.jit(lambda k: _phase1_ratios(tr, data, r, k))(jax.random.PRNGKey(args.seed)),
                          np.float64))
  out = {"k": args.knn, "seconds": time.time() - t, "knn_seconds": knn_s,
         "pi_ceiling_share_on_expert_rows": ceiling,
         "knn_reward_eta_share_on_expert_rows": float(eta[is_exp].sum() / eta.size),
         "knn_reward_expert_rows_mean": float(reward[is_exp].mean()),
         "knn_reward_other_rows_mean": float(reward[~is_exp].mean())}
  print(f"k-NN (k = {args.knn}) in Π space: ceiling E_dE[P(is_expert | Π)] = {ceiling:.1%}; Phase 1 with the "
        f"k-NN log d_E/d_O reward puts {out['knn_reward_eta_share_on_expert_rows']:.1%} of η on the expert rows "
        f"(mean reward expert rows {out['knn_reward_expert_rows_mean']:.2f} vs others "
        f"{out['knn_reward_other_rows_mean']:.2f})", flush=True)
  return out


if __name__ == "__main__":
  sys.exit(main())
