"""Checks that this machine can render skill videos: 10 frames of the Solo12 default pose → GIF.

    python experiments/render_check.py [OUT.gif]                   (tries osmesa, then egl)
    MUJOCO_GL=egl python experiments/render_check.py OUT.gif       (GPU machine: that backend only)
Prints each backend tried and why it fails, the backend used, the frame shape and the file size; exits non-zero
(with what to install) when no backend renders.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
  out = Path((argv or sys.argv[1:] or ["render_check.gif"])[0])
  from doi_jax import video
  asked = os.environ.get("MUJOCO_GL", "").strip()
  candidates = (asked,) if asked else video.GL_BACKENDS
  for b in candidates:  # before mujoco is imported: a missing backend would make that import fail
    err = video.gl_error(b)
    print(f"MUJOCO_GL={b}: {'renders' if err is None else err}")
    if err is None:
      os.environ["MUJOCO_GL"] = os.environ["PYOPENGL_PLATFORM"] = b
      break
  else:
    print(f"render_check: {video.GL_HINT}", file=sys.stderr)
    return 1
  import mujoco
  from envs.solo12 import constants
  model = mujoco.MjModel.from_xml_path(str(constants.XML_PATH))
  qpos = np.tile(model.qpos0, (1, 10, 1))  # one clip, 10 identical frames
  clips = video.render_clips(qpos, 120, 160)
  video.write_video(out, video.label(clips[0], "render check"))
  print(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}: frames {clips[0].shape}, "
        f"mean pixel {clips[0].mean():.1f}, {out} {out.stat().st_size} bytes")
  return 0


if __name__ == "__main__":
  sys.exit(main())
