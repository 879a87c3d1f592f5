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
  """η summaries per (ε, skill), the expert's, the pairwise ℓ1 per ε, each η's effective sample size as a share of
  the rows (what its weighted BC really trains on), and (when the data labels its behaviours in
  infos/skill) the share of each skill's ratio mass on each data behaviour. With `expert_data` (D_E's states) and
  infos/is_expert, also the Π ceiling of η_E's share on the expert rows (doi_jax/doi/diagnostics.py)."""
  eta, eps = ratios["eta"], ratios["epsilon"]
  out = {
      "epsilon": eps.tolist(),
      "num_rows": int(eta.shape[2]),
      "l1_pairwise": metrics.pairwise_l1_per_epsilon(eta).tolist(),
      "eta_per_skill": [[metrics.quantiles(eta[e, z]) for z in range(eta.shape[1])] for e in range(eta.shape[0])],
      "eta_expert": metrics.quantiles(ratios["eta_expert"]),
      "ess_share": metrics.ess_share(eta).tolist(),
      "eta_expert_ess_share": float(metrics.ess_share(ratios["eta_expert"])),
      "behaviour_share": None,
  }
  if offline is not None and offline.num_rows == eta.shape[2]:
    shares = []
    for key in ("skill", "checkpoint", "is_expert", "source"):
      if key in offline.infos and offline.infos[key].ndim == 1:
        by = label_rows(offline.infos[key])
        if by is None:  # not a categorical label
          continue
        labels, masks = by
        share = np.stack([eta[:, :, m].sum(axis=2) for m in masks], axis=-1) / eta.shape[2]
        expert = np.array([ratios["eta_expert"][m].sum() for m in masks]) / eta.shape[2]
        rows = np.array([np.mean(m) for m in masks])
        shares.append({"by": f"infos/{key}", "labels": labels, "share": share.tolist(),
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


MAX_LABELS = 64  # more distinct values than this: not a categorical label (no share table)


def label_rows(values: np.ndarray) -> tuple[list, list[np.ndarray]] | None:
  """(labels, a row mask per label) of a per-row label array (infos/skill, /source, ...), None if it has more than
  MAX_LABELS distinct values or is no label (a complex or structured dtype). The labels are JSON-ready: ints for
  integer, boolean and integral float labels, floats for other numbers, strings for strings and bytes (decoded);
  NaN rows are the label "nan"."""
  values = np.asarray(values)
  if values.dtype.kind in "SO":  # bytes (h5py's fixed or variable-length strings) or objects: by their text
    values = np.array([x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x) for x in values.tolist()])
  labels, masks = [], []
  if values.dtype.kind == "f":
    nan = np.isnan(values)
    finite = values[~nan]
    integral = bool(np.all(finite == np.round(finite)))
    uniq = np.unique(finite)
    if uniq.size + bool(nan.any()) > MAX_LABELS:
      return None
    for u in uniq:
      labels.append(int(u) if integral else float(u))
      masks.append(values == u)  # never true on a NaN row
    if nan.any():
      labels.append("nan")
      masks.append(nan)
    return labels, masks
  if values.dtype.kind not in "biuU":
    return None
  uniq = np.unique(values)
  if uniq.size > MAX_LABELS:
    return None
  for u in uniq:
    labels.append(str(u) if values.dtype.kind == "U" else int(u))
    masks.append(values == u)
  return labels, masks


def data_expert_return(offline) -> dict | None:
  """Mean undiscounted return of the data's expert episodes (rows with infos/is_expert), with its CI."""
  if offline is None or offline.rewards is None or "is_expert" not in offline.infos:
    return None
  rets = metrics.episode_returns(offline.rewards, offline.init_mask)
  is_exp = np.asarray(offline.infos["is_expert"]).astype(bool)[offline.init_mask]
  if is_exp.shape[0] != rets.shape[0] or not is_exp.any():
    return None
  return metrics.mean_ci95(rets[is_exp])


def normalized_score(x: dict, reference: dict | None) -> dict | None:
  """D4RL's normalised score 100·(R − R_random)/(R_expert − R_random) of a return summary {mean, ci95, n}."""
  if not reference:
    return None
  lo, span = reference["random"], reference["expert"] - reference["random"]
  f = lambda v: 100.0 * (v - lo) / span
  return {"mean": f(x["mean"]), "ci95": sorted(f(c) for c in x["ci95"]), "n": x["n"]}


def summarise_online(res: dict, e_count: int, z_count: int, data_expert: dict | None, bootstrap: int,
                     seed: int, reference: dict | None = None, behaviour=None) -> dict:
  """Per-skill statistics with 95% CIs from the rollout's per-episode arrays (host side).

  Statistics the rollout could not measure in this env (no φ: no ψ; no command: no velocity error; no base height)
  are left out. `reference` ({random, expert}, `inputs.reference_returns`): each return also as D4RL's normalised
  score. `behaviour` (`evaluation.behaviour.Behaviour`): the env's behaviour statistic, per skill and across skills;
  one with `describe` (every env but Solo12) also writes the descriptors `behaviour`, `reference_returns` (None
  without) and the normalised scores (None without reference returns).
  """
  from doi_jax.evaluation import behaviour as B
  res = {k: np.asarray(v) for k, v in res.items()}
  ex = e_count * z_count
  extended = behaviour is not None and behaviour.describe
  scored = reference is not None or extended
  beh_q = None
  if behaviour is not None:
    beh_q = res.get("behaviour") if behaviour.recorded else res.get(behaviour.info_key)

  def stats_of(p: int) -> dict:
    out = {"return": metrics.mean_ci95(res["return"][p]), "episode_length": metrics.mean_ci95(res["length"][p])}
    for k in ("vel_err", "base_height"):
      if k in res:
        out[k] = metrics.mean_ci95(res[k][p])
    out["fall_rate"] = metrics.rate_ci95(res["fell"][p])
    if scored:
      out["normalized_score"] = normalized_score(out["return"], reference)
    if beh_q is not None and behaviour.per_skill not in out:
      out[behaviour.per_skill] = B.per_skill(behaviour, beh_q[p])
    return out

  expert = stats_of(ex)
  exp_ret = expert["return"]["mean"]
  data_ret = data_expert["mean"] if data_expert else None

  def pct(x: dict, ref: float | None) -> dict | None:
    if ref is None or not np.isfinite(ref) or abs(ref) < 1e-12:
      return None
    return {"mean": 100.0 * x["mean"] / ref, "ci95": sorted(100.0 * c / ref for c in x["ci95"]), "n": x["n"]}

  has_psi, has_height = "psi" in res, "base_height" in res
  skills, sr_dist, h_std, ret_pct_mean, score_mean, beh_across = [], [], [], [], [], []
  for e in range(e_count):
    row = []
    for z in range(z_count):
      p = e * z_count + z
      s = stats_of(p)
      s["return_pct_expert"] = pct(s["return"], exp_ret)
      s["return_pct_data_expert"] = pct(s["return"], data_ret)
      s["psi"] = res["psi"][p].mean(axis=0).tolist() if has_psi else None
      row.append(s)
    skills.append(row)
    ids = slice(e * z_count, (e + 1) * z_count)
    if has_psi:
      sr_dist.append(metrics.bootstrap_ci95(metrics.mean_pairwise_l2, res["psi"][ids], bootstrap, seed))
    if has_height:
      h_std.append(metrics.bootstrap_ci95(lambda m: float(np.std(m)), res["base_height"][ids], bootstrap, seed))
    ret_pct_mean.append(float(np.mean([r["return_pct_expert"]["mean"] if r["return_pct_expert"] else np.nan
                                       for r in row])))
    if reference:
      score_mean.append(float(np.mean([r["normalized_score"]["mean"] for r in row])))
    if beh_q is not None and behaviour.across != "base_height_std":
      beh_across.append(B.across_skills(behaviour, beh_q[ids], bootstrap, seed))
  expert["psi"] = res["psi"][ex].mean(axis=0).tolist() if has_psi else None
  out = {"episodes": int(res["return"].shape[1]), "expert": expert, "data_expert_return": data_expert,
         "skills": skills, "sr_distance": sr_dist if has_psi else None,
         "base_height_std": h_std if has_height else None, "return_pct_expert_mean": ret_pct_mean}
  if scored:
    out["reference_returns"] = reference
    out["normalized_score_mean"] = score_mean if reference else None
  if beh_across:
    out[behaviour.across] = beh_across
  if extended:
    out["behaviour"] = behaviour.descriptor()
  return out


def summarise_obstacle(res: dict, e_count: int, z_count: int, threshold: float) -> dict:
  succ = np.asarray(res["success"])
  ex = e_count * z_count
  skills = [[metrics.rate_ci95(succ[e * z_count + z]) for z in range(z_count)] for e in range(e_count)]
  robust = [[e, z] for e in range(e_count) for z in range(z_count) if skills[e][z]["mean"] >= threshold]
  return {"expert": metrics.rate_ci95(succ[ex]), "skills": skills, "robust": robust,
          "episodes": int(succ.shape[1])}


SEED_KEYS = ("l1_pairwise", "sr_distance", "return_pct_expert_mean", "base_height_std")


def per_entry_curves(r: RunResult) -> dict[str, np.ndarray]:
  """The per-sweep-entry curves of one run as arrays [E] (absent ones omitted): SEED_KEYS (Figs. 2b, 3a, 3b), and
  where the env has them the mean normalised score and its behaviour statistic (`evaluation.behaviour`)."""
  from doi_jax.evaluation import behaviour as B
  s = r.summary
  out = {"l1_pairwise": np.asarray(s["offline"]["l1_pairwise"])}
  on = s["online"]
  if on:
    beh = B.of(s.get("env"))
    for k in ("sr_distance", "base_height_std") + ((beh.across,) if beh else ()):
      if on.get(k) is not None and k not in out:
        out[k] = np.asarray([x["value"] for x in on[k]])
    for k in ("return_pct_expert_mean", "normalized_score_mean"):
      if on.get(k) is not None:
        out[k] = np.asarray(on[k])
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
  extra = sorted(set().union(*curves) - set(SEED_KEYS))
  for k in SEED_KEYS + tuple(extra):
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
