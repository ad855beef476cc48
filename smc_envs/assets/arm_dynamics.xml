<!-- ArmDynamics: a 3-joint planar arm under gravity, torque-controlled.
     Joint angles are 0 when the arm hangs straight down; hinges turn about the world y axis.
     Links: 0.30 m / 0.8 kg, 0.25 m / 0.6 kg, 0.15 m / 0.3 kg. -->
<mujoco model="arm_dynamics">
  <include file="common_visual.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.05" armature="0.01" limited="true"/>
    <geom type="capsule" material="robot" contype="0" conaffinity="0"/>
    <motor ctrlrange="-1 1" ctrllimited="true"/>
  </default>
  <worldbody>
    <camera name="observer" pos="0 -1.9 0.9" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <body name="target_marker" mocap="true" pos="0 0 0.3">
      <geom name="target_marker" type="sphere" size="0.03" material="target"/>
    </body>
    <geom name="stand" type="box" pos="0 0.08 0.5" size="0.04 0.04 0.5" material="joint"/>
    <body name="upper_arm" pos="0 0 1.0">
      <joint name="shoulder" range="-2.6 2.6"/>
      <geom name="upper_arm" fromto="0 0 0 0 0 -0.30" size="0.03" mass="0.8"/>
      <body name="forearm" pos="0 0 -0.30">
        <joint name="elbow" range="-2.6 2.6"/>
        <geom name="forearm" fromto="0 0 0 0 0 -0.25" size="0.025" mass="0.6"/>
        <body name="hand" pos="0 0 -0.25">
          <joint name="wrist" range="-2.6 2.6"/>
          <geom name="hand" fromto="0 0 0 0 0 -0.15" size="0.02" mass="0.3"/>
          <site name="fingertip" pos="0 0 -0.15" size="0.015" rgba="0.9 0.9 0.2 1"/>
          <body name="payload" pos="0 0 -0.15">
            <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>
            <geom name="payload" type="sphere" size="0.035" material="payload" rgba="0.55 0.55 0.58 0" mass="0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <!-- "Halted" joints: inactive until the locked_joint perturbation switches one on. -->
    <joint name="lock_shoulder" joint1="shoulder" active="false" solref="0.005 1"/>
    <joint name="lock_elbow" joint1="elbow" active="false" solref="0.005 1"/>
    <joint name="lock_wrist" joint1="wrist" active="false" solref="0.005 1"/>
  </equality>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="10"/>
    <motor name="elbow" joint="elbow" gear="4"/>
    <motor name="wrist" joint="wrist" gear="1.5"/>
  </actuator>
</mujoco>
