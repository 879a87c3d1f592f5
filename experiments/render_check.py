"""Checks that this machine can render skill videos: 10 frames of the Solo12 default pose → GIF.

    MUJOCO_GL=egl python experiments/render_check.py OUT.gif      (GPU machine)
    MUJOCO_GL=osmesa python experiments/render_check.py OUT.gif   (CPU machine)
Prints the backend, the frame shape and the file size; exits non-zero when rendering fails.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
  out = Path((argv or sys.argv[1:] or ["render_check.gif"])[0])
  import mujoco
  from doi_jax import video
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
