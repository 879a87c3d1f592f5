"""The CPU scheduler workaround of doi_jax/__init__.py: when it applies, and the program it exists for."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

import doi_jax

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def jaxlib_version(monkeypatch):
  def pin(version):
    def fake(name):
      if name != "jaxlib":
        raise AssertionError(name)
      if version is None:
        raise metadata.PackageNotFoundError(name)
      return version
    monkeypatch.setattr(metadata, "version", fake)
  return pin


def test_appends_to_existing_flags_on_jaxlib_0_10(jaxlib_version):
  jaxlib_version("0.10.2")
  env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
  assert doi_jax._cpu_scheduler_workaround(env)
  assert env["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2 " + doi_jax.CPU_SCHEDULER_FLAG
  env = {}
  assert doi_jax._cpu_scheduler_workaround(env) and env["XLA_FLAGS"] == doi_jax.CPU_SCHEDULER_FLAG


@pytest.mark.parametrize("env, version", [
    ({"XLA_FLAGS": "--xla_cpu_enable_concurrency_optimized_scheduler=true"}, "0.10.2"),  # the user's choice
    ({"DOI_JAX_XLA_CPU_SCHEDULER": "1"}, "0.10.2"),                                      # opted out
    ({}, "0.11.2"),                                                                      # not known to apply
    ({}, None),                                                                          # no jaxlib
])
def test_left_alone(jaxlib_version, env, version):
  jaxlib_version(version)
  before = dict(env)
  assert not doi_jax._cpu_scheduler_workaround(env)
  assert env == before


def test_import_sets_it_for_this_process():
  # This process imported doi_jax before any JAX computation; with the CPU lock's jaxlib the flag is in effect.
  if not metadata.version("jaxlib").startswith("0.10.") or os.environ.get("DOI_JAX_XLA_CPU_SCHEDULER") == "1":
    pytest.skip("the workaround applies only to jaxlib 0.10 without the opt-out")
  assert "xla_cpu_enable_concurrency_optimized_scheduler" in os.environ.get("XLA_FLAGS", "")


PROGRAM = """
import doi_jax, jax, envs
n = 832
env = envs.make("walker2d", episode_length=1000)
def roll(key):
  s = jax.vmap(env.reset)(jax.random.split(key, n))
  def step(s, k):
    a = jax.random.uniform(k, (n, env.action_size), minval=-1, maxval=1)
    s = jax.vmap(env.step)(s, a)
    return s, s.reward
  return jax.lax.scan(step, s, jax.random.split(key, 2))[1].sum(0)
r = jax.device_get(jax.jit(roll)(jax.random.PRNGKey(0)))
print("ran", r.shape)
"""


def test_walker2d_832_envs_return_on_cpu():
  """Without the flag, jaxlib 0.10.2's CPU backend never returns from this (two steps of 832 walkers; 820 ran):
  a hung `doi eval --run WALKER_RUN` at its default 32 episodes."""
  env = {**os.environ, "JAX_PLATFORMS": "cpu"}
  env.pop("DOI_JAX_XLA_CPU_SCHEDULER", None)
  # Not inherited from this process: the program's own `import doi_jax` has to set it.
  env["XLA_FLAGS"] = env.get("XLA_FLAGS", "").replace(doi_jax.CPU_SCHEDULER_FLAG, "").strip()
  out = subprocess.run([sys.executable, "-c", PROGRAM], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=300)
  assert out.returncode == 0, out.stderr[-2000:]
  assert "ran (832,)" in out.stdout
