<!-- The 2-joint pan-tilt camera head every camera task shares: include it inside the task's
     mount body (which places and orients it) and camera_head_actuators.xml inside <actuator>.
     In the mount's frame: the pan joint turns about z (positive: to the left, +-50 degrees),
     the tilt joint about the head's y axis (positive: up, +-35 degrees); the eye camera sits
     6 cm in front of the tilt axis and 2 cm above it, looking along +x at pan = tilt = 0,
     45 degrees of vertical field of view. Gravity-compensated; position servos. -->
<mujoco>
  <body name="head_pan" gravcomp="1">
    <joint name="pan" type="hinge" axis="0 0 1" range="-0.8727 0.8727" damping="0.02" armature="0.002"/>
    <geom name="neck" type="cylinder" size="0.03 0.03" pos="0 0 -0.05" material="joint" mass="0.2" contype="0" conaffinity="0"/>
    <body name="head_tilt" gravcomp="1">
      <joint name="tilt" type="hinge" axis="0 -1 0" range="-0.6109 0.6109" damping="0.02" armature="0.002"/>
      <geom name="head" type="box" size="0.03 0.07 0.04" pos="-0.01 0 0.02" material="robot" mass="0.3" contype="0" conaffinity="0"/>
      <camera name="eye" pos="0.06 0 0.02" xyaxes="0 -1 0 0 0 1" fovy="45"/>
    </body>
  </body>
</mujoco>
