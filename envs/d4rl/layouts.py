"""Observation layouts, projections and sizes of the D4RL locomotion envs (pure Python: importing it is cheap).

Layouts follow gym's v2 MuJoCo envs, which D4RL's `walker2d-*-v2`, `halfcheetah-*-v2` and `ant-*-v2` datasets
were recorded with; names are `<joint>_pos` / `<joint>_vel` after the joints of brax's MJCF models (the same joint
names as gym's). tests/test_d4rl_envs.py checks them against the loaded models.

PROJECTION: the task-level observation entries that DOI's *discriminator* sees (`info["projection"]` of every
state, and the datasets' `disc_projection` attribute). Like Solo12's (vx, vy, wz) of the base, they are a few
task-level quantities of the torso (how fast, which way, in which posture) rather than the joint angles: skills
that differ only in joint detail but move the body the same way count as the same behaviour, and a discriminator
on the full state would separate skills by such detail.

- walker2d / halfcheetah (planar): x velocity of the torso (speed and direction of running), torso height
  (upright vs crouched or hopping gaits; walker2d's is the world z, halfcheetah's the z offset from the start)
  and torso pitch (leaning, running on the front / back legs, halfcheetah's flipped "running on its back").
- ant (3-D): x and y velocity of the torso in the world frame (direction of travel, which a quadruped can choose
  freely) and torso height (crawling low vs standing tall). The yaw rate is left out, to keep three entries as
  for the other envs: a turning ant shows up as a changing direction of its x/y velocity.

CLASSIFIER_PROJECTION: Π(s), what DOI's expert-vs-offline state *classifier* sees (the datasets' `projection`
attribute): the whole observation of walker2d and halfcheetah, and ant's qpos and qvel (its 84 contact-force
entries are 0, as in D4RL's data). The classifier decides which rows the expert's ratio η_E weights, and with it
what π_E imitates: three torso quantities do not tell the expert's states from the rest well enough. On a
HalfCheetah mixture (one expert episode in six) a classifier on (vx, height, pitch) put 71 % of η_E's mass on the
expert's rows and π_E scored 13-14 (normalised) on three seeds; on the whole observation it put 87-95 % there,
and with V_E trained 25× as long (`doi train --config d4rl_cpu`) π_E scored 92-110 on five seeds
(experiments/results/d4rl_cpu/). SMODICE's classifier also sees the whole observation of these envs.

Velocities are the first entry, as in Solo12's projection.

PHI: the features φ(s) of the successor representation ψ_z = E[Σ_t γ^t φ(s_t)] that `doi eval` compares skills by
(`info["phi"]` of every state). For all three envs, the observation's generalised velocity qvel: the torso's linear
and angular velocity and every joint's velocity (walker2d: clipped to ±10 as in its observation). It says HOW the
agent moves, the gait and not only where the torso goes: which limbs swing how fast and in which phase, whether the
torso bobs, pitches or turns, beyond the projection's few torso quantities that the discriminator was trained on.
It is the analogue of Solo12's φ (base vertical velocity, roll / pitch rates, feet vertical velocities), and, as
there, velocities only: positions (torso height, joint angles) would add an offset that every skill shares to every
ψ and tie its scale to the episode length; the torso height is reported on its own (`doi eval`'s behaviour
statistic). walker2d / halfcheetah: rootx (forward), rootz (vertical), rooty (pitch rate) and 6 joint velocities
(9); ant: torso vx vy vz (world frame), wx wy wz, 8 joint velocities (14).
"""

from __future__ import annotations

import math

ACTION_RANGE = (-1.0, 1.0)  # every actuator's ctrlrange in the three models (policies squash into it)
DEFAULT_EPISODE_LENGTH = 1000  # D4RL / gym time limit (control steps)

# --- walker2d (gym Walker2d-v2): qpos[1:] (8) + clip(qvel, -10, 10) (9) = 17 -----------------------------------------
WALKER2D_JOINTS = ("rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint", "thigh_left_joint",
                   "leg_left_joint", "foot_left_joint")
WALKER2D_OBS_NAMES = tuple(f"{j}_pos" for j in WALKER2D_JOINTS[1:]) + tuple(f"{j}_vel" for j in WALKER2D_JOINTS)
WALKER2D_OBS_SLICES = {"qpos": slice(0, 8), "qvel": slice(8, 17)}
WALKER2D_PROJECTION = (8, 0, 1)  # rootx_vel, rootz_pos (torso height, m), rooty_pos (torso pitch, rad)
WALKER2D_CLASSIFIER_PROJECTION = tuple(range(17))
WALKER2D_PHI = tuple(range(8, 17))  # the (clipped) qvel entries
WALKER2D_VEL_CLIP = 10.0
WALKER2D_OBS_LOW = (-math.inf,) * 8 + (-WALKER2D_VEL_CLIP,) * 9
WALKER2D_OBS_HIGH = (math.inf,) * 8 + (WALKER2D_VEL_CLIP,) * 9

# --- halfcheetah (gym HalfCheetah-v2): qpos[1:] (8) + qvel (9) = 17 ---------------------------------------------------
HALFCHEETAH_JOINTS = ("rootx", "rootz", "rooty", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")
HALFCHEETAH_OBS_NAMES = (tuple(f"{j}_pos" for j in HALFCHEETAH_JOINTS[1:])
                         + tuple(f"{j}_vel" for j in HALFCHEETAH_JOINTS))
HALFCHEETAH_OBS_SLICES = {"qpos": slice(0, 8), "qvel": slice(8, 17)}
HALFCHEETAH_PROJECTION = (8, 0, 1)  # rootx_vel, rootz_pos (height offset from the start, m), rooty_pos (pitch, rad)
HALFCHEETAH_CLASSIFIER_PROJECTION = tuple(range(17))
HALFCHEETAH_PHI = tuple(range(8, 17))  # qvel
HALFCHEETAH_OBS_LOW = (-math.inf,) * 17
HALFCHEETAH_OBS_HIGH = (math.inf,) * 17

# --- ant (gym Ant-v2): qpos[2:] (13) + qvel (14) + clip(cfrc_ext, -1, 1) of 14 bodies × 6 (84) = 111 ----------------
ANT_HINGES = ("hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3", "hip_4", "ankle_4")
# gym's body order (world, torso, then per leg: the hip capsule's body, aux_i, the foot body); cfrc_ext rows follow it
ANT_BODIES = ("world", "torso", "front_left_leg", "aux_1", "front_left_foot", "front_right_leg", "aux_2",
              "front_right_foot", "back_leg", "aux_3", "back_left_foot", "right_back_leg", "aux_4", "back_right_foot")
ANT_OBS_NAMES = (
    ("torso_z", "torso_qw", "torso_qx", "torso_qy", "torso_qz") + tuple(f"{j}_pos" for j in ANT_HINGES)
    + ("torso_vx", "torso_vy", "torso_vz", "torso_wx", "torso_wy", "torso_wz") + tuple(f"{j}_vel" for j in ANT_HINGES)
    # MuJoCo's spatial force layout: torque first, then force
    + tuple(f"cfrc_ext_{b}_{c}" for b in ANT_BODIES for c in ("tx", "ty", "tz", "fx", "fy", "fz")))
ANT_OBS_SLICES = {"qpos": slice(0, 13), "qvel": slice(13, 27), "cfrc_ext": slice(27, 111)}
ANT_PROJECTION = (13, 14, 0)  # torso_vx, torso_vy (world frame, m/s), torso_z (height, m)
ANT_CLASSIFIER_PROJECTION = tuple(range(27))  # qpos[2:] and qvel; not the contact forces (0)
ANT_PHI = tuple(range(13, 27))  # qvel
ANT_OBS_LOW = (-math.inf,) * 27 + (-1.0,) * 84
ANT_OBS_HIGH = (math.inf,) * 27 + (1.0,) * 84

LAYOUTS = {
    "walker2d": dict(obs_names=WALKER2D_OBS_NAMES, obs_slices=WALKER2D_OBS_SLICES, projection=WALKER2D_PROJECTION,
                     classifier_projection=WALKER2D_CLASSIFIER_PROJECTION, phi=WALKER2D_PHI,
                     obs_low=WALKER2D_OBS_LOW, obs_high=WALKER2D_OBS_HIGH, action_size=6),
    "halfcheetah": dict(obs_names=HALFCHEETAH_OBS_NAMES, obs_slices=HALFCHEETAH_OBS_SLICES,
                        projection=HALFCHEETAH_PROJECTION, classifier_projection=HALFCHEETAH_CLASSIFIER_PROJECTION,
                        phi=HALFCHEETAH_PHI, obs_low=HALFCHEETAH_OBS_LOW, obs_high=HALFCHEETAH_OBS_HIGH,
                        action_size=6),
    "ant": dict(obs_names=ANT_OBS_NAMES, obs_slices=ANT_OBS_SLICES, projection=ANT_PROJECTION,
                classifier_projection=ANT_CLASSIFIER_PROJECTION, phi=ANT_PHI, obs_low=ANT_OBS_LOW,
                obs_high=ANT_OBS_HIGH, action_size=8),
}
for _name, _l in LAYOUTS.items():
  _l["obs_size"] = len(_l["obs_names"])
  _l["phi_names"] = tuple(_l["obs_names"][i] for i in _l["phi"])
  assert len(_l["obs_low"]) == len(_l["obs_high"]) == _l["obs_size"], _name
del _name, _l
