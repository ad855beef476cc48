<!-- Screw: the 7-joint arm (arm7.xml), its shoulder 0.35 m above a table, must turn the cap
     of a bottle that stands on the table (the task places the bottle at every reset). The cap
     sits on a thread: a hinge (cap_turn, positive: clockwise seen from above, tightening) and a
     slide (cap_slide) coupled by the joint equality "thread", slide = -pitch / (2 pi) * turn,
     with a pitch of 4 mm a turn. The cap is seated at the hinge's upper limit (1.5 turns from
     its highest place). The equality "lock" holds the hinge still while the task finds the
     gripper misaligned (the thread does not engage); the task switches it. The arm's links and
     fingers collide with the table, the bottle and the cap. Timestep 2 ms. -->
<mujoco model="screw">
  <include file="common_visual.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <map znear="0.02" zfar="8"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <include file="arm7_defaults.xml"/>
    <default class="scene">
      <geom contype="1" conaffinity="1" friction="0.8 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
    <geom name="pedestal" type="cylinder" pos="0 0 0.525" size="0.1 0.525" material="joint"/>
    <geom name="table" type="box" pos="0.6 0 0.35" size="0.35 0.45 0.35" material="wood" class="scene"/>
    <body name="arm_mount" pos="0 0 1.05">
      <include file="arm7.xml"/>
    </body>
    <body name="bottle" pos="0.55 0 0.7">  <!-- placed at every reset -->
      <geom name="bottle_body" type="cylinder" pos="0 0 0.06" size="0.035 0.06" rgba="0.2 0.55 0.35 1" class="scene"/>
      <geom name="bottle_shoulder" type="cylinder" pos="0 0 0.1265" size="0.024 0.0065" rgba="0.2 0.55 0.35 1" class="scene"/>
      <geom name="bottle_neck" type="cylinder" pos="0 0 0.1515" size="0.018 0.0185" rgba="0.85 0.85 0.8 1" class="scene"/>
      <body name="cap" pos="0 0 0.169">
        <joint name="cap_slide" type="slide" axis="0 0 1" range="-0.0061 0.0001" damping="2" armature="0.001"/>
        <joint name="cap_turn" type="hinge" axis="0 0 -1" range="0 9.42478" damping="0.005" frictionloss="0.01" armature="0.0002"/>
        <geom name="cap" type="cylinder" size="0.026 0.013" mass="0.02" rgba="0.9 0.35 0.1 1" class="scene" condim="4"
              friction="1.5 0.02 0.002"/>
        <geom name="cap_mark" type="box" pos="0.016 0 0.0135" size="0.009 0.004 0.001" rgba="0.95 0.95 0.95 1" mass="0.0001"/>
      </body>
    </body>
    <camera name="observer" pos="1.25 -0.75 1.35" xyaxes="0.707 0.707 0 -0.335 0.335 0.881" fovy="45"/>
  </worldbody>
  <contact>
    <exclude body1="bottle" body2="cap"/>  <!-- the thread is the joints: the cap's inside would overlap the neck -->
  </contact>
  <equality>
    <joint name="thread" joint1="cap_slide" joint2="cap_turn" polycoef="0 -0.000636620 0 0 0" solref="0.004 1" solimp="0.99 0.999 0.0001"/>
    <joint name="lock" joint1="cap_turn" polycoef="0 0 0 0 0" solref="0.004 1"/>
  </equality>
  <actuator>
    <include file="arm7_actuators.xml"/>
  </actuator>
</mujoco>
