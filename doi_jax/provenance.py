"""Where a result came from: the package version, the git commit of the code, and the JAX set-up that ran it.

`provenance()` returns a JSON-ready dict meant to be stored beside outputs (config.json, dataset attributes), so that
a number can be traced back to the code and the machine that produced it:

    {"package": "doi-jax", "version": "0.1.0",
     "git": {"commit": "3d86c3f…", "dirty": False} or None (not a git checkout, or git missing),
     "python": "3.11.2", "jax": "0.10.2", "jaxlib": "0.10.2",
     "backend": "cpu", "devices": ["cpu"], "device_count": 1}

It never raises: a piece that cannot be found is None.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import re
import subprocess
from pathlib import Path
from typing import Any

PACKAGE = "doi-jax"
_ROOT = Path(__file__).resolve().parents[1]  # the repository root in a source checkout / editable install


def package_version() -> str | None:
  """The installed doi-jax version; without an installed distribution, the `version` in pyproject.toml."""
  try:
    return importlib.metadata.version(PACKAGE)
  except importlib.metadata.PackageNotFoundError:
    pass
  try:
    text = (_ROOT / "pyproject.toml").read_text()
  except OSError:
    return None
  m = re.search(r'(?m)^version\s*=\s*"([^"]+)"', text)
  return m.group(1) if m else None


def _git(args: list[str], cwd: Path, timeout: float) -> str | None:
  try:
    r = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)
  except (OSError, subprocess.SubprocessError):
    return None
  return r.stdout.strip() if r.returncode == 0 else None


def git_state(path: Path | str | None = None, timeout: float = 5.0) -> dict | None:
  """{"commit": sha, "dirty": bool} of the git checkout holding `path`, else None.

  The default `path` is this package's source checkout; an installed (non-editable) copy has none and gives None.

  `dirty` is True when tracked files differ from the commit (untracked files do not count), None if that check
  did not answer in time."""
  if path is None:
    if not (_ROOT / "pyproject.toml").is_file():  # installed into site-packages: its enclosing repo is not ours
      return None
    path = _ROOT
  cwd = Path(path)
  if not cwd.is_dir():
    cwd = cwd.parent
  commit = _git(["rev-parse", "HEAD"], cwd, timeout)
  if not commit:
    return None
  status = _git(["status", "--porcelain", "--untracked-files=no"], cwd, timeout)
  return {"commit": commit, "dirty": None if status is None else bool(status)}


def jax_state() -> dict[str, Any]:
  """JAX and jaxlib versions, the default backend and the device kinds (imports jax, which starts its backend)."""
  out: dict[str, Any] = {"jax": None, "jaxlib": None, "backend": None, "devices": None, "device_count": None}
  try:
    import jax
  except Exception:  # no JAX at all: report the rest
    return out
  out["jax"] = jax.__version__
  try:
    import jaxlib
    out["jaxlib"] = jaxlib.__version__
  except Exception:
    pass
  try:
    out["backend"] = jax.default_backend()
    devices = jax.devices()
    out["devices"] = [d.device_kind for d in devices]
    out["device_count"] = len(devices)
  except Exception:  # e.g. JAX_PLATFORMS names a platform this machine lacks
    pass
  return out


CPU_FEATURES = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_bf16", "amx_tile",
                "asimd", "sve")
"""The vector instruction sets that decide which code XLA's CPU compiler emits (x86 and Arm)."""


def host_state() -> dict[str, Any]:
  """The processor: its model, core count and vector instruction sets. XLA compiles CPU code for the processor
  it runs on, so the same program can round differently on another kind of CPU: a run is bit-for-bit repeatable
  on the same kind of processor, not across kinds."""
  model, flags = platform.processor() or None, set()
  try:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
      key, _, value = line.partition(":")
      key = key.strip()
      if key in ("model name", "Model") and model in (None, "", platform.machine()):
        model = value.strip()
      elif key in ("flags", "Features") and not flags:
        flags = set(value.split())
  except OSError:
    pass
  return {"machine": platform.machine(), "cpu": model, "cpu_count": os.cpu_count(),
          "cpu_features": [f for f in CPU_FEATURES if f in flags]}


def provenance(path: Path | str | None = None) -> dict[str, Any]:
  """Package version, git commit + dirty flag, Python, JAX/jaxlib versions, default backend and device kinds, and
  the processor (`host_state`)."""
  return {"package": PACKAGE, "version": package_version(), "git": git_state(path),
          "python": platform.python_version(), **jax_state(), "host": host_state()}
