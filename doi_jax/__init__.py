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
- evaluation: `doi_jax.evaluate.main(["--run", RUN, ...])` (`doi eval`); the name `doi_jax.evaluate` is that
  module, so it is not re-exported as a function.

Config names and fields: `doi train --help`, `doi collect --help` (doi_jax/doi/config.py,
doi_jax/domino/config.py). Bad input raises `doi_jax.errors.UserError`.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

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
