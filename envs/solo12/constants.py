"""Solo12 robot constants: names, default pose, PD gains, noise levels, observation layout.

Link, joint and foot names from the Solo12 robot description (robot_properties_solo); default pose, PD gains
and observation noise levels from the DOI authors' lab configuration for Solo12.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

XML_PATH = Path(__file__).with_name("solo12.xml")

LEGS = ("FL", "FR", "HL", "HR")
JOINTS = tuple(f"{leg}_{j}" for leg in LEGS for j in ("HAA", "HFE", "KFE"))
FEET = tuple(f"{leg}_foot" for leg in LEGS)  # foot geoms and foot sites share the names
FALL_GEOMS = ("trunk",) + tuple(f"{leg}_shoulder" for leg in LEGS)  # floor contact = fall
FLOOR_GEOM = "floor"
TRUNK_BODY = "base"

# Default pose (lab config): HAA ±0.05 (left +, right −), HFE +0.6 front / −0.6 hind, KFE −1.4 front / +1.4 hind.
DEFAULT_POSE = np.array([
    0.05, 0.6, -1.4,    # FL
    -0.05, 0.6, -1.4,   # FR
    0.05, -0.6, 1.4,    # HL
    -0.05, -0.6, 1.4,   # HR
], np.float32)

# PD position control, as in the XML's <position> actuators (kept here for documentation and tests).
KP = 5.0
KD = 0.1
TORQUE_LIMIT = 2.5
ACTION_SCALE = 0.25  # joint target = DEFAULT_POSE + ACTION_SCALE * action

PHYSICS_DT = 0.005
N_SUBSTEPS = 4
CTRL_DT = PHYSICS_DT * N_SUBSTEPS  # 50 Hz policy

# Observation layout: the order in which `Solo12Locomotion` writes its observation vector (the offline data's
# `observations` columns follow it). Everything in the base frame except `command`.
OBS_SLICES = {
    "lin_vel": slice(0, 3),
    "ang_vel": slice(3, 6),
    "gravity": slice(6, 9),
    "joint_pos": slice(9, 21),     # relative to DEFAULT_POSE
    "joint_vel": slice(21, 33),
    "last_action": slice(33, 45),
    "command": slice(45, 48),
}
OBS_SIZE = 48
ACTION_SIZE = 12
PROJECTION_INDICES = (0, 1, 5)  # vx, vy, ωz of the base, as observed

# Lab observation noise (uniform ±level), multiplied by LocomotionConfig.obs_noise.
NOISE_LEVELS = {
    "lin_vel": 0.2,
    "ang_vel": 0.2,
    "gravity": 0.1,
    "joint_pos": 0.05,
    "joint_vel": 0.1,
    "last_action": 0.0,
    "command": 0.0,
}


def noise_vector(scale: float) -> np.ndarray:
  """f32[48]: the uniform noise half-width of every observation entry."""
  out = np.zeros(OBS_SIZE, np.float32)
  for name, sl in OBS_SLICES.items():
    out[sl] = NOISE_LEVELS[name] * scale
  return out
