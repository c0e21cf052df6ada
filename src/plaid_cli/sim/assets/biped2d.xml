<!--
  plaid's planar biped ("pd-biped" of Berseth et al. 2018, section 5 / appendix).
  Written for this project from the dimensions of the paper's character (masses, lengths,
  joint limits and PD gains as in the original TerrainRLSim file biped2D_full.txt; torque
  limits as in the paper's appendix): 12 boxes, a planar root (x, z, pitch) and 11 hinges,
  PD position servos with per-joint gains and torque limits. Units: metres, kilograms,
  radians, seconds.

  Conventions: x forward, z up, y lateral (left +). Every hinge turns about -y, so a
  positive angle is counter-clockwise when seen with x to the right and z up: positive hip
  and shoulder angles swing the limb forward, knees bend negative, elbows positive.

  Contacts: body geoms (contype 2, conaffinity 0) never touch each other, only the terrain
  (contype 0, conaffinity 2). The terrain heightfield is filled in per episode by
  plaid_cli.sim.terrain; its size attributes below are the defaults that module assumes.
-->
<mujoco model="plaid-biped2d">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0016666666666666668" integrator="implicitfast" iterations="20" ls_iterations="10"/>

  <default>
    <joint type="hinge" axis="0 -1 0" armature="0.01" damping="0.5" limited="true"/>
    <geom type="box" contype="2" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" rgba="0.55 0.6 0.75 1"/>
    <position ctrllimited="true" forcelimited="true"/>
  </default>

  <asset>
    <hfield name="terrain" nrow="2" ncol="3201" size="80 0.6 80 1"/>
  </asset>

  <worldbody>
    <geom name="terrain" type="hfield" hfield="terrain" pos="75 0 -1" contype="0" conaffinity="2" rgba="0.45 0.4 0.35 1"/>
    <light name="sun" directional="true" pos="0 -3 5" dir="0 1 -1"/>

    <!-- torso: the root body; its frame origin is the pelvis (hip joints) -->
    <body name="torso" pos="0 0 0.78">
      <joint name="rootx" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" limited="false" armature="0" damping="0"/>
      <joint name="rooty" type="hinge" axis="0 -1 0" limited="false" armature="0" damping="0"/>
      <geom name="torso" size="0.05 0.139 0.225" pos="0 0 0.19" mass="25"/>

      <body name="thigh_r" pos="0 -0.1 0">
        <joint name="hip_r" range="-0.5 2.57"/>
        <geom name="thigh_r" size="0.0423 0.04 0.2" pos="0 0 -0.1745" mass="5"/>
        <body name="shin_r" pos="0 0 -0.352">
          <joint name="knee_r" range="-3.0 0"/>
          <geom name="shin_r" size="0.0325 0.03 0.208" pos="0 0 -0.183" mass="2.5"/>
          <body name="foot_r" pos="0 0 -0.391">
            <joint name="ankle_r" range="-1.57 1.57"/>
            <geom name="foot_r" size="0.0885 0.04 0.025" pos="0.0518 0 -0.0224" mass="0.5"/>
          </body>
        </body>
      </body>

      <body name="thigh_l" pos="0 0.1 0">
        <joint name="hip_l" range="-0.5 2.57"/>
        <geom name="thigh_l" size="0.0423 0.04 0.2" pos="0 0 -0.1745" mass="5" rgba="0.4 0.45 0.6 1"/>
        <body name="shin_l" pos="0 0 -0.352">
          <joint name="knee_l" range="-3.0 0"/>
          <geom name="shin_l" size="0.0325 0.03 0.208" pos="0 0 -0.183" mass="2.5" rgba="0.4 0.45 0.6 1"/>
          <body name="foot_l" pos="0 0 -0.391">
            <joint name="ankle_l" range="-1.57 1.57"/>
            <geom name="foot_l" size="0.0885 0.04 0.025" pos="0.0518 0 -0.0224" mass="0.5" rgba="0.4 0.45 0.6 1"/>
          </body>
        </body>
      </body>

      <body name="upperarm_r" pos="0 -0.18 0.41">
        <joint name="shoulder_r" range="-1.2 3.0"/>
        <geom name="upperarm_r" size="0.035 0.04 0.1625" pos="0 0 -0.1545" mass="1.5"/>
        <body name="forearm_r" pos="0 0 -0.31">
          <joint name="elbow_r" range="0 2.8"/>
          <geom name="forearm_r" size="0.0273 0.04 0.15" pos="0 0 -0.145" mass="0.75"/>
        </body>
      </body>

      <body name="upperarm_l" pos="0 0.18 0.41">
        <joint name="shoulder_l" range="-1.2 3.0"/>
        <geom name="upperarm_l" size="0.035 0.04 0.1625" pos="0 0 -0.1545" mass="1.5" rgba="0.4 0.45 0.6 1"/>
        <body name="forearm_l" pos="0 0 -0.31">
          <joint name="elbow_l" range="0 2.8"/>
          <geom name="forearm_l" size="0.0273 0.04 0.15" pos="0 0 -0.145" mass="0.75" rgba="0.4 0.45 0.6 1"/>
        </body>
      </body>

      <body name="head" pos="-0.02 0 0.42">
        <joint name="neck" range="-0.57 0.57"/>
        <geom name="head" size="0.05 0.075 0.075" pos="0.02 0 0.1" mass="3.5"/>
      </body>
    </body>
  </worldbody>

  <!-- PD servos: kp/kd and torque limits (N m) from the paper's character table -->
  <actuator>
    <position name="hip_r" joint="hip_r" kp="200" kv="20" forcerange="-150 150" ctrlrange="-0.5 2.57"/>
    <position name="knee_r" joint="knee_r" kp="200" kv="20" forcerange="-125 125" ctrlrange="-3.0 0"/>
    <position name="ankle_r" joint="ankle_r" kp="100" kv="10" forcerange="-100 100" ctrlrange="-1.57 1.57"/>
    <position name="hip_l" joint="hip_l" kp="200" kv="20" forcerange="-150 150" ctrlrange="-0.5 2.57"/>
    <position name="knee_l" joint="knee_l" kp="200" kv="20" forcerange="-125 125" ctrlrange="-3.0 0"/>
    <position name="ankle_l" joint="ankle_l" kp="100" kv="10" forcerange="-100 100" ctrlrange="-1.57 1.57"/>
    <position name="shoulder_r" joint="shoulder_r" kp="150" kv="15" forcerange="-100 100" ctrlrange="-1.2 3.0"/>
    <position name="elbow_r" joint="elbow_r" kp="100" kv="10" forcerange="-75 75" ctrlrange="0 2.8"/>
    <position name="shoulder_l" joint="shoulder_l" kp="150" kv="15" forcerange="-100 100" ctrlrange="-1.2 3.0"/>
    <position name="elbow_l" joint="elbow_l" kp="100" kv="10" forcerange="-75 75" ctrlrange="0 2.8"/>
    <position name="neck" joint="neck" kp="100" kv="10" forcerange="-50 50" ctrlrange="-0.57 0.57"/>
  </actuator>

  <!-- fall detection: any contact between a non-foot, non-shin body and the terrain -->
  <sensor>
    <contact name="fall_torso" body1="torso" geom2="terrain" data="found" reduce="mindist"/>
    <contact name="fall_thigh_r" body1="thigh_r" geom2="terrain" data="found" reduce="mindist"/>
    <contact name="fall_thigh_l" body1="thigh_l" geom2="terrain" data="found" reduce="mindist"/>
    <contact name="fall_upperarm_r" body1="upperarm_r" geom2="terrain" data="found" reduce="mindist"/>
    <contact name="fall_upperarm_l" body1="upperarm_l" geom2="terrain" data="found" reduce="mindist"/>
    <contact name="fall_forearm_r" body1="forearm_r" geom2="terrain" data="found" reduce="mindist"/>
    <contact name="fall_forearm_l" body1="forearm_l" geom2="terrain" data="found" reduce="mindist"/>
    <contact name="fall_head" body1="head" geom2="terrain" data="found" reduce="mindist"/>
  </sensor>
</mujoco>
