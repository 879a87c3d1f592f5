"""`mujoco.mjx`, imported without the "Failed to import warp" lines it prints (twice) where its optional GPU
backend is absent, which is every install of this project; the simulator does not use that backend.

The env modules import mjx from here before brax (whose env modules import mjx too), so a library user sees no
such lines either."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
  from mujoco import mjx  # noqa: F401

__all__ = ["mjx"]
