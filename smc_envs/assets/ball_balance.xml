<!-- BallBalance: a 1 m plank carried by a robot (left end, x = 0) and a human partner
     (right end, x = 1). Both ends are held at 1 m height at rest.
     - robot_lift: the robot end's vertical slide, driven by an integrated-velocity servo
       (ctrl = vertical velocity in m/s, the servo target integrates it);
     - plank_pitch: the plank's free hinge at the robot's gripper; a positive angle lowers
       the human end; the force sensor at the "wrist" site reads what the gripper carries;
     - ball_slide: the ball rolling in the plank's groove, 0 at the plank centre. Rolling
       without slipping is modelled by the joint's armature: a solid ball's rotational
       inertia over r^2 (2/5 m), so that it accelerates at 5/7 g sin(angle);
     - human_lift: the partner's hand, a vertical servo acting at the plank's far end
       (it exerts no horizontal force, so the hand yields as the plank tilts). -->
<mujoco model="ball_balance">
  <include file="common_visual.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <!-- The pixel observation's camera: the plank fills the frame, seen from above its front edge so
         that the ball's position along it and the set-point marker read at 64x64. -->
    <camera name="observer" pos="0.5 -1.0 1.75" xyaxes="1 0 0 0 0.77 1" fovy="48"/>
    <geom name="robot_base" type="box" pos="-0.15 0 0.45" size="0.08 0.08 0.45" material="robot"/>
    <geom name="human_body" type="capsule" fromto="1.2 0 0.1 1.2 0 1.5" size="0.1" material="human"/>
    <body name="robot_hand" pos="0 0 1.0">
      <joint name="robot_lift" type="slide" axis="0 0 1" range="-0.3 0.3" damping="180"/>
      <geom name="robot_arm" type="capsule" fromto="-0.15 0 -0.02 0 0 0" size="0.03" mass="2.0" material="robot"/>
      <geom name="gripper" type="box" pos="0 0 0" size="0.03 0.06 0.03" mass="0.2" material="joint"/>
      <body name="plank" pos="0 0 0">
        <joint name="plank_pitch" type="hinge" axis="0 1 0" damping="0.05"/>
        <site name="wrist" pos="0 0 0" size="0.02"/>
        <geom name="plank" type="box" pos="0.5 0 0" size="0.5 0.05 0.01" mass="1.0" material="wood"/>
        <geom name="groove_left" type="box" pos="0.5 0.035 0.02" size="0.5 0.006 0.01" mass="0" material="wood"/>
        <geom name="groove_right" type="box" pos="0.5 -0.035 0.02" size="0.5 0.006 0.01" mass="0" material="wood"/>
        <site name="human_grip" pos="1.0 0 0" size="0.01"/>
        <geom name="human_hand" type="sphere" pos="1.02 0 0" size="0.04" mass="0" material="human"/>
        <!-- The human's set-point: moved along the plank (site_pos x = 0.5 + set-point) when it changes. -->
        <site name="setpoint_marker" type="box" pos="0.5 0 0.045" size="0.015 0.055 0.04" material="setpoint"/>
        <body name="ball" pos="0.5 0 0.035">
          <joint name="ball_slide" type="slide" axis="1 0 0" damping="0.002" armature="0.04"/>
          <geom name="ball" type="sphere" size="0.025" mass="0.1" material="ball"/>
          <!-- Drawn only in pixel observations (geom group 3): the ball at a size that reads at 64x64. -->
          <geom name="ball_marker" type="sphere" size="0.045" mass="0" group="3" material="ball"/>
        </body>
      </body>
    </body>
    <site name="human_rest" pos="1.0 0 1.0" size="0.01"/>
  </worldbody>
  <actuator>
    <intvelocity name="robot_lift" joint="robot_lift" kp="3000" actrange="-0.3 0.3" ctrlrange="-1 1"/>
    <!-- The human's hand: a vertical spring-damper on the plank's end toward a target height
         offset from human_rest (a Cartesian servo through a site transmission). -->
    <position name="human_lift" site="human_grip" refsite="human_rest" gear="0 0 1 0 0 0" kp="500" kv="25" ctrlrange="-0.3 0.3"/>
  </actuator>
  <sensor>
    <force name="wrist_force" site="wrist"/>
  </sensor>
</mujoco>
