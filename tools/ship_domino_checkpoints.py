"""Install a finished DOMINO training folder as a checkpoint set shipped with the package.

    python tools/ship_domino_checkpoints.py SRC NAME --command "..." --device "..." [--force]

SRC is the `training/` folder of a `doi collect` output (or the folder holding it). The set lands in
doi_jax/checkpoints/NAME/: the policy checkpoints, done.json, metrics.jsonl and the collection's collect.json (what
`doi collect --domino-checkpoints NAME` needs, and what made it), without the resume states and TensorBoard files,
plus MANIFEST.json (the command that trained it, its date, device, commit and DOMINO iterations, and the size).
Written under a temporary name and renamed when complete; an existing set is replaced only with --force.
"""

from __future__ import annotations

import argparse
import datetime
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEST = ROOT / "doi_jax" / "checkpoints"
KEEP = ("policies", "done.json", "metrics.jsonl")


def _commit() -> str:
  try:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
  except (OSError, subprocess.CalledProcessError):
    return "unknown"


def ship(src: Path, name: str, command: str, device: str, force: bool = False, dest: Path = DEST) -> Path:
  src = src / "training" if (src / "training" / "done.json").is_file() else src
  if not (src / "done.json").is_file():
    raise SystemExit(f"ship: {src / 'done.json'} missing: not a finished DOMINO training folder")
  if not (src / "policies").is_dir():
    raise SystemExit(f"ship: {src / 'policies'} missing")
  if not name.replace("_", "").replace("-", "").isalnum():
    raise SystemExit(f"ship: NAME {name!r} must be letters, digits, '_' or '-'")
  out = Path(dest) / name
  if out.exists() and not force:
    raise SystemExit(f"ship: {out} exists; pass --force to replace it")
  tmp = Path(dest) / f".{name}.tmp"
  shutil.rmtree(tmp, ignore_errors=True)
  tmp.mkdir(parents=True)
  for item in KEEP:
    p = src / item
    if p.is_dir():
      shutil.copytree(p, tmp / item)
    elif p.is_file():
      shutil.copy2(p, tmp / item)
  collect_json = src.parent / "collect.json"
  if collect_json.is_file():
    shutil.copy2(collect_json, tmp / "collect.json")
  done = json.loads((src / "done.json").read_text())
  size = sum(f.stat().st_size for f in tmp.rglob("*") if f.is_file())
  manifest = {"name": name, "command": command, "device": device, "shipped": datetime.date.today().isoformat(),
              "commit": _commit(), "done": done, "bytes": size,
              "policies": sorted(int(p.name) for p in (tmp / "policies").iterdir() if p.name.isdigit())}
  (tmp / "MANIFEST.json").write_text(json.dumps(manifest, indent=1) + "\n")
  if out.exists():
    shutil.rmtree(out)
  tmp.rename(out)
  print(f"ship: {out} ({size / 1e6:.1f} MB, policies at iterations {manifest['policies']})")
  return out


def main(argv=None) -> None:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("src", type=Path)
  ap.add_argument("name")
  ap.add_argument("--command", required=True, help="the command that trained SRC")
  ap.add_argument("--device", required=True, help="where it ran, e.g. 'one H100 80GB'")
  ap.add_argument("--force", action="store_true")
  a = ap.parse_args(argv)
  ship(a.src, a.name, a.command, a.device, a.force)


if __name__ == "__main__":
  sys.exit(main())
