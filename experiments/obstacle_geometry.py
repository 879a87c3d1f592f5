r"""Can a policy that walks on flat ground pass the obstacle at all? Success against the box's height and width.

    python experiments/obstacle_geometry.py --run runs/default --data data/default \
        --heights 0.05 0.1 0.3 0.6 --widths 0.1 0.3 0.6 --episodes 32 --out obstacle_geometry.json

Runs the trained run's SMODICE expert π_E and its skills at one ε (`--epsilon-index`, default 0) in the
obstacle env for every (height, width) box: success rate (the base passes the box's far edge without a fall),
fall rate, and how far along x episode 0 of each policy got (its final base x; the box's near face is at
`obstacle_distance`).
`--data-policies ITER` runs the dataset's own DOMINO policies of checkpoint iteration ITER (every skill,
deterministic, from DATA/training) in the skills' place: what the behaviours in the data can do at each box, the
most a skill that imitates them can be expected to do.
The same rollouts as `doi eval`'s obstacle test (deterministic actions, the data's env settings), so the table
says whether a failure there is the policy's or the geometry's. JSON written atomically.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from doi_jax.errors import UserError  # noqa: E402
from doi_jax.fileio import write_json  # noqa: E402


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--run", required=True, help="run folder written by doi train")
  ap.add_argument("--data", required=True, help="its dataset folder (for the env settings)")
  ap.add_argument("--heights", type=float, nargs="+", default=[0.05, 0.1, 0.3, 0.6])
  ap.add_argument("--widths", type=float, nargs="+", default=[0.1, 0.3, 0.6])
  ap.add_argument("--epsilon-index", type=int, default=0, help="which sweep entry's skills run beside π_E")
  ap.add_argument("--data-policies", type=int, default=None, metavar="ITER",
                  help="run the data's DOMINO policies of this checkpoint iteration (DATA/training) instead of the "
                       "skills; -1 = the collection's last checkpoint")
  ap.add_argument("--episodes", type=int, default=32)
  ap.add_argument("--seed", type=int, default=1)
  ap.add_argument("--out", default="obstacle_geometry.json")
  args = ap.parse_args(argv)
  try:
    return probe(args)
  except UserError as e:
    print(f"obstacle_geometry: {e}", file=sys.stderr)
    return 2


def probe(args) -> int:
  import jax
  import jax.numpy as jnp
  from doi_jax import evaluate, train
  from doi_jax.dataset import load_offline

  for opt, values in (("--heights", args.heights), ("--widths", args.widths)):
    bad = [v for v in values if not (np.isfinite(v) and v > 0)]
    if bad:
      raise UserError(f"{opt} must all be finite numbers > 0 m, got {bad[0]}")
  if args.episodes < 1:
    raise UserError(f"--episodes must be ≥ 1, got {args.episodes}")
  trained = train.load_run(args.run)
  if not 0 <= args.epsilon_index < len(trained.epsilons):
    raise UserError(f"--epsilon-index {args.epsilon_index}: the run has {len(trained.epsilons)} sweep entries")
  data_dir = Path(args.data)
  off = load_offline(data_dir / "offline.hdf5")
  settings = evaluate.env_settings(off, data_dir, "solo12_obstacle")
  b = args.episodes
  it = None
  if args.data_policies is None:
    z = trained.num_skills
    skills = jnp.broadcast_to(jnp.arange(z)[:, None], (z, b))
    apply = lambda o: trained.policy_apply(o, args.epsilon_index, skills)
    names = [f"skill {k}" for k in range(z)]
  else:
    apply, z, it = data_policies(off, data_dir, args.data_policies, b)
    names = [f"data ckpt {it} skill {k}" for k in range(z)]
  p = z + 1  # the skills (or the data's policies), then π_E
  act = beside_expert(apply, trained.expert_apply, z, b)
  names = names + ["SMODICE expert"]
  rows = []
  for h in args.heights:
    for w in args.widths:
      t0 = time.time()
      env = evaluate.make_env("solo12_obstacle", settings, 0, obstacle_height=h, obstacle_width=w)  # as doi eval
      num_steps = int(env.config.episode_length)
      # the rollout's summaries; its qpos trace (episode 0 of each policy) gives the final base x
      roll = evaluate.make_rollout(env, act, p, b, num_steps, 0.99)
      res = jax.device_get(roll(jax.random.PRNGKey(args.seed)))
      succ = np.asarray(res["success"]).reshape(p, b)
      fell = np.asarray(res["fell"]).reshape(p, b)
      x_end = np.asarray(res["qpos"])[:, -1, 0]  # episode 0 of each policy
      for j, name in enumerate(names):
        rows.append({"height": h, "width": w, "policy": name, "success": float(succ[j].mean()),
                     "fell": float(fell[j].mean()), "final_x_episode0": float(x_end[j])})
      print(f"box {h:g} m high × {w:g} m wide: π_E success {succ[-1].mean():.0%}, "
            + ("skills " if args.data_policies is None else f"data checkpoint {it}'s skills ")
            + " ".join(f"{s:.0%}" for s in succ[:-1].mean(-1)) + f" ({time.time() - t0:.0f} s)", flush=True)
  cfg = env.config
  eps = None if it is not None else float(trained.epsilons[args.epsilon_index])  # the data's policies: no ε
  write_json(Path(args.out), {"run": str(args.run), "epsilon": eps,
                              "data_policies": it,
                              "episodes": b, "obstacle_distance": cfg.obstacle_distance,
                              "obstacle_depth": cfg.obstacle_depth, "rows": rows})
  return 0


def beside_expert(apply, expert_apply, count: int, episodes: int):
  """The rollout's actor `act(obs [(count + 1)·episodes, D], key) -> actions` for `count` policies side by side
  (`apply(obs [count, episodes, D]) -> [count, episodes, A]`) and π_E last (`expert_apply(obs [episodes, D])`)."""
  import jax.numpy as jnp

  def act(obs, key=None):
    o = obs.reshape((count + 1, episodes) + obs.shape[1:])
    a = apply(o[:-1])
    return jnp.concatenate([a.reshape((-1,) + a.shape[2:]), expert_apply(o[-1])], axis=0)
  return act


def data_policies(off, data_dir: Path, iteration: int, episodes: int):
  """`(apply(obs [Z, B, D]) -> actions [Z, B, A], Z, iteration)`: the deterministic actions of every skill of the
  data's DOMINO checkpoint `iteration` (negative: counted from the collection's last), loaded from DATA/training with the networks the data's collection config names."""
  import json

  import jax
  import jax.numpy as jnp
  from doi_jax import configs
  from doi_jax.domino import trainer as domino
  from doi_jax.domino.config import CollectConfig

  if "config" not in off.attrs:
    raise UserError(f"--data-policies: {data_dir}/offline.hdf5 has no 'config' attribute (not written by doi collect)")
  cfg = configs.from_dict(CollectConfig, json.loads(off.attrs["config"]))
  training = data_dir / "training"
  if not (training / "policies").is_dir():
    raise UserError(f"--data-policies: {training}/policies does not exist (the DOMINO checkpoints of the data)")
  iters = list(cfg.domino.checkpoint_iters)
  if iteration not in iters and not -len(iters) <= iteration < 0:
    raise UserError(f"--data-policies {iteration}: the collection has {len(iters)} checkpoints, of iterations "
                    f"{iters} (or count from the last: -1 … -{len(iters)})")
  iteration = iters[iteration] if iteration < 0 else iteration
  tr = domino.Trainer(domino.make_env(cfg.env, cfg.command, cfg.episode_length), cfg.domino)
  (pol,) = domino.load_policies(tr, training, [iteration])
  z = cfg.domino.num_skills
  skills = jnp.broadcast_to(jnp.arange(z)[:, None], (z, episodes))
  act = jax.vmap(lambda o, s: tr.policy.act(pol["actor"], pol["normalizer"], o, s))
  return (lambda obs: act(obs, skills)), z, iteration


if __name__ == "__main__":
  sys.exit(main())
