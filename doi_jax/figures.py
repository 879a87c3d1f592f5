"""The paper's figures, re-made from a trained run (matplotlib, Agg backend, PNG, written atomically).

Every function takes plain arrays, draws one figure and writes it to `path`. Titles and axis labels say what is
plotted in words, so a figure is readable without the paper:
  Fig. 2a  distribution of the ratios η_z over the offline data, per skill (DOI at the largest ε vs ε = 0 / SMODICE†)
  Fig. 2b  mean pairwise ℓ1 distance between skills' ratios, vs ε
  Fig. 3a  mean pairwise ℓ2 distance between skills' successor representations (simulated), vs ε
  Fig. 3b  return as % of the SMODICE expert, and the std over skills of the mean base height, vs ε
  Fig. 4a  σ(μ_z) over training, per ε;  Fig. 4b  φ_z − ε (KL to the expert minus its bound) over training
  Obstacle success table.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from doi_jax.fileio import atomic_path  # noqa: E402

SKILL_COLOURS = plt.get_cmap("tab10")


def save_png(fig, path: str | os.PathLike) -> Path:
  """Writes `fig` to `path` (PNG) under a temporary name, renames it, and closes the figure."""
  path = Path(path)
  with atomic_path(path, suffix=".png") as tmp:
    fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
  plt.close(fig)
  return path


def _yerr(m, lo, hi) -> np.ndarray:
  """Error-bar lengths [2, E] from an interval (never negative, NaN-safe)."""
  m = np.asarray(m, np.float64)
  return np.nan_to_num(np.stack([np.maximum(m - np.asarray(lo, np.float64), 0.0),
                                 np.maximum(np.asarray(hi, np.float64) - m, 0.0)]))


def eps_label(eps: float) -> str:
  """How ε is named in legends: ε = 0 is the skill-conditioned SMODICE† (σ(μ) pinned to 1)."""
  return "ε = 0 (SMODICE†)" if float(eps) == 0.0 else f"DOI, ε = {eps:g}"


def eta_distributions(path, eta_by_panel: Mapping[str, np.ndarray], eta_expert: np.ndarray | None = None,
                      bins: int = 60) -> Path:
  """Fig. 2a. `eta_by_panel`: panel title → η `[Z, N]`; one step histogram of log10 η_z per skill and panel.

  A diverse skill set puts its ratio mass on different transitions, so the per-skill histograms separate; with
  ε = 0 all skills copy the expert and the histograms coincide with η_E (dashed black).
  """
  n = len(eta_by_panel)
  fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 3.8), squeeze=False, sharey=True, layout="constrained")
  all_logs = [np.log10(np.maximum(np.asarray(e, np.float64), 1e-12)) for e in eta_by_panel.values()]
  if eta_expert is not None:
    all_logs.append(np.log10(np.maximum(np.asarray(eta_expert, np.float64), 1e-12))[None])
  lo = min(float(np.quantile(l, 0.001)) for l in all_logs)
  hi = max(float(np.quantile(l, 0.999)) for l in all_logs)
  edges = np.linspace(lo, hi + 1e-9, bins + 1)
  for ax, (title, eta) in zip(axes[0], eta_by_panel.items()):
    log_eta = np.log10(np.maximum(np.asarray(eta, np.float64), 1e-12))
    for z in range(log_eta.shape[0]):
      ax.hist(log_eta[z], bins=edges, histtype="step", density=True, lw=1.5, color=SKILL_COLOURS(z),
              label=f"skill {z}")
    if eta_expert is not None:
      ax.hist(np.log10(np.maximum(eta_expert, 1e-12)), bins=edges, histtype="step", density=True, lw=1.2,
              color="k", ls="--", label="expert η_E")
    ax.set_title(title)
    ax.set_xlabel("log10 η_z(s, a)  (state-action ratio d_z / d_O)")
    ax.grid(alpha=0.3)
  axes[0, 0].set_ylabel("density over offline transitions")
  axes[0, -1].legend(fontsize=8, loc="upper right")
  fig.suptitle("Distribution of the skills' ratios η_z over the offline data D_O")
  return save_png(fig, path)


def _series_axes(ax, xs: np.ndarray, series: Mapping[str, Mapping[str, Sequence[float]]], xlabel: str,
                 ylabel: str, title: str) -> None:
  """One panel of lines over the sweep axis; error bars where a series has "lo"/"hi"."""
  for i, (name, s) in enumerate(series.items()):
    m = np.asarray(s["mean"], np.float64)
    if "lo" in s and "hi" in s:
      ax.errorbar(xs, m, yerr=_yerr(m, np.asarray(s["lo"], np.float64), np.asarray(s["hi"], np.float64)),
                  marker="o", capsize=4, label=name, color=SKILL_COLOURS(i))
    else:
      ax.plot(xs, m, marker="o", label=name, color=SKILL_COLOURS(i))
  ax.set_xlabel(xlabel)
  ax.set_ylabel(ylabel)
  ax.set_title(title)
  ax.set_xticks(xs)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=8)


def versus_epsilon(path, eps: Sequence[float], series: Mapping[str, Mapping[str, Sequence[float]]], ylabel: str,
                   title: str, xlabel: str = "KL bound ε") -> Path:
  """Fig. 2b / 3a (and S1). `series`: label → {"mean": [E], optional "lo"/"hi": [E] (error band or bars)}."""
  fig, ax = plt.subplots(figsize=(5.2, 3.8), layout="constrained")
  _series_axes(ax, np.asarray(eps, np.float64), series, xlabel, ylabel, title)
  return save_png(fig, path)


def panels(path, x: Sequence[float], specs: Sequence[tuple[str, str, Mapping[str, Mapping[str, Sequence[float]]]]],
           xlabel: str, title: str) -> Path:
  """Side-by-side `versus_epsilon` panels sharing the x axis: `specs` = [(ylabel, panel title, series), ...]."""
  fig, axes = plt.subplots(1, len(specs), figsize=(5.2 * len(specs), 3.8), squeeze=False, layout="constrained")
  xs = np.asarray(x, np.float64)
  for ax, (ylabel, ptitle, series) in zip(axes[0], specs):
    _series_axes(ax, xs, series, xlabel, ylabel, ptitle)
  fig.suptitle(title)
  return save_png(fig, path)


def return_and_height_std(path, eps: Sequence[float], return_pct: np.ndarray, height_std: Mapping[str, Sequence],
                          return_pct_spread: np.ndarray | None = None, xlabel: str = "KL bound ε",
                          title_suffix: str = "", diversity_label: str = "std over skills of mean base height (m)",
                          diversity_title: str = "Behavioural diversity (base height)") -> Path:
  """Fig. 3b (and S2). `return_pct [E, Z]`: each skill's return as % of the SMODICE expert (dots), mean over
  skills as a line; `height_std`: {"mean": [E], optional "lo"/"hi"} the behaviour statistic across skills (Solo12:
  the std over skills of the mean base height; `diversity_label` / `diversity_title` name another env's).
  `return_pct_spread [E]`: optional ± spread of the skill-mean across training seeds.
  """
  x = np.asarray(eps, np.float64)
  r = np.asarray(return_pct, np.float64)
  fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.4, 3.8), layout="constrained")
  for z in range(r.shape[1]):
    a1.scatter(x, r[:, z], s=18, color=SKILL_COLOURS(z), label=f"skill {z}", zorder=3)
  mean = r.mean(axis=1)
  if return_pct_spread is not None:
    a1.errorbar(x, mean, yerr=np.asarray(return_pct_spread), color="k", marker="s", capsize=4,
                label="mean over skills (± seed std)")
  else:
    a1.plot(x, mean, color="k", marker="s", label="mean over skills")
  a1.axhline(100.0, color="grey", ls="--", lw=1, label="SMODICE expert = 100%")
  a1.set_xlabel(xlabel)
  a1.set_ylabel("return, % of SMODICE expert")
  a1.set_title("Task performance" + title_suffix)
  a1.set_xticks(x)
  a1.grid(alpha=0.3)
  a1.legend(fontsize=7)
  m = np.asarray(height_std["mean"], np.float64)
  if "lo" in height_std and "hi" in height_std:
    lo, hi = np.asarray(height_std["lo"]), np.asarray(height_std["hi"])
    a2.errorbar(x, m, yerr=_yerr(m, lo, hi), marker="o", capsize=4, color="tab:purple")
  else:
    a2.plot(x, m, marker="o", color="tab:purple")
  a2.set_xlabel(xlabel)
  a2.set_ylabel(diversity_label)
  a2.set_title(diversity_title + title_suffix)
  a2.set_xticks(x)
  a2.grid(alpha=0.3)
  return save_png(fig, path)


def over_training(path, steps: np.ndarray, values: np.ndarray, titles: Sequence[str], ylabel: str, title: str,
                  hline: float | Sequence[float] | None = None) -> Path:
  """Fig. 4a / 4b. `values [T, E, Z]` against outer step `steps [T]`; one panel per sweep entry (titled by
  `titles [E]`, e.g. `eps_label(ε)`), one line per skill. `hline`: a reference line (a number, or one per panel).
  """
  v = np.asarray(values, np.float64)
  e_count, z_count = v.shape[1], v.shape[2]
  fig, axes = plt.subplots(1, e_count, figsize=(3.6 * e_count, 3.3), squeeze=False, sharey=True,
                           layout="constrained")
  for e, ax in enumerate(axes[0]):
    for z in range(z_count):
      ax.plot(steps, v[:, e, z], color=SKILL_COLOURS(z), lw=1.4, label=f"skill {z}")
    if hline is not None:
      h = hline if np.isscalar(hline) else hline[e]
      ax.axhline(h, color="grey", ls="--", lw=1)
    ax.set_title(titles[e])
    ax.set_xlabel("outer step (DOI iteration)")
    ax.grid(alpha=0.3)
  axes[0, 0].set_ylabel(ylabel)
  axes[0, -1].legend(fontsize=7)
  fig.suptitle(title)
  return save_png(fig, path)


def table(path, header: Sequence[str], rows: Sequence[Sequence[str]], title: str) -> Path:
  """A table rendered as a figure (the obstacle results), for the report and for slides."""
  fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(header), 0.6 + 0.32 * (len(rows) + 1)), layout="constrained")
  ax.axis("off")
  t = ax.table(cellText=[list(r) for r in rows], colLabels=list(header), loc="center", cellLoc="center")
  t.auto_set_font_size(False)
  t.set_fontsize(9)
  t.scale(1.0, 1.3)
  ax.set_title(title)
  return save_png(fig, path)
