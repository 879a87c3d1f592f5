"""The `doi` command line: `doi collect`, `doi train`, `doi eval`, `doi convert`, `doi export`, `doi dads`.

Each sub-command lives in its own module with a `main(argv) -> int`; this file only
dispatches, so `doi --help` is instant and does not import JAX.
"""

from __future__ import annotations

import importlib
import os
import sys

from doi_jax.errors import UserError

COMMANDS = {
    "collect": ("doi_jax.collect", "write offline.hdf5 / expert.hdf5: Solo12 from the DOMINO trainer, or D4RL-like data "
                "(--env walker2d|halfcheetah|ant --recipe ...) from a Brax-PPO expert"),
    "train": ("doi_jax.train", "train DOI skills offline from a dataset folder (ε sweep in one program)"),
    "eval": ("doi_jax.evaluate", "evaluate a trained run in simulation; write eval.json, figures, videos, report.md"),
    "convert": ("doi_jax.external_data", "convert a D4RL HDF5 file or Minari dataset folder into a data folder"),
    "export": ("doi_jax.export", "write a run's policies to one NumPy file for a robot (read by doi_jax.deploy)"),
    "dads": ("doi_jax.dads.cli", "online skill discovery (off-DADS: train | eval | plan), and MPC over the skills"),
}

USAGE = """usage: doi {collect,train,eval,convert,export,dads} [options]

Diverse Offline Imitation in JAX.

commands:
%s

`doi COMMAND --help` lists every option of a command; any config field can be overridden.
Typical:  doi collect --config default --out data/default
          doi train --data data/default --config default --out runs/default --epsilon 0 1 2 4
          doi eval --run runs/default
          doi dads train --out runs/dads && doi dads plan --run runs/dads
Python:   from doi_jax import collect, fit, load_run, make_inference_fn   (see `help(doi_jax)`)
"""


def import_mjx_quietly() -> None:
  """mujoco.mjx without the "Failed to import warp" lines it prints where its optional GPU backend is absent
  (envs/_mjx.py)."""
  try:
    import envs._mjx  # noqa: F401
  except ImportError:  # reported, with its cause, by the command that needs it
    pass


def main(argv: list[str] | None = None) -> int:
  from_command_line = argv is None
  argv = sys.argv[1:] if argv is None else list(argv)
  if not argv or argv[0] in ("-h", "--help"):
    print(USAGE % "\n".join(f"  {k:<8} {v[1]}" for k, v in COMMANDS.items()))
    return 0
  if argv[0] in ("-V", "--version"):
    from doi_jax import __version__
    print(__version__)
    return 0
  cmd, rest = argv[0], argv[1:]
  if cmd not in COMMANDS:
    print(f"doi: error: unknown command {cmd!r}; choose from {', '.join(COMMANDS)}", file=sys.stderr)
    return 2
  try:
    if cmd in ("collect", "export") and not any(a in ("-h", "--help") for a in rest):
      import_mjx_quietly()  # `doi eval` and `doi dads` do it once they have chosen MuJoCo's OpenGL backend
    module = importlib.import_module(COMMANDS[cmd][0])
    return int(module.main(rest) or 0)
  except UserError as e:
    print(f"doi {cmd}: error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:
    if cmd in ("collect", "train") or (cmd == "dads" and rest[:1] == ["train"]):
      print(f"doi {cmd}: interrupted; run the same command again to resume", file=sys.stderr)
    else:
      print(f"doi {cmd}: interrupted; nothing half-written was left in place of its output", file=sys.stderr)
    if from_command_line:
      # Everything is written and closed by now (the commands' `finally`s ran). Tearing down the interpreter after
      # an interrupt mid-computation could crash in XLA's or OpenGL's threads (a segfault, exit 139, in about half
      # of the tries during `doi dads eval`): leave without it.
      sys.stdout.flush()
      sys.stderr.flush()
      os._exit(130)
    return 130


if __name__ == "__main__":
  sys.exit(main())
