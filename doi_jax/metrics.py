"""Evaluation metrics as pure functions (the quantities of the paper's Figs. 2–4).

Array helpers for rollouts (`alive_mask`, `successor_representation`, `episode_means`) are written with
`jax.numpy` so they run inside the jitted Monte Carlo rollout and equally on numpy input. Statistics
(confidence intervals, seed aggregation) are numpy/scipy and run on the host.

Shapes: time is the leading axis of rollout arrays, `[T, ...]`; skills are `Z`, episodes `B`, ε values `E`,
dataset rows `N`, features `F`.
"""

from __future__ import annotations

import itertools
from typing import Callable, Sequence

import jax.numpy as jnp
import numpy as np
from scipy import stats


# ---------------------------------------------------------------------------------------------
# Rollout quantities (jnp; jit-able)


def alive_mask(done):
  """`alive[t] = Π_{k<t} (1 − done[k])` for `done [T, ...]`: 1 up to and including the step that ends the episode.

  A rollout without auto-reset keeps stepping after `done`; everything after it is masked out.
  """
  done = jnp.asarray(done, jnp.float32)
  not_done = 1.0 - done
  # Exclusive cumulative product: step t is alive iff no earlier step ended the episode.
  return jnp.concatenate([jnp.ones_like(not_done[:1]), jnp.cumprod(not_done, axis=0)[:-1]], axis=0)


def successor_representation(phi, done, gamma: float):
  """ψ = Σ_t γ^t · alive_t · φ(s_t) for `phi [T, ..., F]`, `done [T, ...]` → `[..., F]` (one episode per index).

  `phi[t]` are the features of s_t (t = 0 is the initial state), `done[t]` ends the episode on the transition
  s_t → s_{t+1}. For constant φ and no termination this is (1 − γ^T)/(1 − γ)·φ. Averaging over episodes gives the
  Monte Carlo estimate of the successor representation ψ_z = E[Σ_t γ^t φ(s_t) | s_0] of the paper's Fig. 3.
  """
  phi = jnp.asarray(phi, jnp.float32)
  alive = alive_mask(done)
  t = jnp.arange(phi.shape[0], dtype=jnp.float32)
  w = (gamma ** t).reshape((-1,) + (1,) * (alive.ndim - 1)) * alive
  return jnp.sum(w[..., None] * phi, axis=0)


def masked_time_mean(x, alive):
  """Mean over the alive steps of `x [T, ...]` (the per-episode mean of a per-step quantity) → `[...]`."""
  alive = jnp.asarray(alive, jnp.float32)
  return jnp.sum(x * alive, axis=0) / jnp.maximum(jnp.sum(alive, axis=0), 1.0)


# ---------------------------------------------------------------------------------------------
# Diversity distances (numpy)


def pairs(n: int) -> list[tuple[int, int]]:
  """All unordered index pairs (i < j) of n items."""
  return list(itertools.combinations(range(n), 2))


def mean_pairwise_l2(x) -> float:
  """Mean over skill pairs i < j of ‖x_i − x_j‖₂ for `x [Z, F]` (Fig. 3a: distance between successor representations)."""
  x = np.asarray(x, np.float64)
  if x.ndim != 2:
    raise ValueError(f"mean_pairwise_l2 expects [Z, F], got shape {x.shape}")
  ps = pairs(x.shape[0])
  if not ps:
    return 0.0
  return float(np.mean([np.linalg.norm(x[i] - x[j]) for i, j in ps]))


def mean_pairwise_l1(eta, chunk: int = 1 << 20) -> float:
  """Mean over skill pairs i < j of E_{D_O}|η_i − η_j| for `eta [Z, N]` (Fig. 2b).

  η_z is one number per transition, so the ℓ1 distance of the two ratio functions under D_O is the mean absolute
  difference over the rows. Chunked over N so a 1M-row dataset needs no [Z, Z, N] temporary.
  """
  eta = np.asarray(eta)
  if eta.ndim != 2:
    raise ValueError(f"mean_pairwise_l1 expects [Z, N], got shape {eta.shape}")
  z, n = eta.shape
  ps = pairs(z)
  if not ps or n == 0:
    return 0.0
  total = np.zeros(len(ps))
  for s in range(0, n, chunk):
    e = eta[:, s:s + chunk].astype(np.float64)
    for k, (i, j) in enumerate(ps):
      total[k] += np.abs(e[i] - e[j]).sum()
  return float(total.mean() / n)


def pairwise_l1_per_epsilon(eta) -> np.ndarray:
  """`eta [E, Z, N]` → `[E]`: mean pairwise E_{D_O}|η_zi − η_zj| for every ε."""
  eta = np.asarray(eta)
  if eta.ndim != 3:
    raise ValueError(f"pairwise_l1_per_epsilon expects [E, Z, N], got shape {eta.shape}")
  return np.array([mean_pairwise_l1(e) for e in eta])


def ess_share(w) -> np.ndarray:
  """Effective sample size (Σw)² / Σw² of weights w [..., N] over the last axis, as a share of N: 1 for uniform
  weights, 1/N when one row holds all the weight."""
  w = np.asarray(w, np.float64)
  return np.sum(w, axis=-1) ** 2 / np.maximum(np.sum(w * w, axis=-1), 1e-300) / w.shape[-1]


def quantiles(x, qs: Sequence[float] = (0.05, 0.25, 0.5, 0.75, 0.95)) -> dict[str, float]:
  """Summary of a distribution: mean, std, min, max and the given quantiles (keys `q05`, `q50`, …)."""
  x = np.asarray(x, np.float64).ravel()
  out = {"mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()), "max": float(x.max())}
  for q, v in zip(qs, np.quantile(x, qs)):
    out[f"q{int(round(q * 100)):02d}"] = float(v)
  return out


# ---------------------------------------------------------------------------------------------
# Statistics (numpy/scipy)


def mean_ci95(x) -> dict:
  """Mean of samples `x [n]` with a two-sided 95% Student-t confidence interval: {mean, ci95: [lo, hi], n}."""
  x = np.asarray(x, np.float64).ravel()
  n = int(x.size)
  if n == 0:
    return {"mean": float("nan"), "ci95": [float("nan"), float("nan")], "n": 0}
  m = float(x.mean())
  if n == 1:
    return {"mean": m, "ci95": [m, m], "n": 1}
  half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / np.sqrt(n))
  return {"mean": m, "ci95": [m - half, m + half], "n": n}


def rate_ci95(successes, n: int | None = None) -> dict:
  """Success rate of 0/1 samples (or a count out of n) with a 95% Wilson score interval: {mean, ci95, n}.

  Wilson, unlike the normal approximation, stays inside [0, 1] and is sensible at rates of 0 or 1 (falls, obstacle
  successes are often all-or-nothing).
  """
  if n is None:
    s = np.asarray(successes, np.float64).ravel()
    n, k = int(s.size), float(s.sum())
  else:
    k = float(successes)
  if n == 0:
    return {"mean": float("nan"), "ci95": [float("nan"), float("nan")], "n": 0}
  if not k.is_integer() or not 0 <= k <= n:
    raise ValueError(f"rate_ci95 expects 0/1 samples or a count in [0, n]; got {k} out of {n}")
  ci = stats.binomtest(int(k), n).proportion_ci(confidence_level=0.95, method="wilson")
  return {"mean": k / n, "ci95": [float(ci.low), float(ci.high)], "n": n}


def bootstrap_ci95(stat: Callable[[np.ndarray], float], samples, n_boot: int = 200, seed: int = 0) -> dict:
  """Basic-bootstrap 95% interval of `stat(samples)` for `samples [Z, B, ...]`, resampling episodes per skill.

  Used for statistics across skills of per-episode quantities (SR distance, std of base height) that have no
  closed-form interval. Both are biased upwards by episode noise (resampling adds spread between skills), so the
  *basic* interval [2v − q97.5, 2v − q2.5] is used rather than the percentile one, which would sit above v;
  the lower end is clipped at 0 (for the non-negative statistics used here).
  Returns {value, ci95: [lo, hi], n: B}.
  """
  samples = np.asarray(samples, np.float64)
  z, b = samples.shape[:2]
  rng = np.random.default_rng(seed)
  value = float(stat(samples.mean(axis=1)))
  boots = np.empty(n_boot)
  for k in range(n_boot):
    idx = rng.integers(0, b, size=(z, b))
    boots[k] = stat(np.take_along_axis(samples, idx.reshape(idx.shape + (1,) * (samples.ndim - 2)), axis=1)
                    .mean(axis=1))
  q_lo, q_hi = np.quantile(boots, [0.025, 0.975])
  lo, hi = max(0.0, 2 * value - q_hi), 2 * value - q_lo
  # A skewed bootstrap can leave the estimate outside [lo, hi]; an interval always contains its estimate.
  return {"value": value, "ci95": [float(min(lo, value)), float(max(hi, value))], "n": int(b)}


def aggregate_seeds(values) -> dict:
  """Across training runs (seeds): `values [S, ...]` → {mean, std (ddof 1, 0 for one seed), n, values}."""
  v = np.asarray(values, np.float64)
  s = v.shape[0]
  return {"mean": v.mean(axis=0).tolist(), "std": (v.std(axis=0, ddof=1) if s > 1 else np.zeros(v.shape[1:])).tolist(),
          "n": int(s), "values": v.tolist()}


def episode_returns(rewards, init_mask) -> np.ndarray:
  """Undiscounted return of every episode of a dataset: `rewards [N]`, `init_mask [N]` (episode starts) → `[num_ep]`."""
  rewards = np.asarray(rewards, np.float64).ravel()
  starts = np.flatnonzero(np.asarray(init_mask, bool))
  if rewards.size == 0:
    return np.zeros(0)
  if starts.size == 0 or starts[0] != 0:
    starts = np.concatenate([[0], starts])
  return np.add.reduceat(rewards, starts)
