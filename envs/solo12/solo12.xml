<!-- Solo12 quadruped (Open Dynamic Robot Initiative) for MuJoCo MJX.
  Written from robot_properties_solo numbers (see shared/design/SOLO12.md): kinematics of leg.xacro, masses and
  inertias of the URDF, motor armature 4.5e-6 * 9^2 = 3.6e-4 kg m^2, identified joint damping 0.009.
  Collision is primitive-only and minimal for MJX speed: the four foot spheres collide with the floor (condim 3);
  the trunk box and the four shoulder spheres (class "fall") also collide with the floor, frictionless (condim 1),
  only so that a fall is seen as a contact and terminates the episode. Robot geoms have contype 2 / conaffinity 1 and
  the floor (and the optional obstacle) contype 1 / conaffinity 2, so robot-robot pairs never collide.
  Contact parameters combine by max: the floor (and obstacle) have condim 1 so that fall contacts stay condim 1 while
  foot contacts get the feet's condim 3, and the feet have friction 0.1 (below the randomisation range) so that the
  floor's randomised friction alone sets the foot-floor friction.
  Control: MuJoCo position actuators = PD with Kp 5 N m/rad, Kd 0.1 N m s/rad (kv), torque clipped to +-2.5 N m
  (forcerange). Semi-implicit Euler with eulerdamp off: the kv term is explicit, which is stable here because
  dt * Kd / I_min = 0.005 * 0.1 / (3.6e-4 armature + ~2e-4 lower leg) ~ 0.9 < 2. Measured on 16 randomised standing
  envs: Euler with 1-4 solver iterations settles as well as implicitfast with 10; implicitfast with 2 iterations
  chatters (CPU MuJoCo too), so Euler with 2 iterations / 6 line-search iterations it is.
  Joint ranges are kept for documentation but not enforced (limited="false"): the PD targets are clipped to them by
  ctrlrange, and 12 limit rows in MJX's solver would cost more than they bring. Frictionloss is left out: it would add 12 constraint rows per step to MJX's solver. -->
<mujoco model="solo12">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="2" ls_iterations="6" integrator="Euler" cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>
  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.1"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.1 0.15 0.2" width="256" height="256"/>
  </asset>
  <default>
    <geom contype="0" conaffinity="0" condim="3" friction="1 0.005 0.0001"/>
    <joint armature="3.6e-4" damping="0.009"/>
    <default class="haa"><joint axis="1 0 0" range="-0.9 0.9" limited="false"/></default>
    <default class="hfe"><joint axis="0 1 0" range="-1.45 1.45" limited="false"/></default>
    <default class="kfe"><joint axis="0 1 0" range="-2.8 2.8" limited="false"/></default>
    <default class="visual"><geom group="1" rgba="0.75 0.75 0.78 1" mass="0" density="0"/></default>
    <default class="foot"><geom type="sphere" size="0.018" contype="2" conaffinity="1" condim="3" friction="0.1 0.005 0.0001" rgba="0.2 0.2 0.2 1" group="2" mass="0" density="0"/></default>
    <default class="fall"><geom contype="2" conaffinity="1" condim="1" group="3" rgba="0.8 0.3 0.3 0.4" mass="0" density="0"/></default>
    <default class="pd_haa"><position kp="5" kv="0.1" forcerange="-2.5 2.5" ctrlrange="-0.9 0.9"/></default>
    <default class="pd_hfe"><position kp="5" kv="0.1" forcerange="-2.5 2.5" ctrlrange="-1.45 1.45"/></default>
    <default class="pd_kfe"><position kp="5" kv="0.1" forcerange="-2.5 2.5" ctrlrange="-2.8 2.8"/></default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2" condim="1" friction="1 0.005 0.0001"/>
    <!--OBSTACLE-->
    <body name="base" pos="0 0 0.26">
      <freejoint name="root"/>
      <inertial pos="-0.00083 0 -0.0006" mass="1.25124" diaginertia="0.002662 0.013885 0.016054"/>
      <geom name="trunk_visual" class="visual" type="box" size="0.2 0.06 0.025" rgba="0.3 0.35 0.45 1"/>
      <geom name="trunk" class="fall" type="box" size="0.2 0.06 0.03"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <camera name="track" mode="trackcom" pos="-0.7 -1.0 0.4" xyaxes="0.819 -0.573 0 0.178 0.255 0.950"/>
      <camera name="side" mode="trackcom" pos="0 -1.0 0.1" xyaxes="1 0 0 0 0.1 0.995"/>
      <body name="FL_shoulder" pos="0.2141 0.0875 0">
        <inertial pos="-0.09407 -0.00439 0" mass="0.14196" diaginertia="2.80e-5 3.83e-4 3.81e-4"/>
        <joint name="FL_HAA" class="haa"/>
        <geom class="visual" type="capsule" fromto="-0.100 0 0 -0.0195 0.014 0" size="0.016"/>
        <geom name="FL_shoulder" class="fall" type="sphere" pos="-0.0195 0.014 0" size="0.028"/>
        <body name="FL_upper_leg" pos="-0.0195 0.014 0">
          <inertial pos="0 0.01768 -0.07838" mass="0.14737" diaginertia="4.15e-4 4.16e-4 2.98e-5"/>
          <joint name="FL_HFE" class="hfe"/>
          <geom class="visual" type="capsule" fromto="0 0.020 0 0 0.020 -0.16" size="0.013"/>
          <body name="FL_lower_leg" pos="0 0.03745 -0.16">
            <inertial pos="0 0.00777 -0.07004" mass="0.02318" diaginertia="8.51e-5 8.58e-5 1.39e-6"/>
            <joint name="FL_KFE" class="kfe"/>
            <geom class="visual" type="capsule" fromto="0 0.009 0 0 0.009 -0.16" size="0.009"/>
            <geom name="FL_foot" class="foot" pos="0 0.009 -0.16"/>
            <site name="FL_foot" pos="0 0.009 -0.16" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="FR_shoulder" pos="0.2141 -0.0875 0">
        <inertial pos="-0.09407 0.00439 0" mass="0.14196" diaginertia="2.80e-5 3.83e-4 3.81e-4"/>
        <joint name="FR_HAA" class="haa"/>
        <geom class="visual" type="capsule" fromto="-0.100 0 0 -0.0195 -0.014 0" size="0.016"/>
        <geom name="FR_shoulder" class="fall" type="sphere" pos="-0.0195 -0.014 0" size="0.028"/>
        <body name="FR_upper_leg" pos="-0.0195 -0.014 0">
          <inertial pos="0 -0.01768 -0.07838" mass="0.14737" diaginertia="4.15e-4 4.16e-4 2.98e-5"/>
          <joint name="FR_HFE" class="hfe"/>
          <geom class="visual" type="capsule" fromto="0 -0.020 0 0 -0.020 -0.16" size="0.013"/>
          <body name="FR_lower_leg" pos="0 -0.03745 -0.16">
            <inertial pos="0 -0.00777 -0.07004" mass="0.02318" diaginertia="8.51e-5 8.58e-5 1.39e-6"/>
            <joint name="FR_KFE" class="kfe"/>
            <geom class="visual" type="capsule" fromto="0 -0.009 0 0 -0.009 -0.16" size="0.009"/>
            <geom name="FR_foot" class="foot" pos="0 -0.009 -0.16"/>
            <site name="FR_foot" pos="0 -0.009 -0.16" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="HL_shoulder" pos="-0.2141 0.0875 0">
        <inertial pos="0.09407 -0.00439 0" mass="0.14196" diaginertia="2.80e-5 3.83e-4 3.81e-4"/>
        <joint name="HL_HAA" class="haa"/>
        <geom class="visual" type="capsule" fromto="0.100 0 0 0.0195 0.014 0" size="0.016"/>
        <geom name="HL_shoulder" class="fall" type="sphere" pos="0.0195 0.014 0" size="0.028"/>
        <body name="HL_upper_leg" pos="0.0195 0.014 0">
          <inertial pos="0 0.01768 -0.07838" mass="0.14737" diaginertia="4.15e-4 4.16e-4 2.98e-5"/>
          <joint name="HL_HFE" class="hfe"/>
          <geom class="visual" type="capsule" fromto="0 0.020 0 0 0.020 -0.16" size="0.013"/>
          <body name="HL_lower_leg" pos="0 0.03745 -0.16">
            <inertial pos="0 0.00777 -0.07004" mass="0.02318" diaginertia="8.51e-5 8.58e-5 1.39e-6"/>
            <joint name="HL_KFE" class="kfe"/>
            <geom class="visual" type="capsule" fromto="0 0.009 0 0 0.009 -0.16" size="0.009"/>
            <geom name="HL_foot" class="foot" pos="0 0.009 -0.16"/>
            <site name="HL_foot" pos="0 0.009 -0.16" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="HR_shoulder" pos="-0.2141 -0.0875 0">
        <inertial pos="0.09407 0.00439 0" mass="0.14196" diaginertia="2.80e-5 3.83e-4 3.81e-4"/>
        <joint name="HR_HAA" class="haa"/>
        <geom class="visual" type="capsule" fromto="0.100 0 0 0.0195 -0.014 0" size="0.016"/>
        <geom name="HR_shoulder" class="fall" type="sphere" pos="0.0195 -0.014 0" size="0.028"/>
        <body name="HR_upper_leg" pos="0.0195 -0.014 0">
          <inertial pos="0 -0.01768 -0.07838" mass="0.14737" diaginertia="4.15e-4 4.16e-4 2.98e-5"/>
          <joint name="HR_HFE" class="hfe"/>
          <geom class="visual" type="capsule" fromto="0 -0.020 0 0 -0.020 -0.16" size="0.013"/>
          <body name="HR_lower_leg" pos="0 -0.03745 -0.16">
            <inertial pos="0 -0.00777 -0.07004" mass="0.02318" diaginertia="8.51e-5 8.58e-5 1.39e-6"/>
            <joint name="HR_KFE" class="kfe"/>
            <geom class="visual" type="capsule" fromto="0 -0.009 0 0 -0.009 -0.16" size="0.009"/>
            <geom name="HR_foot" class="foot" pos="0 -0.009 -0.16"/>
            <site name="HR_foot" pos="0 -0.009 -0.16" size="0.005"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="FL_HAA" joint="FL_HAA" class="pd_haa"/>
    <position name="FL_HFE" joint="FL_HFE" class="pd_hfe"/>
    <position name="FL_KFE" joint="FL_KFE" class="pd_kfe"/>
    <position name="FR_HAA" joint="FR_HAA" class="pd_haa"/>
    <position name="FR_HFE" joint="FR_HFE" class="pd_hfe"/>
    <position name="FR_KFE" joint="FR_KFE" class="pd_kfe"/>
    <position name="HL_HAA" joint="HL_HAA" class="pd_haa"/>
    <position name="HL_HFE" joint="HL_HFE" class="pd_hfe"/>
    <position name="HL_KFE" joint="HL_KFE" class="pd_kfe"/>
    <position name="HR_HAA" joint="HR_HAA" class="pd_haa"/>
    <position name="HR_HFE" joint="HR_HFE" class="pd_hfe"/>
    <position name="HR_KFE" joint="HR_KFE" class="pd_kfe"/>
  </actuator>
</mujoco>
