"""The policy at a start state that every behaviour shares, at the KL optimum, against the reward gap.

    python experiments/start_state_credit.py [--walk-share 0.13] [--episode-length 250] [--gaps 1 2 4 6 8 10 12]

Prints, per rest → walk reward gap g (nats), π*(go | rest) — the policy that η-weighted BC fits at the start — and
the share of d* on walking states (doi_jax/doi/diagnostics.py `start_state_credit`, a two-state model solved
exactly). A deterministic policy leaves the start only when π*(go | rest) > ½.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doi_jax.doi.diagnostics import start_state_credit  # noqa: E402


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--walk-share", type=float, default=0.13, help="share of episodes that walk (paper data: 13 %%)")
  ap.add_argument("--episode-length", type=int, default=250)
  ap.add_argument("--gamma", type=float, default=0.99)
  ap.add_argument("--gaps", type=float, nargs="+", default=[1, 2, 4, 6, 8, 10, 12])
  args = ap.parse_args(argv)
  if not 0 < args.walk_share < 1 or args.episode_length < 2 or not 0 < args.gamma < 1:
    ap.error("--walk-share must lie in (0, 1), --episode-length ≥ 2, --gamma in (0, 1)")
  print(f"walk share {args.walk_share:g}, {args.episode_length}-step episodes, γ {args.gamma:g}")
  print(f"{'gap (nats)':>10s} {'π*(go|rest)':>12s} {'d*(walking)':>12s}")
  for g in args.gaps:
    r = start_state_credit(g, args.walk_share, args.episode_length, gamma=args.gamma)
    print(f"{g:10g} {100 * r['go_share']:11.1f}% {100 * r['walk_mass']:11.1f}%")
  return 0


if __name__ == "__main__":
  sys.exit(main())
