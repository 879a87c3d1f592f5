"""Yardsticks for the SMODICE expert that need no training: k-nearest-neighbour estimates in Π space.

The state classifier can at best learn log d_E(Π)/d_O(Π). How much of η_E's mass *can* land on the
dataset's expert rows then depends on how separable those rows are in Π: if other behaviours
visit the same projected states (e.g. every DOMINO skill of the last checkpoint walks at the
commanded speed), a reward that sees only Π(s) cannot tell them apart. These helpers estimate,
from the data alone,
- `knn_log_ratio`: log d_pos/d_neg at query points (the reward a perfect classifier would give);
- `expert_row_ceiling`: E_{Π ~ d_E}[P(is_expert | Π)] over D_O — the share of η_E's mass on the
  expert rows when η_E = d_E(Π)/d_O(Π) exactly (no dynamics constraint; trajectory consistency
  can move it either way).
Used by `doi eval` (the ceiling, in eval.json and report.md) and experiments/expert_ratio_study.py; CPU/NumPy (scipy's k-d tree), any Π dimension.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def standardize(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
  """x standardised with the mean/std of ref (per column)."""
  ref = np.asarray(ref, np.float64)
  return (np.asarray(x, np.float64) - ref.mean(0)) / (ref.std(0) + 1e-8)


def projected(offline, expert) -> tuple[np.ndarray, np.ndarray]:
  """Π(s) of D_O's and D_E's states (dataset objects with `observations`; `offline.projection`), both
  standardised with D_O's statistics: the space the classifier sees and the k-NN estimates use."""
  p_off = np.asarray(offline.observations)[:, offline.projection]
  return standardize(p_off, p_off), standardize(np.asarray(expert.observations)[:, offline.projection], p_off)


def knn_log_ratio(query: np.ndarray, pos: np.ndarray, neg: np.ndarray, k: int = 64) -> np.ndarray:
  """log d_pos(x)/d_neg(x) at each query row, from the class mix of its k nearest pooled samples.

  With p = the share of pos among the k neighbours, the estimate is
  log(p / (1 − p)) + log(n_neg / n_pos); p is clipped to [1/(2k), 1 − 1/(2k)], so the result
  is finite (bounded by ≈ log 2k + |log n_neg/n_pos|).
  """
  pos, neg, query = (np.asarray(a, np.float64) for a in (pos, neg, query))
  if pos.ndim != 2 or neg.ndim != 2 or query.ndim != 2 or not pos.shape[1] == neg.shape[1] == query.shape[1]:
    raise ValueError(f"knn_log_ratio: want 2-D arrays of one width, got {pos.shape}, {neg.shape}, {query.shape}")
  if k < 1 or k > len(pos) + len(neg):
    raise ValueError(f"knn_log_ratio: k = {k} must be in [1, {len(pos) + len(neg)}]")
  label = np.concatenate([np.ones(len(pos)), np.zeros(len(neg))])
  _, idx = cKDTree(np.concatenate([pos, neg])).query(query, k=k, workers=-1)
  p = label[idx.reshape(len(query), k)].mean(1)
  p = np.clip(p, 0.5 / k, 1 - 0.5 / k)
  return np.log(p) - np.log1p(-p) + np.log(len(neg) / len(pos))


def expert_row_ceiling(proj_offline: np.ndarray, is_expert: np.ndarray, proj_expert: np.ndarray,
                       k: int = 64, max_queries: int = 20000, seed: int = 0) -> float:
  """E_{Π ~ D_E}[share of expert rows among the k nearest D_O rows of Π]: see the module doc."""
  is_expert = np.asarray(is_expert, bool)
  if len(is_expert) != len(proj_offline):
    raise ValueError(f"expert_row_ceiling: {len(is_expert)} labels for {len(proj_offline)} rows")
  q = np.asarray(proj_expert, np.float64)
  if len(q) > max_queries:
    q = q[np.random.default_rng(seed).choice(len(q), max_queries, replace=False)]
  _, idx = cKDTree(np.asarray(proj_offline, np.float64)).query(q, k=min(k, len(is_expert)), workers=-1)
  return float(is_expert[idx.reshape(len(q), -1)].mean())


def start_state_credit(gap: float, walk_share: float = 0.13, episode_length: int = 250, episodes: int = 400,
                       gamma: float = 0.99) -> dict:
  """The KL-regularised optimum on a two-state model of a shared start state.

  Every episode starts at rest R; a share `walk_share` of the episodes go R → W at t = 0 and walk (W → W), the
  others stay at R for all `episode_length` steps. Reward −gap/2 at R, +gap/2 at W. Solves
  d* = argmax E_d[R] − KL(d ‖ d_O) under the Bellman flow constraints (primal, SLSQP) and returns
  {"go_share": π*(go | R) = d*(R, go) / d*(R), "walk_mass": d*(W), "ratios": d*/d_O for (stay, go, walk)}.
  The policy that η-weighted BC fits at R is π*(· | R): a deterministic policy walks off only when go_share > ½.
  """
  from scipy.optimize import minimize
  n_walk = int(round(walk_share * episodes))
  c = np.array([(episodes - n_walk) * episode_length, n_walk, n_walk * (episode_length - 1)], np.float64)
  d_o = c / c.sum()
  r = np.array([-gap / 2, -gap / 2, gap / 2])
  a_eq = np.array([[1.0 - gamma, 1.0, 0.0], [0.0, -gamma, 1.0 - gamma]])  # outflow − γ·inflow of R and W
  b_eq = np.array([1.0 - gamma, 0.0])
  f = lambda d: (-(d @ r - np.sum(d * np.log(d / d_o))), -(r - np.log(d / d_o) - 1.0))
  res = minimize(f, d_o.copy(), jac=True, method="SLSQP", bounds=[(1e-15, 1.0)] * 3,
                 constraints=[{"type": "eq", "fun": lambda d: a_eq @ d - b_eq, "jac": lambda d: a_eq}],
                 options={"ftol": 1e-15, "maxiter": 5000})
  if not res.success:
    raise RuntimeError(f"start_state_credit(gap={gap}): {res.message}")
  d = res.x
  return {"go_share": float(d[1] / (d[0] + d[1])), "walk_mass": float(d[2]), "ratios": (d / d_o).tolist(),
          "row_counts": c.tolist()}
