"""Solo12 quadruped on MuJoCo MJX: velocity-tracking locomotion and the obstacle variant."""

from envs.solo12.constants import ACTION_SIZE, OBS_SIZE, OBS_SLICES, PROJECTION_INDICES
from envs.solo12.locomotion import LocomotionConfig, RewardConfig, Solo12Locomotion, build_mj_model
from envs.solo12.render import render_frames
from envs.solo12.wrappers import VmapAutoReset, wrap_for_training

__all__ = [
    "ACTION_SIZE", "OBS_SIZE", "OBS_SLICES", "PROJECTION_INDICES", "LocomotionConfig", "RewardConfig",
    "Solo12Locomotion", "build_mj_model", "render_frames", "VmapAutoReset", "wrap_for_training",
]
