"""`doi eval` (`python -m doi_jax.evaluate`): the public names of doi_jax/evaluation/, where the code lives (its
__init__.py says what the command measures and which module does what)."""

from __future__ import annotations

import sys

from doi_jax.evaluation.command import EvalConfig, main, parse
from doi_jax.evaluation.inputs import (DEFAULT_COMMAND, DEFAULT_ENV, SIMULATED_ENVS, data_dir_of, env_settings,
                                       load_ratios, read_config, resolve_seed_runs, sweep_of)
from doi_jax.evaluation.report import make_figures, make_videos, obstacle_rows, write_report
from doi_jax.evaluation.rollouts import make_env, make_rollout, policy_table
from doi_jax.evaluation.run import RunResult, evaluate_run
from doi_jax.evaluation.summaries import (PI_CEILING_K, aggregate, data_expert_return, offline_metrics,
                                          summarise_obstacle, summarise_online)

__all__ = [
    "DEFAULT_COMMAND", "DEFAULT_ENV", "PI_CEILING_K", "SIMULATED_ENVS", "EvalConfig", "RunResult", "aggregate",
    "data_dir_of", "data_expert_return", "env_settings", "evaluate_run", "load_ratios", "main", "make_env",
    "make_figures", "make_rollout", "make_videos", "obstacle_rows", "offline_metrics", "parse", "policy_table",
    "read_config", "resolve_seed_runs", "summarise_obstacle", "summarise_online", "sweep_of", "write_report",
]

if __name__ == "__main__":
  sys.exit(main())
