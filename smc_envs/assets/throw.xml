<!-- Throw: the 7-joint arm (arm7.xml) on a pedestal, its shoulder 1.3 m above the floor,
     holds a ball (a weld to the grip site's body, switched off at the release); three round
     bins (inner radius 0.2 m, walls 0.16 m high, 16 wall segments each) stand on the floor
     1 to 3 m ahead, the red one the target; the task places them at every reset. The ball,
     the bins and the floor collide; the arm's links collide with the floor only.
     Timestep 2 ms; contact-critical geoms use solref 0.004 (twice the timestep) so the
     fast ball cannot pass through a wall. -->
<mujoco model="throw">
  <include file="common_visual.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <map znear="0.02" zfar="12"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <include file="arm7_defaults.xml"/>
    <default class="bin">
      <geom contype="1" conaffinity="1" solref="0.004 1" friction="0.8 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="6 6 0.05" rgba="0 0 0 0" group="3" contype="1" conaffinity="1" solref="0.004 1"/>
    <geom name="pedestal" type="cylinder" pos="0 0 0.6" size="0.1 0.6" material="joint"/>
    <body name="arm_mount" pos="0 0 1.3">
      <include file="arm7.xml"/>
    </body>
    <body name="ball" pos="0.951 0 1.3">
      <freejoint name="ball"/>
      <geom name="ball" type="sphere" size="0.03" mass="0.1" rgba="0.95 0.85 0.1 1" contype="1" conaffinity="1" solref="0.004 1"
            friction="0.8 0.005 0.0001"/>
    </body>
    <body name="bin0" pos="1.5 -0.8 0">  <!-- red: the target; placed at every reset -->
      <geom name="bin0_floor" type="cylinder" pos="0 0 0.005" size="0.22 0.005" rgba="0.9 0.12 0.1 1" class="bin"/>
      <replicate count="16" euler="0 0 22.5">
        <geom name="bin0_wall" type="box" pos="0.2075 0 0.08" size="0.0075 0.045 0.08" rgba="0.9 0.12 0.1 1" class="bin"/>
      </replicate>
    </body>
    <body name="bin1" pos="2.1 0.0 0">  <!-- green; placed at every reset -->
      <geom name="bin1_floor" type="cylinder" pos="0 0 0.005" size="0.22 0.005" rgba="0.15 0.7 0.2 1" class="bin"/>
      <replicate count="16" euler="0 0 22.5">
        <geom name="bin1_wall" type="box" pos="0.2075 0 0.08" size="0.0075 0.045 0.08" rgba="0.15 0.7 0.2 1" class="bin"/>
      </replicate>
    </body>
    <body name="bin2" pos="2.7 0.8 0">  <!-- blue; placed at every reset -->
      <geom name="bin2_floor" type="cylinder" pos="0 0 0.005" size="0.22 0.005" rgba="0.15 0.3 0.9 1" class="bin"/>
      <replicate count="16" euler="0 0 22.5">
        <geom name="bin2_wall" type="box" pos="0.2075 0 0.08" size="0.0075 0.045 0.08" rgba="0.15 0.3 0.9 1" class="bin"/>
      </replicate>
    </body>
    <camera name="observer" pos="-1.0 0 2.4" xyaxes="0 -1 0 0.707 0 0.707" fovy="60"/>
  </worldbody>
  <equality>
    <weld name="hold" body1="wrist_roll_link" body2="ball" solref="0.004 1" solimp="0.95 0.99 0.001"/>
  </equality>
  <actuator>
    <include file="arm7_actuators.xml"/>
  </actuator>
</mujoco>
