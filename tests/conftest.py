"""Shared test set-up: MuJoCo's GL backend, chosen before any test module imports mujoco, and the `render` marker.

`import mujoco` fails outright when MUJOCO_GL names a backend whose library is missing (osmesa without libosmesa6,
egl without a driver), so the backend is checked in a separate Python first (`doi_jax.video.choose_gl_backend`):

- MUJOCO_GL unset: the first of osmesa, egl that renders; if neither does, MUJOCO_GL=disabled.
- MUJOCO_GL set and working: kept. Set but not rendering here: replaced by disabled, and the reason is reported.

With rendering off, every test marked `@pytest.mark.render` (or asking for the `gl_backend` fixture) is skipped with
a reason that says what to install; everything else runs. `pytest -rs` lists the skips. DOI_TEST_REQUIRE_GL=1 (set by
.ci/run, which installs OSMesa) turns "no backend" into an error instead, so CI cannot skip the rendering tests.
"""

from __future__ import annotations

import os
from pathlib import Path


def _share_compilations() -> None:
  """One persistent XLA compilation cache for the test session (both pytest-xdist workers and every `doi` command a
  test starts): many tests compile the same MJX programs, and a second compile of one becomes a file read.

  The cache lives in .pytest_cache/jax-compilation (set before JAX is imported, so every process inherits it);
  entries are keyed by the program and the JAX/XLA versions, so a rerun or another checkout cannot get a stale one.
  DOI_TEST_JAX_CACHE=0 switches it off; a JAX_COMPILATION_CACHE_DIR of your own is kept."""
  if os.environ.get("DOI_TEST_JAX_CACHE", "1") == "0" or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    return
  os.environ["JAX_COMPILATION_CACHE_DIR"] = str(Path(__file__).resolve().parents[1] / ".pytest_cache" /
                                                "jax-compilation")
  os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
  os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")


_share_compilations()

import pytest  # noqa: E402

from doi_jax import video  # noqa: E402

_REASON_VAR = "DOI_TEST_NO_GL_REASON"  # the controller's reason, handed to pytest-xdist workers through the env


def _choose() -> tuple[str, str | None]:
  """(backend, why rendering tests skip or None) — and sets MUJOCO_GL / PYOPENGL_PLATFORM for this process."""
  asked = os.environ.get("MUJOCO_GL", "").strip()
  if asked.lower() in video.GL_OFF:
    reason = os.environ.get(_REASON_VAR) or f"{video.GL_HINT} (MUJOCO_GL={asked} switches rendering off)"
    backend = "disabled"
  elif asked:
    err = video.gl_error(asked)
    backend, reason = (asked, None) if err is None else (
        "disabled", f"{video.GL_HINT} (MUJOCO_GL={asked} was set but does not render here: {err})")
  else:
    backend = video.choose_gl_backend()
    reason = None if backend != "disabled" else "{} (tried {})".format(
        video.GL_HINT, "; ".join(f"{b}: {video.gl_error(b)}" for b in video.GL_BACKENDS))
  os.environ["MUJOCO_GL"] = backend
  if backend in video.GL_BACKENDS:
    os.environ["PYOPENGL_PLATFORM"] = backend  # mujoco refuses a PYOPENGL_PLATFORM that differs from MUJOCO_GL
  if reason:
    os.environ[_REASON_VAR] = reason
  return backend, reason


GL_BACKEND, NO_GL_REASON = _choose()


def pytest_configure(config):
  if NO_GL_REASON and os.environ.get("DOI_TEST_REQUIRE_GL", "") not in ("", "0"):
    raise pytest.UsageError(f"DOI_TEST_REQUIRE_GL is set, but {NO_GL_REASON}")


def pytest_report_header(config):
  return f"MUJOCO_GL={GL_BACKEND}" + (f": rendering tests skip — {NO_GL_REASON}" if NO_GL_REASON else "")


def pytest_terminal_summary(terminalreporter):
  terminalreporter.write_line(f"MuJoCo rendering: MUJOCO_GL={GL_BACKEND}"
                              + (f" — tests marked `render` skip: {NO_GL_REASON}" if NO_GL_REASON else ""))


def pytest_collection_modifyitems(config, items):
  if NO_GL_REASON:
    for item in items:
      if item.get_closest_marker("render") is not None:
        item.add_marker(pytest.mark.skip(reason=NO_GL_REASON))


@pytest.fixture
def gl_backend() -> str:
  """The working MuJoCo GL backend ("osmesa" or "egl"); skips the test when there is none."""
  if NO_GL_REASON:
    pytest.skip(NO_GL_REASON)
  return GL_BACKEND
