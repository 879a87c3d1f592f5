"""`doi_jax.provenance`: package version, git commit and dirty flag, JAX versions, backend and devices."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import jax
import pytest

from doi_jax import provenance as prov

ROOT = Path(__file__).resolve().parents[1]


def _git(cwd: Path, *args: str) -> str:
  return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd, check=True,
                        capture_output=True, text=True).stdout.strip()


def test_provenance_is_json_and_names_this_set_up():
  p = prov.provenance()
  assert json.loads(json.dumps(p)) == p
  assert p["package"] == "doi-jax"
  pyproject_version = re.search(r'(?m)^version\s*=\s*"([^"]+)"', (ROOT / "pyproject.toml").read_text()).group(1)
  assert p["version"] == pyproject_version
  assert p["jax"] == jax.__version__ and p["jaxlib"]
  assert p["backend"] == jax.default_backend()
  assert p["devices"] == [d.device_kind for d in jax.devices()] and p["device_count"] == len(jax.devices())
  # The processor, since XLA's CPU code (and so the rounding) depends on its instruction sets.
  import os
  import platform
  host = p["host"]
  assert host["machine"] == platform.machine() and host["cpu_count"] == os.cpu_count()
  assert set(host["cpu_features"]) <= set(prov.CPU_FEATURES)
  if Path("/proc/cpuinfo").is_file():
    info = Path("/proc/cpuinfo").read_text()
    assert host["cpu"] and host["cpu"] in info
    flags = next(l for l in info.splitlines() if l.split(":")[0].strip() in ("flags", "Features")).split(":")[1]
    assert ("avx2" in host["cpu_features"]) == ("avx2" in flags.split())


def test_version_falls_back_to_pyproject(monkeypatch):
  def missing(name):
    raise prov.importlib.metadata.PackageNotFoundError(name)
  monkeypatch.setattr(prov.importlib.metadata, "version", missing)
  assert prov.package_version() == re.search(r'(?m)^version\s*=\s*"([^"]+)"',
                                             (ROOT / "pyproject.toml").read_text()).group(1)


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_git_commit_and_dirty_flag(tmp_path):
  _git(tmp_path, "init", "-q")
  (tmp_path / "a.txt").write_text("1")
  _git(tmp_path, "add", "a.txt")
  _git(tmp_path, "commit", "-q", "-m", "one")
  head = _git(tmp_path, "rev-parse", "HEAD")
  assert prov.git_state(tmp_path) == {"commit": head, "dirty": False}
  (tmp_path / "untracked.txt").write_text("x")  # untracked files do not make it dirty
  assert prov.git_state(tmp_path)["dirty"] is False
  (tmp_path / "a.txt").write_text("2")
  assert prov.git_state(tmp_path / "a.txt") == {"commit": head, "dirty": True}  # a file: its folder's checkout


def test_no_git_checkout_or_no_git_gives_none(tmp_path, monkeypatch):
  if shutil.which("git") is not None:
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))  # don't find a repository above tmp_path
    assert prov.git_state(tmp_path) is None
  monkeypatch.setenv("PATH", str(tmp_path))  # no git executable at all
  assert prov.git_state(ROOT) is None
  assert prov.provenance()["git"] is None


def test_installed_copy_reports_no_commit(tmp_path, monkeypatch):
  monkeypatch.setattr(prov, "_ROOT", tmp_path)  # site-packages: no pyproject.toml beside the package
  assert prov.git_state() is None
