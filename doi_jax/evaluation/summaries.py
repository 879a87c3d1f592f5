"""The numbers of `doi eval`, computed on the host from arrays: the offline η metrics of a run, the data expert's
return, the online and obstacle summaries of the Monte Carlo's per-episode arrays (95% CIs), and the aggregate across
training runs (seeds)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from doi_jax import metrics
from doi_jax.errors import UserError

if TYPE_CHECKING:
  from doi_jax.evaluation.run import RunResult


PI_CEILING_K = 64  # neighbours of the k-NN Π ceiling in eval.json


def offline_metrics(ratios: dict[str, np.ndarray], offline=None, expert_data=None) -> dict:
  """η summaries per (ε, skill), the expert's, the pairwise ℓ1 per ε, and (when the data labels its behaviours in
  infos/skill) the share of each skill's ratio mass on each data behaviour. With `expert_data` (D_E's states) and
  infos/is_expert, also the Π ceiling of η_E's share on the expert rows (doi_jax/doi/diagnostics.py)."""
  eta, eps = ratios["eta"], ratios["epsilon"]
  out = {
      "epsilon": eps.tolist(),
      "num_rows": int(eta.shape[2]),
      "l1_pairwise": metrics.pairwise_l1_per_epsilon(eta).tolist(),
      "eta_per_skill": [[metrics.quantiles(eta[e, z]) for z in range(eta.shape[1])] for e in range(eta.shape[0])],
      "eta_expert": metrics.quantiles(ratios["eta_expert"]),
      "behaviour_share": None,
  }
  if offline is not None and offline.num_rows == eta.shape[2]:
    shares = []
    for key in ("skill", "checkpoint", "is_expert"):
      if key in offline.infos and offline.infos[key].ndim == 1:
        lab = np.asarray(offline.infos[key]).astype(np.int64)
        labels = np.unique(lab)
        if len(labels) > 64:  # not a categorical label
          continue
        share = np.stack([eta[:, :, lab == b].sum(axis=2) for b in labels], axis=-1) / eta.shape[2]
        expert = np.array([ratios["eta_expert"][lab == b].sum() for b in labels]) / eta.shape[2]
        rows = np.array([np.mean(lab == b) for b in labels])
        shares.append({"by": f"infos/{key}", "labels": labels.tolist(), "share": share.tolist(),
                       "expert_share": expert.tolist(), "row_share": rows.tolist()})
    out["behaviour_share"] = shares or None
    if expert_data is not None and "is_expert" in offline.infos and offline.infos["is_expert"].ndim == 1:
      from doi_jax.doi.diagnostics import expert_row_ceiling, projected
      is_exp = np.asarray(offline.infos["is_expert"]).astype(bool)
      p_off, p_ex = projected(offline, expert_data)
      out["expert_pi_ceiling"] = {
          "k": PI_CEILING_K, "expert_rows_eta_share": float(ratios["eta_expert"][is_exp].sum() / eta.shape[2]),
          "share": expert_row_ceiling(p_off, is_exp, p_ex, k=PI_CEILING_K)}
  return out


def data_expert_return(offline) -> dict | None:
  """Mean undiscounted return of the data's expert episodes (rows with infos/is_expert), with its CI."""
  if offline is None or offline.rewards is None or "is_expert" not in offline.infos:
    return None
  rets = metrics.episode_returns(offline.rewards, offline.init_mask)
  is_exp = np.asarray(offline.infos["is_expert"]).astype(bool)[offline.init_mask]
  if is_exp.shape[0] != rets.shape[0] or not is_exp.any():
    return None
  return metrics.mean_ci95(rets[is_exp])


def summarise_online(res: dict, e_count: int, z_count: int, data_expert: dict | None, bootstrap: int,
                     seed: int) -> dict:
  """Per-skill statistics with 95% CIs from the rollout's per-episode arrays (host side)."""
  res = {k: np.asarray(v) for k, v in res.items()}
  ex = e_count * z_count

  def stats_of(p: int) -> dict:
    return {"return": metrics.mean_ci95(res["return"][p]),
            "episode_length": metrics.mean_ci95(res["length"][p]),
            "vel_err": metrics.mean_ci95(res["vel_err"][p]),
            "base_height": metrics.mean_ci95(res["base_height"][p]),
            "fall_rate": metrics.rate_ci95(res["fell"][p])}

  expert = stats_of(ex)
  exp_ret = expert["return"]["mean"]
  data_ret = data_expert["mean"] if data_expert else None

  def pct(x: dict, ref: float | None) -> dict | None:
    if ref is None or not np.isfinite(ref) or abs(ref) < 1e-12:
      return None
    return {"mean": 100.0 * x["mean"] / ref, "ci95": sorted(100.0 * c / ref for c in x["ci95"]), "n": x["n"]}

  skills, sr_dist, h_std, ret_pct_mean = [], [], [], []
  for e in range(e_count):
    row = []
    for z in range(z_count):
      p = e * z_count + z
      s = stats_of(p)
      s["return_pct_expert"] = pct(s["return"], exp_ret)
      s["return_pct_data_expert"] = pct(s["return"], data_ret)
      s["psi"] = res["psi"][p].mean(axis=0).tolist()
      row.append(s)
    skills.append(row)
    ids = slice(e * z_count, (e + 1) * z_count)
    sr_dist.append(metrics.bootstrap_ci95(metrics.mean_pairwise_l2, res["psi"][ids], bootstrap, seed))
    h_std.append(metrics.bootstrap_ci95(lambda m: float(np.std(m)), res["base_height"][ids], bootstrap, seed))
    ret_pct_mean.append(float(np.mean([r["return_pct_expert"]["mean"] if r["return_pct_expert"] else np.nan
                                       for r in row])))
  expert["psi"] = res["psi"][ex].mean(axis=0).tolist()
  return {"episodes": int(res["return"].shape[1]), "expert": expert, "data_expert_return": data_expert,
          "skills": skills, "sr_distance": sr_dist, "base_height_std": h_std, "return_pct_expert_mean": ret_pct_mean}


def summarise_obstacle(res: dict, e_count: int, z_count: int, threshold: float) -> dict:
  succ = np.asarray(res["success"])
  ex = e_count * z_count
  skills = [[metrics.rate_ci95(succ[e * z_count + z]) for z in range(z_count)] for e in range(e_count)]
  robust = [[e, z] for e in range(e_count) for z in range(z_count) if skills[e][z]["mean"] >= threshold]
  return {"expert": metrics.rate_ci95(succ[ex]), "skills": skills, "robust": robust,
          "episodes": int(succ.shape[1])}


SEED_KEYS = ("l1_pairwise", "sr_distance", "return_pct_expert_mean", "base_height_std")


def per_entry_curves(r: RunResult) -> dict[str, np.ndarray]:
  """The four per-sweep-entry curves of one run (Figs. 2b, 3a, 3b) as arrays [E] (absent ones omitted)."""
  s = r.summary
  out = {"l1_pairwise": np.asarray(s["offline"]["l1_pairwise"])}
  if s["online"]:
    on = s["online"]
    out["sr_distance"] = np.asarray([x["value"] for x in on["sr_distance"]])
    out["return_pct_expert_mean"] = np.asarray(on["return_pct_expert_mean"])
    out["base_height_std"] = np.asarray([x["value"] for x in on["base_height_std"]])
  return out


def aggregate(results: list[RunResult]) -> dict:
  """Mean and std across training runs (seeds) of the per-entry curves; the runs must share the sweep."""
  v0 = results[0].summary["sweep"]
  for r in results[1:]:
    v = r.summary["sweep"]
    if v["axis"] != v0["axis"] or not np.allclose(v["values"], v0["values"]):
      raise UserError(f"seed run {r.path} sweeps {v['axis']} = {v['values']} but {results[0].path} sweeps "
                      f"{v0['axis']} = {v0['values']}: seeds must share the sweep")
    if r.summary["num_skills"] != results[0].summary["num_skills"]:
      raise UserError(f"seed run {r.path} has {r.summary['num_skills']} skills, {results[0].path} "
                      f"{results[0].summary['num_skills']}")
  curves = [per_entry_curves(r) for r in results]
  out: dict[str, Any] = {"runs": [str(r.path) for r in results], "axis": v0["axis"], "values": v0["values"]}
  for k in SEED_KEYS:
    if all(k in c for c in curves):
      out[k] = metrics.aggregate_seeds([c[k] for c in curves])
  return out


def json_clean(x: Any) -> Any:
  """NaN/inf → None, so eval.json is strict JSON."""
  if isinstance(x, float):
    return x if np.isfinite(x) else None
  if isinstance(x, dict):
    return {k: json_clean(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [json_clean(v) for v in x]
  if isinstance(x, np.ndarray):
    return json_clean(x.tolist())
  if isinstance(x, np.generic):
    return json_clean(x.item())
  return x
