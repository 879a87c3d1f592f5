"""The repository's scripts (experiments/, tools/) as modules, for tests that call their functions."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load_script(relative: str):
  """The script at ROOT/relative (e.g. "experiments/obstacle_geometry.py"), imported as a module."""
  path = ROOT / relative
  spec = importlib.util.spec_from_file_location(path.stem, path)
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod
