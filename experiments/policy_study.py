"""Why the SMODICE expert π_E walks or stands: weighted-BC variants trained on one dataset and run in MJX.

    python experiments/policy_study.py --data data/default --config default --out study.json
    python experiments/policy_study.py --data data/paper --config paper --variants eta expert_rows \
        last_checkpoint --episodes 64

Each *variant* is a set of BC weights over D_O (plus, optionally, a pre-compute setting and an
observation mask); every variant's policy is trained with the config's `expert_policy_steps`
(× `--bc-steps-scale`) of weighted BC — all variants at once (vmapped, common batches) — and
rolled out in the data's env (deterministic actions, and sampled with `--sampled`). Printed and
written (JSON, atomically) per variant: mean |vx − 1| (envs with a velocity command; null otherwise),
return and its % of the data expert's return (same env settings), the D4RL normalised score (data with
reference returns, e.g. `doi collect --env halfcheetah`), fall rate; per weighting: the effective sample size (Σw)²/Σw² as a
share of the rows, and the weight share of each `infos/checkpoint` group on all rows, on rows
with t = 0, on rows with t < 10 and on every row at the rest state (observation within the cloud of
the episode starts, any t): who is imitated at the rest state every episode starts in.

Variants (any subset, in order):
  eta                η_E of the config's pre-compute (classifier → V_E → η_E; λ_gp 0 unless the config says; eta_gp10 is SMODICE's)
  eta_gpW            η_E with the classifier's gradient-penalty weight λ_gp = W (e.g. eta_gp0)
  eta_vX             η_E with X × expert_value_steps (e.g. eta_v5)
  eta_late           η_E with zero weight on the checkpoints before the last two
  eta_kK             η_E with the expert reward scaled, R_E = K·logit (e.g. eta_k8)
  eta_gapG           η_E with --expert-reward-gap G (κ set so R_E on D_E exceeds R_E at the starts by G nats)
                     (modifiers combine in this order: eta_gp0_k4_v5_late, eta_gap8_late)
  expert_rows        oracle: weight on infos/is_expert rows only (plain BC on the data's expert)
  last_checkpoint    oracle: weight on the last checkpoint's rows only (all its skills)
  uniform            plain BC on all of D_O
  run:E:S            the final η_z of sweep entry E, skill S of a trained run (--run DIR, its ratios.npz): what a
                     skill's policy does with as many BC steps as π_E gets (e.g. run:1:0 = second ε, skill 0)
  NAME+noprev        NAME with the previous action masked in the observation (train and rollout)
  NAME+clipC         NAME's weights (mean 1 over D_O) clipped at C, then renormalised (e.g. eta+clip20)
  NAME+resample      BC on rows drawn with probability ∝ NAME's weights, unweighted (the same objective in
                     expectation, without the variance of a few heavy rows per batch); modifiers combine (a+b)

Any other option is a DOI config override of --config (as `doi train` takes them), e.g.
`--policy-hidden 256 256 --batch-size 512`: one setting changed at a time against the same baseline.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doi_jax.errors import UserError  # noqa: E402
from doi_jax.fileio import write_json  # noqa: E402
from doi_jax.metrics import ess_share  # noqa: E402

DEFAULT_VARIANTS = ("eta", "eta_gp10", "eta_late", "expert_rows", "last_checkpoint", "uniform",
                    "expert_rows+noprev")
_ETA = re.compile(r"^eta(?:_gp(?P<gp>[0-9.]+))?(?:_k(?P<k>[0-9.]+))?(?:_gap(?P<gap>[0-9.]+))?"
                  r"(?:_v(?P<v>[0-9.]+))?(?P<late>_late)?$")


def parse_variant(name: str) -> dict:
  """'eta_gp0+noprev' -> {'name', 'weights': 'eta'|'expert_rows'|..., 'gp', 'vscale', 'late', 'noprev'}."""
  base, *flags = name.split("+")
  out = {"name": name, "noprev": False, "clip": None, "resample": False, "gp": None, "k": None, "gap": None,
         "vscale": 1.0, "late": False}
  for flag in flags:
    clip = re.fullmatch(r"clip([0-9.]+)", flag)
    if flag in ("noprev", "resample"):
      out[flag] = True
    elif clip and float(clip[1]) > 0:
      out["clip"] = float(clip[1])
    else:
      raise UserError(f"--variants {name}: unknown modifier {flag!r} (known: noprev, resample, clipC with C > 0)")
  m = _ETA.match(base)
  if m:
    out["weights"] = "eta"
    out["gp"] = None if m["gp"] is None else float(m["gp"])
    out["vscale"] = 1.0 if m["v"] is None else float(m["v"])
    out["k"] = None if m["k"] is None else float(m["k"])
    out["gap"] = None if m["gap"] is None else float(m["gap"])
    out["late"] = m["late"] is not None
  elif base in ("expert_rows", "last_checkpoint", "uniform"):
    out["weights"] = base
  elif re.fullmatch(r"run:\d+:\d+", base):
    out["weights"] = "run"
    out["entry"], out["skill"] = (int(x) for x in base.split(":")[1:])
  else:
    raise UserError(f"--variants {name}: unknown variant (see --help)")
  return out


def episode_steps(init_mask: np.ndarray) -> np.ndarray:
  """Step index t of every row within its episode (0 at each episode start)."""
  n = init_mask.shape[0]
  last_start = np.maximum.accumulate(np.where(init_mask, np.arange(n), 0))
  return np.arange(n) - last_start


def rest_rows(obs: np.ndarray, t: np.ndarray, quantile: float = 0.95) -> np.ndarray:
  """Rows whose observation lies in the cloud of the episode starts: standardised distance to the mean start
  observation within the `quantile` of the starts' own distances (any t: BC pools them all at the rest state)."""
  x = (obs - obs.mean(0)) / (obs.std(0) + 1e-6)
  start = x[t == 0].mean(0)
  d = np.linalg.norm(x - start, axis=1)
  return d <= np.quantile(d[t == 0], quantile)


def weight_report(w: np.ndarray, ckpt: np.ndarray | None, t: np.ndarray, at_rest: np.ndarray | None = None) -> dict:
  """ESS share and the weight share of each checkpoint on all rows, t = 0, t < 10 and rows at the rest state."""
  w = np.asarray(w, np.float64)
  out = {"ess_share": float(ess_share(w))}
  if at_rest is not None:
    out["rest_rows_share"] = float(at_rest.mean())
  if ckpt is not None:
    groups = [("all", np.ones_like(t, bool)), ("t0", t == 0), ("t_lt_10", t < 10)]
    groups += [("at_rest", at_rest)] if at_rest is not None else []
    for label, rows in groups:
      tot = w[rows].sum()
      out[f"checkpoint_share_{label}"] = {int(c): float(w[rows & (ckpt == c)].sum() / tot)
                                          for c in np.unique(ckpt)}
  return out


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                               allow_abbrev=False)  # `--variant` is a DOI config override, not `--variants`
  ap.add_argument("--data", required=True, help="dataset folder (offline.hdf5, expert.hdf5) made by doi collect")
  ap.add_argument("--config", default="default", help="DOI config whose pre-compute and BC settings are used")
  ap.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS))
  ap.add_argument("--episodes", type=int, default=32, help="Monte Carlo episodes per variant")
  ap.add_argument("--bc-steps-scale", type=float, default=1.0, help="× the config's expert_policy_steps")
  ap.add_argument("--sampled", action="store_true", help="also roll out with sampled (not mean) actions")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--projection", default=None, metavar="i,j,k",
                  help="observation columns of Π(s), what the state classifier sees (default: the data's attribute)")
  ap.add_argument("--run", default=None, help="a `doi train` run folder, for the run:E:S variants")
  ap.add_argument("--out", default="policy_study.json")
  args, overrides = ap.parse_known_args(argv)
  args.overrides = overrides  # any DOI config field, e.g. --policy-hidden 256 256 --batch-size 512
  try:
    if args.episodes < 1:
      raise UserError(f"--episodes must be ≥ 1, got {args.episodes}")
    if not args.bc_steps_scale > 0:
      raise UserError(f"--bc-steps-scale must be > 0, got {args.bc_steps_scale}")
    variants = [parse_variant(v) for v in args.variants]
    return study(args, variants)
  except UserError as e:
    print(f"policy_study: {e}", file=sys.stderr)
    return 2


def study(args, variants) -> int:
  import jax
  import jax.numpy as jnp
  from doi_jax import configs, evaluate
  from doi_jax.dataset import load_pair
  from doi_jax.evaluation.inputs import reference_returns
  from doi_jax.evaluation.summaries import normalized_score
  from doi_jax.metrics import mean_ci95
  from doi_jax.doi.config import NAMED
  from doi_jax.doi.networks import tanh_gaussian_sample
  from doi_jax.doi.trainer import Normalizer, Trainer, draw_rows, make_mesh, put_data

  data_dir = Path(args.data)
  off, ex = load_pair(data_dir)
  if args.projection is not None:  # the classifier's Π(s), as `doi train --projection` sets it
    from doi_jax.train import with_projection
    off = with_projection(off, args.projection)
  infos = off.infos
  is_exp = np.asarray(infos["is_expert"]).astype(bool) if "is_expert" in infos else None
  ckpt = np.asarray(infos["checkpoint"]).astype(np.int64) if "checkpoint" in infos else None
  for v in variants:
    if v["weights"] == "expert_rows" and (is_exp is None or not is_exp.any()):
      raise UserError(f"--variants {v['name']}: {data_dir}/offline.hdf5 marks no infos/is_expert rows")
    if (v["weights"] == "last_checkpoint" or v["late"]) and ckpt is None:
      raise UserError(f"--variants {v['name']}: {data_dir}/offline.hdf5 has no infos/checkpoint")
  run_eta = None
  if any(v["weights"] == "run" for v in variants):
    if args.run is None:
      raise UserError("--variants run:E:S needs --run DIR (a `doi train` run folder)")
    path = Path(args.run) / "ratios.npz"
    if not path.is_file():
      raise UserError(f"--run {args.run}: no ratios.npz there (is it a finished `doi train` run?)")
    run_eta = np.load(path)["eta"]  # [entries, skills, rows]
    if run_eta.shape[-1] != off.num_rows:
      raise UserError(f"--run {args.run}: {path} has ratios for {run_eta.shape[-1]} rows, "
                      f"{data_dir}/offline.hdf5 has {off.num_rows}")
    for v in variants:
      if v["weights"] == "run" and not (v["entry"] < run_eta.shape[0] and v["skill"] < run_eta.shape[1]):
        raise UserError(f"--variants {v['name']}: {path} has {run_eta.shape[0]} sweep entries × "
                        f"{run_eta.shape[1]} skills")
  base = configs.pick(NAMED, args.config)
  if args.overrides:
    base = configs.override(base, args.overrides, prog="policy_study.py (DOI config overrides)")
    base.validate()
  jax.config.update("jax_default_matmul_precision", base.matmul_precision)
  mesh = make_mesh()
  norm = Normalizer.fit(off.observations)
  data = put_data(off, ex, off.projection, norm, mesh)
  t_row = episode_steps(np.asarray(off.init_mask, bool))
  at_rest = rest_rows(np.asarray(off.observations, np.float64), t_row)
  results = {"data": str(data_dir), "config": args.config, "overrides": args.overrides, "rows": int(off.num_rows),
             "projection": [int(i) for i in off.projection],
             "episodes": args.episodes, "variants": []}

  # --- weights: one pre-compute per distinct (λ_gp, V_E steps) setting --------------------------------------
  eta_cache: dict[tuple, np.ndarray] = {}

  def eta_of(gp, vscale, k=None, gap=None):
    key = (gp, vscale, k, gap)
    if key not in eta_cache:
      cfg = dataclasses.replace(base, gp_weight=base.gp_weight if gp is None else gp, seed=args.seed,
                                expert_reward_scale=base.expert_reward_scale if k is None else k,
                                expert_reward_gap=base.expert_reward_gap if gap is None else gap,
                                expert_value_steps=max(1, int(round(base.expert_value_steps * vscale))),
                                expert_policy_steps=1)
      tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
      t0 = time.time()
      _, _, log_eta = jax.jit(tr.precompute)(jax.random.PRNGKey(args.seed), data)
      eta_cache[key] = np.exp(np.asarray(log_eta, np.float64))
      print(f"pre-compute λ_gp {cfg.gp_weight:g}, κ {cfg.expert_reward_scale:g}, gap {cfg.expert_reward_gap:g}, "
            f"V_E steps {cfg.expert_value_steps}: {time.time() - t0:.0f} s", flush=True)
    return eta_cache[key]

  last_two = np.unique(ckpt)[-2:] if ckpt is not None else None
  weights = []
  for v in variants:
    if v["weights"] == "eta":
      w = eta_of(v["gp"], v["vscale"], v["k"], v["gap"]).copy()
      if v["late"]:
        w = w * np.isin(ckpt, last_two)
    elif v["weights"] == "expert_rows":
      w = is_exp.astype(np.float64)
    elif v["weights"] == "last_checkpoint":
      w = (ckpt == ckpt.max()).astype(np.float64)
    elif v["weights"] == "run":
      w = np.asarray(run_eta[v["entry"], v["skill"]], np.float64)
    else:
      w = np.ones(off.num_rows)
    w = w / w.mean()  # mean 1 over D_O, as η
    if v["clip"] is not None:
      w = np.minimum(w, v["clip"])
      w = w / w.mean()
    weights.append(w)
    v["weight_report"] = weight_report(w, ckpt, t_row, at_rest)

  # --- weighted BC of every variant at once ---------------------------------------------------------------
  steps = max(1, int(round(base.expert_policy_steps * args.bc_steps_scale)))
  cfg = dataclasses.replace(base, seed=args.seed)
  tr = Trainer(cfg, off.obs_dim, off.act_dim, len(off.projection), off.num_rows, mesh)
  prev = np.zeros(off.obs_dim, np.float32)
  if off.obs_dim == 48:  # Solo12: the previous action is observed
    from envs.solo12.constants import OBS_SLICES
    prev[OBS_SLICES["last_action"]] = 1.0
  masks = jnp.asarray(np.stack([1.0 - prev if v["noprev"] else np.ones_like(prev) for v in variants]))
  w_all = jnp.asarray(np.stack(weights), jnp.float32)                                # [V, N]
  init = tr.init_expert(jax.random.PRNGKey(args.seed)).policy
  step = tr.steps["policy"]

  resample = jnp.asarray([v["resample"] for v in variants])
  cdf_all = jnp.cumsum(w_all / jnp.max(w_all, axis=1, keepdims=True), axis=1)       # [V, N]

  def train_all(key):
    def body(learners, k):
      i = tr.sample(k, tr.num_rows, cfg.batch_size)  # as before resampling existed: earlier studies' batches

      def one(l, m, w, cdf, rs):
        j = jnp.where(rs, draw_rows(jax.random.fold_in(k, 1), cdf, (cfg.batch_size,)), i)
        l, met = step(l, {"obs": data.obs[j] * m, "actions": data.actions[j],
                          "weights": jnp.where(rs, 1.0, w[j])[None]}, k)
        return l, met["loss"]
      return jax.vmap(one)(learners, masks, w_all, cdf_all, resample)
    learners = jax.tree.map(lambda x: jnp.broadcast_to(x, (len(variants),) + x.shape), init)
    learners, loss = jax.lax.scan(body, learners, jax.random.split(key, steps))
    return learners, loss

  t0 = time.time()
  learners, loss = jax.jit(train_all)(jax.random.PRNGKey(args.seed + 1))
  loss = np.asarray(loss)
  print(f"weighted BC: {len(variants)} variants × {steps} steps in {time.time() - t0:.0f} s", flush=True)

  # --- rollouts -------------------------------------------------------------------------------------------
  env_name = off.env_name or evaluate.DEFAULT_ENV
  settings = evaluate.env_settings(off, data_dir, env_name)  # only the fields this env takes (D4RL: no command)
  env = evaluate.make_env(env_name, settings, 0)
  num_steps = int(getattr(env.config, "episode_length", 250))
  b, p = args.episodes, len(variants)
  mean_j, std_j = jnp.asarray(norm.mean), jnp.asarray(norm.std)
  net = tr.policy_net

  def act_fn(sampled):
    def act(obs, key):
      o = ((obs - mean_j) / std_j).reshape(p, b, -1) * masks[:, None]
      m, s = jax.vmap(lambda prm, x: net.apply(prm, x, jnp.ones(x.shape[:-1] + (1,), x.dtype)))(
          learners.params, o)
      return tanh_gaussian_sample(m, s, key if sampled else None).reshape(p * b, -1)
    return act

  data_ret = evaluate.data_expert_return(off)
  ref = data_ret["mean"] if data_ret else None
  scores = reference_returns(off, data_dir)  # D4RL data: the normalised score's random and expert returns
  modes = ["mean"] + (["sampled"] if args.sampled else [])
  for mode in modes:
    t0 = time.time()
    roll = evaluate.make_rollout(env, act_fn(mode == "sampled"), p, b, num_steps, 0.99)
    res = jax.device_get(roll(jax.random.PRNGKey(args.seed)))
    print(f"rollouts ({mode} actions): {p} variants × {b} episodes × {num_steps} steps in {time.time() - t0:.0f} s",
          flush=True)
    for j, v in enumerate(variants):
      # vel_err exists only for envs with a velocity command (Solo12); a D4RL env has none
      r = {k: float(np.mean(res[k][j])) if k in res else None for k in ("return", "vel_err", "fell", "length")}
      r["return_pct_data_expert"] = None if not ref else 100.0 * r["return"] / ref
      score = normalized_score(mean_ci95(res["return"][j]), scores)  # None without reference returns
      r["normalised_score"] = None if score is None else score["mean"]
      v.setdefault("online", {})[mode] = r
  print(f"\ndata expert return: {ref if ref is None else round(ref, 1)}" + (
      f"; normalised score = 100 (R - {scores['random']:.1f}) / ({scores['expert']:.1f} - {scores['random']:.1f})"
      if scores else ""))
  print(f"{'variant':24s} {'ESS':>6s} {'w@t0 last2':>10s} {'w@rest last2':>12s} " + " ".join(
      f"{m + ' |vx-1|':>14s} {m + ' %exp':>12s} {'fall':>5s}" + (f" {m + ' score':>12s}" if scores else "")
      for m in modes))
  for j, v in enumerate(variants):
    wr = v["weight_report"]
    late = (sum(wr["checkpoint_share_t0"].get(int(c), 0.0) for c in last_two)
            if "checkpoint_share_t0" in wr else float("nan"))
    rest = (sum(wr["checkpoint_share_at_rest"].get(int(c), 0.0) for c in last_two)
            if "checkpoint_share_at_rest" in wr else float("nan"))
    line = f"{v['name']:24s} {wr['ess_share']:6.3f} {late:10.3f} {rest:12.3f} "
    for m in modes:
      o = v["online"][m]
      pct = float("nan") if o["return_pct_data_expert"] is None else o["return_pct_data_expert"]
      vel = float("nan") if o["vel_err"] is None else o["vel_err"]
      line += f"{vel:14.3f} {pct:12.1f} {o['fell']:5.2f} "
      if scores:
        line += f"{o['normalised_score']:12.1f} "
    print(line)
    v["bc_loss_first_last"] = [float(loss[0, j]), float(loss[-1, j])]
    results["variants"].append(v)
  results.update(data_expert_return=data_ret, bc_steps=steps, last_two_checkpoints=[int(c) for c in last_two]
                 if last_two is not None else None)
  write_json(Path(args.out), results)
  return 0


if __name__ == "__main__":
  sys.exit(main())
