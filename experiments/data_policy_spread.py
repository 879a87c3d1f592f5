r"""How much do the data's own behaviours differ in the online measures of Fig. 3?

    python experiments/data_policy_spread.py --run runs/paper --data data/paper --episodes 64 \
        --out data_policy_spread.json

Runs the dataset's own DOMINO policies of one checkpoint (every skill, deterministic, from DATA/training;
`--data-policies ITER`, default -1 = the last) beside the run's SMODICE expert π_E on flat ground, in the same
Monte Carlo as `doi eval` (the data's env settings, the same summaries), and prints per policy the return (also as %
of the data expert's), |vx − 1|, the mean base height and the fall rate, and across the data's skills the two
spreads `doi eval` reports for the DOI skills: the mean pairwise ψ distance and the std of the skills' mean base
heights (95 % bootstrap intervals). A skill imitates rows of D_O, so these are a yardstick for how far the DOI skills
can spread on this data: skills that mix the data's behaviours spread less than the behaviours themselves.
JSON written atomically.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

from doi_jax.errors import UserError  # noqa: E402
from doi_jax.fileio import write_json  # noqa: E402


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--run", required=True, help="run folder written by doi train (for π_E)")
  ap.add_argument("--data", required=True, help="its dataset folder (DATA/training holds the DOMINO checkpoints)")
  ap.add_argument("--data-policies", type=int, default=-1, metavar="ITER",
                  help="checkpoint iteration of the data's DOMINO policies; negative counts from the last")
  ap.add_argument("--episodes", type=int, default=64)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples for the spreads' intervals")
  ap.add_argument("--out", default="data_policy_spread.json")
  args = ap.parse_args(argv)
  try:
    return spread(args)
  except UserError as e:
    print(f"data_policy_spread: {e}", file=sys.stderr)
    return 2


def spread(args) -> int:
  import jax
  from doi_jax import evaluate, train
  from doi_jax.dataset import load_offline
  from doi_jax.evaluation.summaries import data_expert_return, summarise_online
  from obstacle_geometry import beside_expert, data_policies

  if args.episodes < 2:
    raise UserError(f"--episodes must be ≥ 2 (the intervals resample episodes), got {args.episodes}")
  if args.bootstrap < 1:
    raise UserError(f"--bootstrap must be ≥ 1, got {args.bootstrap}")
  trained = train.load_run(args.run)
  data_dir = Path(args.data)
  off = load_offline(data_dir / "offline.hdf5")
  env_name = str(off.attrs.get("env", "solo12_locomotion"))  # the env the data was collected in
  settings = evaluate.env_settings(off, data_dir, env_name)
  b = args.episodes
  apply, z, it = data_policies(off, data_dir, args.data_policies, b)
  p = z + 1  # the data's skills, then π_E
  act = beside_expert(apply, trained.expert_apply, z, b)

  t0 = time.time()
  env = evaluate.make_env(env_name, settings, 0)
  roll = evaluate.make_rollout(env, act, p, b, int(env.config.episode_length), 0.99)
  res = jax.device_get(roll(jax.random.PRNGKey(args.seed)))
  res = {k: v for k, v in res.items() if k != "qpos"}
  data_expert = data_expert_return(off)
  on = summarise_online(res, 1, z, data_expert, args.bootstrap, args.seed)
  print(f"data checkpoint {it}'s {z} skills and π_E, {b} episodes each ({time.time() - t0:.0f} s); "
        + (f"data expert return {data_expert['mean']:.1f}" if data_expert else "no data expert episodes"))
  rows = [(f"data skill {k}", s) for k, s in enumerate(on["skills"][0])] + [("SMODICE expert", on["expert"])]
  table = []
  for name, s in rows:
    pct = 100.0 * s["return"]["mean"] / data_expert["mean"] if data_expert else float("nan")
    row = {"policy": name, "return": s["return"]["mean"], "return_pct_data_expert": pct,
           "vel_err": s["vel_err"]["mean"], "base_height": s["base_height"]["mean"], "fall_rate": s["fall_rate"]["mean"]}
    table.append(row)
    print(f"  {name:16s} return {row['return']:7.1f} ({pct:5.1f} %)  |vx − 1| {row['vel_err']:.3f} m/s  "
          f"base height {row['base_height']:.4f} m  falls {row['fall_rate']:.0%}")
  sr, hs = on["sr_distance"][0], on["base_height_std"][0]
  print(f"  across the data's skills: ψ distance {sr['value']:.3f} [{sr['ci95'][0]:.3f}, {sr['ci95'][1]:.3f}], "
        f"base-height spread {1000 * hs['value']:.1f} mm [{1000 * hs['ci95'][0]:.1f}, {1000 * hs['ci95'][1]:.1f}]")
  write_json(Path(args.out), {"run": str(args.run), "data": str(args.data), "data_policies": it, "episodes": b,
                              "seed": args.seed, "data_expert_return": data_expert, "rows": table,
                              "sr_distance": sr, "base_height_std": hs})
  return 0


if __name__ == "__main__":
  sys.exit(main())
