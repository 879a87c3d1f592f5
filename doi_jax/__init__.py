"""doi-jax: Diverse Offline Imitation (DOI) in JAX, with a MuJoCo MJX Solo12 quadruped.

The Python API (what the `doi` commands do, for a notebook; nothing is imported until used):

    import doi_jax
    doi_jax.collect("data/mine", "default", offline_episodes=80)      # = doi collect --out data/mine ...
    doi_jax.fit("data/mine", "runs/mine", "default", epsilon=(0, 1))  # = doi train --data ... --out ...
    run = doi_jax.load_run("runs/mine")                               # config, checkpoint, policies
    act = run.policy_apply(obs, eps_index, skill)                     # pure JAX, jit/vmap-able

- `fit(data, out, config="default" | DOIConfig, **overrides)`: `doi_jax.train.fit_dataset`.
- `collect(out, config="default" | CollectConfig, **overrides)`: the module `doi_jax.collect`, callable
  (`doi_jax.collect.collect_dataset`).
- `load_run(run)`: `doi_jax.train.load_run`, a `TrainedRun` (config, ε sweep, observation statistics,
  `policy_apply`, `expert_apply`, the restored checkpoint).
- `make_inference_fn(policy_params, obs_mean, obs_std, act_dim=, hidden=, num_skills=)`:
  `doi_jax.doi.inference.make_inference_fn`, the pure `(obs, eps_index, skill, key=None) -> action`.
- export: `doi_jax.export.main(["--run", RUN, ...])` (`doi export`) writes a run's policies to one NumPy file;
  `doi_jax.deploy.load(FILE)[name](obs)` runs them with NumPy alone (no JAX), e.g. on a robot.
- evaluation: `doi_jax.evaluate.main(["--run", RUN, ...])` (`doi eval`); the name `doi_jax.evaluate` is that
  module, so it is not re-exported as a function.

Config names and fields: `doi train --help`, `doi collect --help` (doi_jax/doi/config.py,
doi_jax/domino/config.py). Bad input raises `doi_jax.errors.UserError`.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

__version__ = "0.1.0"

CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
"""Added to XLA_FLAGS on import with jaxlib 0.10 (the CPU lock's version). There, XLA's CPU backend with its
concurrency-optimised scheduler deadlocks on some large vmapped MJX programs: a walker2d step vmapped over 832 or
more environments (`doi eval`'s default 32 episodes × 26 policies) never returns, every thread idle, while 820 run.
With the flag it runs (1024 and 2048 environments checked), about 15 % slower on 416 environments, with the
same rewards. It is left out when XLA_FLAGS already names the option, with DOI_JAX_XLA_CPU_SCHEDULER=1, and with
other jaxlib versions (the GPU wheels), where the flag is not known to exist. It affects only the CPU backend."""


def _cpu_scheduler_workaround(environ=os.environ) -> bool:
  """Append CPU_SCHEDULER_FLAG to XLA_FLAGS where it applies (see there); True if it did. XLA reads XLA_FLAGS when
  the first backend starts, so this must run before the first JAX computation (importing doi_jax does it)."""
  from importlib import metadata
  flags = environ.get("XLA_FLAGS", "")
  if environ.get("DOI_JAX_XLA_CPU_SCHEDULER") == "1" or "xla_cpu_enable_concurrency_optimized_scheduler" in flags:
    return False
  try:
    version = metadata.version("jaxlib")
  except metadata.PackageNotFoundError:
    return False
  if not version.startswith("0.10."):
    return False
  environ["XLA_FLAGS"] = f"{flags} {CPU_SCHEDULER_FLAG}".strip()
  return True


_cpu_scheduler_workaround()

__all__ = ["fit", "collect", "load_run", "make_inference_fn", "__version__"]

_LAZY = {
    "fit": ("doi_jax.train", "fit_dataset"),
    "load_run": ("doi_jax.train", "load_run"),
    "make_inference_fn": ("doi_jax.doi.inference", "make_inference_fn"),
}


def __getattr__(name: str) -> Any:
  if name in _LAZY:
    module, attr = _LAZY[name]
    return getattr(importlib.import_module(module), attr)
  if name == "collect":  # the callable module (see doi_jax/collect.py)
    return importlib.import_module("doi_jax.collect")
  raise AttributeError(f"module 'doi_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
  return sorted(set(globals()) | set(__all__))
