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
