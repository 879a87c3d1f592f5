"""What `doi eval` writes besides eval.json: the figures of one run (doi_jax/figures.py draws them), the videos of
its Monte Carlo episodes (doi_jax/video.py renders them), and report.md."""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from doi_jax.errors import UserError
from doi_jax.evaluation.summaries import SEED_KEYS
from doi_jax.fileio import atomic_path

if TYPE_CHECKING:
  from doi_jax.evaluation.command import EvalConfig
  from doi_jax.evaluation.run import RunResult


def _series(agg: dict, key: str, single: list[dict] | None) -> dict:
  """Mean ± std across seeds when there are several, else the run's own 95% CI (if any)."""
  a = agg[key]
  m = np.asarray(a["mean"])
  if a["n"] > 1:
    sd = np.asarray(a["std"])
    return {"mean": m, "lo": m - sd, "hi": m + sd}
  if single is not None:
    return {"mean": m, "lo": np.asarray([x["ci95"][0] for x in single]),
            "hi": np.asarray([x["ci95"][1] for x in single])}
  return {"mean": m}


def _return_pct(on: dict) -> np.ndarray:
  return np.asarray([[s["return_pct_expert"]["mean"] if s["return_pct_expert"] else np.nan for s in row]
                     for row in on["skills"]])


def make_figures(res: RunResult, agg: dict, fig_dir: Path, prefix: str = "") -> dict[str, str]:
  """Writes one run's figures; returns figure key → file name (relative to fig_dir).

  An ε sweep gives Figs. 2a, 2b, 3a, 3b, 4a, 4b (+ obstacle table); a fixed-σ sweep (Supplementary D) gives the
  same quantities against σ as Figs. S1 (diversity) and S2 (return, base-height std), plus 2a and φ over training.
  `prefix` is prepended to file names (a companion fixed-σ run's figures sit beside the main run's).
  """
  from doi_jax import figures
  sw = res.summary["sweep"]
  x, labels, fixed = np.asarray(sw["values"]), sw["labels"], sw["axis"] == "fixed_sigma"
  eps = np.asarray(sw["epsilon"], np.float64)
  e_count = len(x)
  n_seeds = agg["l1_pairwise"]["n"]
  seeds_note = f", mean ± std over {n_seeds} seeds" if n_seeds > 1 else ""
  on = res.summary["online"]
  made: dict[str, str] = {}

  def fname(key: str, stem: str) -> Path:
    made[key] = f"{prefix}{stem}.png"
    return fig_dir / made[key]

  def panel_title(i: int) -> str:
    if fixed:
      return f"fixed σ(μ_z) = {x[i]:g}"
    return figures.eps_label(x[i])

  lo_i, hi_i = int(np.argmin(x)), int(np.argmax(x))
  panels = {panel_title(lo_i): res.ratios["eta"][lo_i]}
  if hi_i != lo_i:
    panels[panel_title(hi_i)] = res.ratios["eta"][hi_i]
  figures.eta_distributions(fname("fig2a", "fig2a_eta_distributions"), panels, res.ratios["eta_expert"])

  l1 = {"offline, ratios η_z" + seeds_note: _series(agg, "l1_pairwise", None)}
  l1_y, l1_t = "mean over skill pairs of E_{D_O}|η_zi − η_zj|", "Offline diversity: ℓ1 distance between skills' ratios"
  sr_y = "mean over skill pairs of ‖ψ_zi − ψ_zj‖₂"
  sr_t = "Online diversity: distance between successor representations ψ_z (MJX)"
  has_sr = on is not None and on.get("sr_distance") is not None  # no ψ where the env has no φ
  if not fixed:
    figures.versus_epsilon(fname("fig2b", "fig2b_l1_distance"), x, l1, l1_y, l1_t, xlabel=sw["xlabel"])
    if has_sr:
      figures.versus_epsilon(fname("fig3a", "fig3a_sr_distance"), x,
                             {"DOI" + (seeds_note or ", 95% bootstrap CI"):
                              _series(agg, "sr_distance", on["sr_distance"])}, sr_y, sr_t, xlabel=sw["xlabel"])
  else:
    pan = [(l1_y, l1_t, l1)]
    if has_sr:
      pan.append((sr_y, "Online diversity: SR distance (MJX)",
                  {"fixed σ" + (seeds_note or ", 95% bootstrap CI"): _series(agg, "sr_distance", on["sr_distance"])}))
    figures.panels(fname("figS1", "figS1_fixed_sigma_diversity"), x, pan, sw["xlabel"],
                   "Supplementary D: diversity with a fixed multiplier σ(μ_z)")
  # The right panel: the env's behaviour statistic (Solo12: base-height std; ant: direction spread), where measured.
  from doi_jax.evaluation import behaviour as B
  beh = B.of(res.summary.get("env"))
  across, label, title = "base_height_std", "std over skills of mean base height (m)", "base height"
  if beh is not None and on is not None and on.get(beh.across) is not None:
    across, label, title = beh.across, beh.statistic, beh.quantity
    if beh.kind == "direction":
      label, title = "mean angle between skills' directions of travel (deg)", "direction of travel"
  if on is not None and on.get(across) is not None:
    spread = (np.asarray(agg["return_pct_expert_mean"]["std"]) if agg["return_pct_expert_mean"]["n"] > 1 else None)
    key, stem = ("figS2", "figS2_fixed_sigma_return") if fixed else ("fig3b", "fig3b_return_and_height_std")
    figures.return_and_height_std(fname(key, stem), x, _return_pct(on), _series(agg, across, on[across]), spread,
                                  xlabel=sw["xlabel"], title_suffix=" (fixed σ)" if fixed else "",
                                  diversity_label=label, diversity_title=f"Behavioural diversity ({title})")

  if res.log:
    steps = np.asarray([r["outer_step"] for r in res.log])
    sig, phi = _float_array([r["sigma_mu"] for r in res.log]), _float_array([r["phi_kl"] for r in res.log])
    titles = [panel_title(i) for i in range(e_count)]
    if not fixed and sig.ndim == 3 and sig.shape[1] == e_count:
      figures.over_training(fname("fig4a", "fig4a_sigma_mu"), steps, sig, titles, "σ(μ_z) (weight on imitation)",
                            "Lagrange multipliers σ(μ_z) over training", hline=1.0)
    if phi.ndim == 3 and phi.shape[1] == e_count:
      if np.all(np.isfinite(eps)):
        figures.over_training(fname("fig4b", "fig4b_phi_minus_eps"), steps, phi - eps[None, :, None], titles,
                              "φ_z − ε (KL to expert minus bound)",
                              "Constraint slack φ_z − ε over training (> 0: violated)", hline=0.0)
      else:
        figures.over_training(fname("fig4b", "fig4b_phi"), steps, phi, titles, "φ_z (KL to expert)",
                              "KL estimate φ_z = E[η_z log(η_z/η_E)] over training")

  if res.summary["obstacle"]:
    header, rows = obstacle_rows(res.summary)
    figures.table(fname("obstacle", "obstacle_table"), header, rows,
                  "Obstacle: success rate (episodes passing the box), 95% Wilson CI")
  return made


def _float_array(x) -> np.ndarray:
  """Nested lists from metrics.jsonl (None = NaN there) → float array."""
  try:
    return np.asarray(x, np.float64)
  except TypeError:
    return np.asarray(np.vectorize(lambda v: np.nan if v is None else v, otypes=[np.float64])(
        np.asarray(x, dtype=object)), np.float64)


def obstacle_rows(summary: dict) -> tuple[list[str], list[list[str]]]:
  obst = summary["obstacle"]
  hs = list(obst["results"])
  height = obst.get("height")
  header = ["policy"] + [f"box {h} m wide" if height is not None else f"box {h} m" for h in hs]
  fmt = lambda r: f"{100 * r['mean']:.0f}% [{100 * r['ci95'][0]:.0f}, {100 * r['ci95'][1]:.0f}]"
  rows = [["SMODICE expert"] + [fmt(obst["results"][h]["expert"]) for h in hs]]
  for e, lab in enumerate(summary["sweep"]["labels"]):
    for z in range(summary["num_skills"]):
      rows.append([f"{lab} skill {z}"] + [fmt(obst["results"][h]["skills"][e][z]) for h in hs])
  return header, rows


def video_entry_indices(spec: str, values: np.ndarray) -> list[int]:
  """Sweep entries that get per-skill videos (see EvalConfig.video_epsilons)."""
  if spec == "max":
    return [int(np.argmax(values))]
  if spec == "all":
    return list(range(len(values)))
  try:
    want = [float(v) for v in spec.split(",") if v.strip()]
  except ValueError as e:
    raise UserError(f"--video-epsilons {spec!r}: expected max, all or comma-separated numbers") from e
  out = []
  for w in want:
    hit = np.flatnonzero(np.isclose(values, w))
    if not hit.size:
      raise UserError(f"--video-epsilons: {w:g} is not in this run's sweep {np.asarray(values).tolist()}")
    out.append(int(hit[0]))
  return out


def _file_label(label: str) -> str:
  return label.replace("ε=", "eps").replace("σ=", "sigma")


def make_videos(res: RunResult, cfg: EvalConfig, vid_dir: Path) -> list[str]:
  """Per-skill clips for the chosen sweep entries, the SMODICE expert, a strip tiling expert + skills, and an
  obstacle strip per box (most diverse entry). Frames are the rollout's episode 0 of each policy."""
  from doi_jax import video
  import envs
  env_name = res.summary.get("env")
  render_fn = envs.render_fn(env_name)
  if render_fn is None:
    raise RuntimeError(f"env {env_name!r} has no renderer (envs.register(..., render=fn)): no videos")
  sw = res.summary["sweep"]
  values, labels = np.asarray(sw["values"]), sw["labels"]
  z_count = res.summary["num_skills"]
  ex = len(values) * z_count
  steps = min(cfg.video_steps, res.qpos.shape[1])
  ext = cfg.video_format
  made = []

  def clips_for(qpos, ids, names, scene=None):
    view = {} if cfg.camera == "track" else {"camera": cfg.camera, "fixed_view": qpos[ids, :steps].reshape(
        -1, qpos.shape[-1])}                          # one still view for all the clips drawn together
    raw = video.render_clips(qpos[ids, :steps], cfg.render_height, cfg.render_width, render_fn=render_fn,
                             **(scene or {}), **view)
    return [video.label(c, n) for c, n in zip(raw, names)]

  def write(name, frames):
    video.write_video(vid_dir / name, frames, fps=res.video_fps)
    made.append(name)

  exp_clip = clips_for(res.qpos, [ex], ["SMODICE expert"])[0]
  write(f"expert.{ext}", exp_clip)
  for e in video_entry_indices(cfg.video_epsilons, values):
    ids = [e * z_count + z for z in range(z_count)]
    names = [f"{labels[e]} skill {z}" for z in range(z_count)]
    if cfg.camera == "track":
      strip = [exp_clip] + clips_for(res.qpos, ids, names)
    else:  # the strip's expert drawn with the skills: a still camera then shows them all from one place
      strip = clips_for(res.qpos, [ex] + ids, ["SMODICE expert"] + names)
    for z, c in enumerate(strip[1:]):
      write(f"{_file_label(labels[e])}_skill{z}.{ext}", c)
    write(f"{_file_label(labels[e])}_all_skills.{ext}", video.tile(strip))
  e_max = int(np.argmax(values))
  for h, qpos in res.obstacle_qpos.items():
    ids = [ex] + [e_max * z_count + z for z in range(z_count)]
    names = ["SMODICE expert"] + [f"{labels[e_max]} skill {z}" for z in range(z_count)]
    write(f"obstacle{h:g}_all_skills.{ext}", video.tile(clips_for(qpos, ids, names, res.obstacle_scene.get(h))))
  return made


def _ci(x: dict | None, scale: float = 1.0, digits: int = 2) -> str:
  if not x:
    return "–"
  m = x.get("mean", x.get("value"))
  lo, hi = x["ci95"]
  return f"{scale * m:.{digits}f} [{scale * lo:.{digits}f}, {scale * hi:.{digits}f}]"


def _heading(d: dict | None) -> str:
  """A skill's direction of travel (`behaviour.per_skill` of kind "direction")."""
  if not d:
    return "–"
  return f"{d['heading_deg']:.0f} ({d['speed']:.2f})"


# Column of each per-entry curve in the across-seeds table (SEED_KEYS first, in this order)
SEED_COLUMNS = {"l1_pairwise": "ℓ1 of η", "sr_distance": "SR distance", "return_pct_expert_mean": "return % expert",
                "base_height_std": "base-height std (m)", "normalized_score_mean": "normalised score",
                "heading_spread_deg": "direction spread (deg)"}


def _fig(figs: dict[str, str], key: str, caption: str) -> list[str]:
  return ["", f"![{caption}](figures/{figs[key]})", "", f"*{caption}*"] if key in figs else []


def report_sections(s: dict, agg: dict, figs: dict[str, str]) -> list[str]:
  """Markdown tables and figures of one evaluated run (offline, online, obstacle, training dynamics)."""
  sw = s["sweep"]
  labels, z_count = sw["labels"], s["num_skills"]
  L = ["", "### Offline diversity (ratios η_z over D_O)", "",
       "| entry | mean pairwise E\\|η_zi − η_zj\\| | " + " | ".join(f"median η, skill {z}" for z in range(z_count))
       + " |", "|---|---|" + "---|" * z_count]
  l1 = agg["l1_pairwise"]
  for e, lab in enumerate(labels):
    l1s = f"{l1['mean'][e]:.3f}" + (f" ± {l1['std'][e]:.3f}" if l1["n"] > 1 else "")
    L.append(f"| {lab} | {l1s} | " + " | ".join(f"{q['q50']:.3g}" for q in s["offline"]["eta_per_skill"][e]) + " |")
  q, off = s["offline"]["eta_expert"], s["offline"]
  line = f"\nExpert ratios η_E: median {q['q50']:.3g}, 5–95% [{q['q05']:.3g}, {q['q95']:.3g}], max {q['max']:.3g}"
  if "eta_expert_ess_share" in off:
    line += f"; effective sample size {_share(off['eta_expert_ess_share'])} of the rows"
  L.append(line + ".")
  pre = s.get("precompute") or {}
  if "expert_reward/kappa" in pre:
    parts = [f"R_E = κ · logit with κ = {pre['expert_reward/kappa']:.3g}"]
    if "expert_reward/start_gap" in pre:
      parts.append(f"the expert's states are worth {pre['expert_reward/start_gap']:.2f} nats per step more than the "
                   "episode starts (the start gap; docs/why_policies_walk.md: a deterministic π_E leaves a start that "
                   "every behaviour shares only from about 8)")
    if "classifier/accuracy" in pre:
      parts.append(f"classifier accuracy {pre['classifier/accuracy']:.1%}")
    L.append("\nPre-compute: " + "; ".join(parts) + ".")
  if "ess_share" in off:
    L += ["", "Effective sample size (Σw)²/Σw² of each skill's η_z as a share of the rows (what its BC trains "
          "on):", "", "| entry | " + " | ".join(f"skill {z}" for z in range(z_count)) + " |",
          "|---|" + "---|" * z_count]
    for e, lab in enumerate(labels):
      L.append(f"| {lab} | " + " | ".join(_share(v) for v in off["ess_share"][e]) + " |")
  for bs in s["offline"].get("behaviour_share") or []:
    key = bs["by"].split("/")[1]
    L += ["", f"Share of each skill's ratio mass on the data's rows by {bs['by']} (each row sums to 1; which part "
          "of D_O the skill imitates):", "",
          "| entry | skill | " + " | ".join(f"data {key} {b}" for b in bs["labels"]) + " |",
          "|---|---|" + "---|" * len(bs["labels"])]
    if "expert_share" in bs:
      L.append("| share of rows | — | " + " | ".join(f"{v:.4f}" for v in bs["row_share"]) + " |")
      L.append("| η_E (SMODICE) | — | " + " | ".join(f"{v:.2f}" for v in bs["expert_share"]) + " |")
    for e, lab in enumerate(labels):
      for z in range(z_count):
        L.append(f"| {lab} | {z} | " + " | ".join(f"{v:.2f}" for v in bs["share"][e][z]) + " |")
    c = s["offline"].get("expert_pi_ceiling")
    if key == "is_expert" and c:
      L.append(f"\nη_E puts {c['expert_rows_eta_share']:.1%} of its mass on the expert rows; a perfect state "
               f"classifier on Π(s) would put {c['share']:.1%} there (η_E = d_E(Π)/d_O(Π), no dynamics; k-NN "
               f"estimate, k = {c['k']}). A low ceiling means the data's other behaviours share the expert's projected "
               "states, so no reward on Π(s) can single the expert rows out; η_E far below it means the classifier "
               "is the limit.")
  L += _fig(figs, "fig2a", "Fig. 2a — distribution of η_z over D_O per skill (smallest vs largest sweep entry)")
  L += _fig(figs, "fig2b", "Fig. 2b — mean pairwise ℓ1 distance of the skills' ratios vs ε")
  L += _fig(figs, "figS1", "Fig. S1 — diversity (ℓ1 of η, SR distance) vs fixed σ(μ_z)")

  on = s["online"]
  if on:
    from doi_jax.evaluation import behaviour as B
    beh = B.of(s.get("env"))
    height = beh.quantity if beh is not None and beh.info_key == "base_height" else "base height"
    direction = beh is not None and beh.kind == "direction" and on.get(beh.across) is not None
    scored = "normalized_score_mean" in on
    ex = on["expert"]
    parts = [f"return {_ci(ex['return'])}"]
    if ex.get("normalized_score"):
      parts.append(f"normalised score {_ci(ex['normalized_score'], digits=1)}")
    if "vel_err" in ex:
      parts.append(f"|vx − command| {_ci(ex['vel_err'], digits=3)} m/s")
    if "base_height" in ex:
      parts.append(f"{height} {_ci(ex['base_height'], digits=3)} m")
    if direction:
      parts.append(f"direction of travel {_heading(ex[beh.per_skill])}")
    parts.append(f"fall rate {_ci(ex['fall_rate'], 100, 0)} %")
    L += ["", "### Online (Monte Carlo in MJX; 95% CIs in brackets)", "",
          f"SMODICE expert π_E: {', '.join(parts)} ({_count(ex['return']['n'], 'episode')})."]
    if on["data_expert_return"]:
      d = on["data_expert_return"]
      L.append(f"\nData expert (episodes of D_O with infos/is_expert): return {_ci(d)} ({_count(d['n'], 'episode')}).")
    if scored:
      ref = on.get("reference_returns")
      L.append(f"\nNormalised score (D4RL): 100 · (R − R_random) / (R_expert − R_random) with the data's reference "
               f"returns R_random = {ref['random']:.1f}, R_expert = {ref['expert']:.1f} "
               f"({ref.get('source', 'data')})." if ref else
               "\nNo normalised score: the data records no reference returns (collect.json or the dataset attr "
               "`reference_returns`).")
    if on.get("behaviour"):
      L.append(f"\nBehaviour statistic of this env: {on['behaviour']['statistic']}.")
    if on.get("psi_features"):
      pf = on["psi_features"]
      L.append(f"\nψ_z features φ: {pf['from'] or 'none (no ψ)'}" + (f" = {', '.join(pf['names'])}" if pf["names"]
                                                                  else "") + ".")
    cols = [("return", lambda r: _ci(r["return"]))]
    if scored:
      cols.append(("normalised score", lambda r: _ci(r["normalized_score"], digits=1)))
    cols += [("% SMODICE expert", lambda r: _ci(r["return_pct_expert"], digits=0)),
             ("% data expert", lambda r: _ci(r["return_pct_data_expert"], digits=0))]
    if "vel_err" in ex:
      cols.append(("\\|vx − cmd\\| (m/s)", lambda r: _ci(r["vel_err"], digits=3)))
    if "base_height" in ex:
      cols.append((f"{height} (m)", lambda r: _ci(r["base_height"], digits=3)))
    cols.append(("fall rate (%)", lambda r: _ci(r["fall_rate"], 100, 0)))
    if direction:
      cols.append(("direction of travel (deg; speed m/s)", lambda r: _heading(r[beh.per_skill])))
    L += ["", "| entry | skill | " + " | ".join(c for c, _ in cols) + " |", "|---|---|" + "---|" * len(cols)]
    for e, lab in enumerate(labels):
      for z, r in enumerate(on["skills"][e]):
        L.append(f"| {lab} | {z} | " + " | ".join(f(r) for _, f in cols) + " |")
    cols = []
    if on.get("sr_distance") is not None:
      cols.append(("mean pairwise ‖ψ_zi − ψ_zj‖₂", lambda e: _ci(on["sr_distance"][e], digits=3)))
    if on.get("base_height_std") is not None:
      cols.append((f"std over skills of mean {height} (m)", lambda e: _ci(on["base_height_std"][e], digits=4)))
    cols.append(("mean over skills of return % expert", lambda e: f"{on['return_pct_expert_mean'][e]:.0f}"))
    if scored:
      cols.append(("mean over skills of normalised score",
                   lambda e: "–" if on["normalized_score_mean"] is None else f"{on['normalized_score_mean'][e]:.1f}"))
    if direction:
      cols.append(("mean pairwise angle between skills' directions of travel (deg)",
                   lambda e: _ci(on[beh.across][e], digits=0)))
    L += ["", "| entry | " + " | ".join(c for c, _ in cols) + " |", "|---|" + "---|" * len(cols)]
    for e, lab in enumerate(labels):
      L.append(f"| {lab} | " + " | ".join(f(e) for _, f in cols) + " |")
    if len(cols) > 1:
      L += ["", "The distances and spreads across skills are of per-skill means over episodes, so episode noise alone "
            "makes them positive. Their 95% intervals are basic bootstrap intervals (episodes resampled per skill), "
            "which correct for that bias; an interval that ends at its estimate means the resampled values all lay "
            "above it: the skills differ by no more than the noise shows."]
    if agg["l1_pairwise"]["n"] > 1 and "sr_distance" in agg:
      keys = [k for k in SEED_KEYS if k in agg] + [k for k in SEED_COLUMNS if k not in SEED_KEYS and k in agg]
      L += ["", f"Across {agg['l1_pairwise']['n']} seeds (mean ± std):", "",
            "| entry | " + " | ".join(SEED_COLUMNS[k] for k in keys) + " |", "|---|" + "---|" * len(keys)]
      for e, lab in enumerate(labels):
        c = [f"{agg[k]['mean'][e]:.3g} ± {agg[k]['std'][e]:.2g}" for k in keys]
        L.append(f"| {lab} | " + " | ".join(c) + " |")
    L += _fig(figs, "fig3a", "Fig. 3a — mean pairwise distance of successor representations ψ_z vs ε")
    L += _fig(figs, "fig3b", "Fig. 3b — return as % of the SMODICE expert, and std over skills of mean base height")
    L += _fig(figs, "figS2", "Fig. S2 — return % and base-height std vs fixed σ(μ_z)")

  if s["obstacle"]:
    header, rows = obstacle_rows(s)
    hgt = s["obstacle"].get("height")
    L += ["", "### Obstacle (success rate, 95% Wilson CI)", ""]
    if hgt is not None:
      L += [f"A box {hgt:g} m high across the path, 1 m ahead, of each width; success = the base passes the box's "
            "far edge before any fall.", ""]
    L += ["| " + " | ".join(header) + " |",
          "|" + "---|" * len(header)]
    L += ["| " + " | ".join(r) + " |" for r in rows]
    for h, r in s["obstacle"]["results"].items():
      rb = ", ".join(f"{labels[e]} skill {z}" for e, z in r["robust"]) or "none"
      size = f"{h} m wide" if hgt is not None else f"{h} m"
      L.append(f"\nRobust at {size} (success ≥ {100 * s['obstacle']['threshold']:.0f}%): {rb}. SMODICE expert: "
               f"{100 * r['expert']['mean']:.0f}%.")
    L += _fig(figs, "obstacle", "Obstacle success table")

  L += ["", "### Training dynamics"]
  if "fig4a" in figs or "fig4b" in figs:
    L += _fig(figs, "fig4a", "Fig. 4a — σ(μ_z) over training, per ε (ε = 0 should pin σ → 1)")
    L += _fig(figs, "fig4b", "Fig. 4b — φ_z − ε over training (ε ∈ {1, 2}: φ_z should hover near ε)")
  else:
    L += ["", "metrics.jsonl has no σ(μ)/φ records: no Fig. 4."]
  return L


def _share(x: float) -> str:
  """A share as a percentage with enough digits to tell tiny ones apart (0.003 % is not 0 %)."""
  return f"{100 * x:.3g} %"


def _count(n: int, noun: str) -> str:
  return f"{n} {noun}" + ("" if n == 1 else "s")


def write_report(path: Path, main: RunResult, agg: dict, figs: dict[str, str], videos: list[str], argv: list[str],
                 fs: tuple[RunResult, dict, dict[str, str]] | None = None) -> None:
  """RUN/report.md: setup, the commands, every table and figure, the videos."""
  s = main.summary
  sw = s["sweep"]
  L = [f"# Evaluation of `{s['run']}`", ""]
  L.append(f"- sweep: {', '.join(sw['labels'])}; {s['num_skills']} skills; {s['offline']['num_rows']} offline "
           f"transitions; dataset env " + (f"`{s['env']}`" if s.get("env") else "not recorded")
           + (f"; data `{s['data']}`" if s.get("data") else ""))
  if s["online"]:
    L.append(f"- Monte Carlo in MJX: {s['online']['episodes']} episodes × {s['episode_length']} steps per policy "
             f"(every sweep entry × skill, and the SMODICE expert), γ = {s['gamma']} for ψ_z, env settings "
             f"`{json.dumps(s['env_settings'])}`")
  for n in s["notes"]:
    L.append(("- **No simulation**: " if "simulator" in n else "- note: ") + n)
  if agg["l1_pairwise"]["n"] > 1:
    L.append(f"- seeds aggregated (mean ± std): {', '.join(f'`{r}`' for r in agg['runs'])}")
  L += ["", "## Commands", "", "```"]
  for r in [main] + ([fs[0]] if fs else []):
    tc = r.summary.get("train_command")
    if tc:
      L.append(tc)
  L.append("doi eval " + " ".join(shlex.quote(a) for a in argv))
  L += ["```", "", "## Results"]
  L += report_sections(s, agg, figs)
  if fs:
    L += ["", f"## Fixed σ(μ_z) companion run `{fs[0].summary['run']}` (Supplementary D)"]
    L += report_sections(fs[0].summary, fs[1], fs[2])
  if videos:
    L += ["", "## Videos", "", f"Episode 0 of each policy in the Monte Carlo rollout ({main.video_fps:g} fps); "
          "`*_all_skills` tiles the "
          "SMODICE expert and every skill side by side.", ""] + [f"- [{v}](videos/{v})" for v in videos]
  L += ["", "All numbers: [eval.json](eval.json)", ""]
  with atomic_path(path, suffix=".md") as tmp:
    tmp.write_text("\n".join(L))
