<!-- HandEyeReach: a 4-joint arm with PR2-like proportions (shoulder pan, shoulder lift,
     upper-arm roll, elbow flex; upper arm 0.40 m, forearm and hand 0.43 m to the marker)
     beside a table, a target sphere on a thin stand, and the pan-tilt camera head
     (camera_head.xml) above the shoulder and 0.45 m to its left, its mount turned to look at
     the table's middle (0.55, 0, 0.6) at pan = tilt = 0.
     Joint angles are 0 with the arm straight forward (+x); shoulder lift and elbow flex are
     positive downwards. Position servos with gravity compensation; the arm touches the table,
     nothing else collides. -->
<mujoco model="hand_eye">
  <include file="common_visual.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <map znear="0.01" zfar="4"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint type="hinge" damping="0.5" armature="0.02"/>
    <default class="arm">
      <geom type="capsule" material="robot" contype="1" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    <geom name="table" type="box" pos="0.55 0 0.225" size="0.35 0.55 0.225" material="wood" contype="0" conaffinity="1"/>
    <body name="target" mocap="true" pos="0.5 0 0.7">
      <geom name="target" type="sphere" size="0.03" rgba="0.95 0.1 0.1 1"/>
      <geom name="target_stand" type="cylinder" fromto="0 0 0 0 0 -0.2" size="0.004" rgba="0.3 0.3 0.3 1"/>
    </body>
    <geom name="arm_stand" type="cylinder" pos="0 0 0.5" size="0.06 0.5" material="joint"/>
    <body name="shoulder_pan_link" pos="0 0 1.0" gravcomp="1">
      <joint name="shoulder_pan" axis="0 0 1" range="-1.3 1.3"/>
      <geom name="shoulder" type="sphere" size="0.07" material="joint" mass="2"/>
      <body name="shoulder_lift_link" pos="0.05 0 0" gravcomp="1">
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-3 1e-3 1e-3"/>
        <joint name="shoulder_lift" axis="0 1 0" range="-0.5 1.4"/>
        <body name="upper_arm" gravcomp="1">
          <joint name="upper_arm_roll" axis="1 0 0" range="-1.5 1.5"/>
          <geom name="upper_arm" class="arm" fromto="0 0 0 0.4 0 0" size="0.045" mass="2"/>
          <body name="forearm" pos="0.4 0 0" gravcomp="1">
            <joint name="elbow_flex" axis="0 1 0" range="-0.2 2.3"/>
            <geom name="elbow" type="sphere" size="0.05" material="joint" mass="0.3"/>
            <geom name="forearm" class="arm" fromto="0 0 0 0.32 0 0" size="0.035" mass="1"/>
            <geom name="hand" class="arm" fromto="0.32 0 0 0.35 0 0" size="0.025" mass="0.3" material="joint"/>
            <geom name="hand_marker" type="sphere" pos="0.43 0 0" size="0.025" rgba="0.95 0.85 0.1 1" mass="0.05"/>
          </body>
        </body>
      </body>
    </body>
    <geom name="head_post" type="cylinder" fromto="-0.1 0.45 0 -0.1 0.45 1.38" size="0.025" material="joint"/>
    <body name="head_mount" pos="-0.1 0.45 1.45" xyaxes="0.5599 -0.3877 -0.7322 0.5692 0.8222 0">
      <include file="camera_head.xml"/>
    </body>
  </worldbody>
  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" kp="1600" dampratio="1" ctrlrange="-1.3 1.3"/>
    <position name="shoulder_lift" joint="shoulder_lift" kp="1600" dampratio="1" ctrlrange="-0.5 1.4"/>
    <position name="upper_arm_roll" joint="upper_arm_roll" kp="600" dampratio="1" ctrlrange="-1.5 1.5"/>
    <position name="elbow_flex" joint="elbow_flex" kp="1000" dampratio="1" ctrlrange="-0.2 2.3"/>
    <include file="camera_head_actuators.xml"/>
  </actuator>
</mujoco>
