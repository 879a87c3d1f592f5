"""How far apart a run's skills are once the ones that fall are left out, from `doi eval`'s eval.json:

    python experiments/skill_spread.py runs/d4rl/walker2d/eval.json [--max-fall-rate 0.05] [--json OUT]

On the D4RL walkers a skill that falls in a share of its episodes ends those episodes early, and its ψ_z (the
discounted sum of the velocity features) moves far from the others' for that reason alone. The report's mean
pairwise ψ distance counts it; this prints, per sweep entry, the skills whose fall rate is at most
--max-fall-rate, the mean pairwise ‖ψ_zi − ψ_zj‖₂ among them, and the spread (max − min) of their mean torso
height and of their first ψ feature (the forward velocity on the D4RL envs, named by eval.json's
online.psi_features): diversity among skills that all stay up.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from doi_jax.errors import UserError  # noqa: E402
from doi_jax.metrics import mean_pairwise_l2  # noqa: E402


def spread(eval_json: dict, max_fall_rate: float = 0.05) -> list[dict]:
  """One row per sweep entry: epsilon, kept (skill indices), psi_distance (None with fewer than 2 kept),
  height_range_m and psi0_range (None with none kept), fallen (the indices left out)."""
  online = eval_json.get("online")
  if not isinstance(online, dict) or "skills" not in online:
    raise UserError("no online results (online.skills): is it a `doi eval` eval.json?")
  eps = eval_json.get("epsilon") or [None] * len(online["skills"])
  rows = []
  for e, skills in zip(eps, online["skills"]):
    kept = [k for k, s in enumerate(skills) if s["fall_rate"]["mean"] <= max_fall_rate]
    psi = np.array([skills[k]["psi"] for k in kept], dtype=float) if kept else np.zeros((0, 1))
    heights = [skills[k]["base_height"]["mean"] for k in kept]
    rows.append({"epsilon": e, "kept": kept, "fallen": [k for k in range(len(skills)) if k not in kept],
                 "psi_distance": mean_pairwise_l2(psi) if len(kept) > 1 else None,
                 "height_range_m": float(max(heights) - min(heights)) if kept else None,
                 "psi0_range": float(np.ptp(psi[:, 0])) if kept else None})
  return rows


def _fmt(x, spec):
  return "—" if x is None else format(x, spec)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("eval_json", help="a doi eval eval.json")
  p.add_argument("--max-fall-rate", type=float, default=0.05, help="keep skills that fall in at most this share")
  p.add_argument("--json", default=None, help="also write the rows to this JSON file")
  a = p.parse_args(argv)
  try:
    if not 0.0 <= a.max_fall_rate <= 1.0:
      raise UserError(f"--max-fall-rate must be in [0, 1], got {a.max_fall_rate}")
    path = Path(a.eval_json)
    try:
      data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
      raise UserError(f"{path}: cannot read it as JSON ({err})") from None
    try:
      rows = spread(data, a.max_fall_rate)
    except (KeyError, TypeError) as err:
      raise UserError(f"{path}: not a doi eval eval.json (missing field {err})") from None
    except UserError as err:
      raise UserError(f"{path}: {err}") from None
  except UserError as err:
    print(f"skill_spread: error: {err}", file=sys.stderr)
    return 2
  features = data["online"].get("psi_features")
  first = ((features.get("names") if isinstance(features, dict) else None) or ["unnamed"])[0]
  print(f"skills with fall rate <= {a.max_fall_rate:g} ({path})")
  print(f"| entry | skills kept | left out | mean pairwise ψ distance | torso height range (mm) | ψ[0] ({first}) range |")
  print("|---|---|---|---|---|---|")
  for i, r in enumerate(rows):
    label = f"ε={r['epsilon']:g}" if r["epsilon"] is not None else f"entry {i}"
    print(f"| {label} | {', '.join(map(str, r['kept'])) or '—'} | {', '.join(map(str, r['fallen'])) or '—'} "
          f"| {_fmt(r['psi_distance'], '.1f')} | {_fmt(None if r['height_range_m'] is None else 1000 * r['height_range_m'], '.1f')} "
          f"| {_fmt(r['psi0_range'], '.1f')} |")
  if a.json:
    from doi_jax.fileio import write_json
    write_json(a.json, {"eval": str(path), "max_fall_rate": a.max_fall_rate, "rows": rows})
  return 0


if __name__ == "__main__":
  sys.exit(main())
