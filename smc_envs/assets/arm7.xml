<!-- The PR2-like 7-joint arm with a two-finger gripper that Throw, Screw and Pour share.
     Include it inside the task's mount body (which places it: the shoulder is at the mount's
     origin) with arm7_defaults.xml inside <default> and arm7_actuators.xml inside <actuator>.
     In the mount's frame, at all joint angles 0 the arm points straight forward (+x):
     shoulder_pan about z (positive: to the left), shoulder_lift about y (positive: down),
     upper_arm_roll about the upper arm, elbow_flex about y (positive: down), forearm_roll
     about the forearm, wrist_flex about y (positive: down), wrist_roll about the hand.
     Proportions of Gymnasium's Pusher-v5 (the PR2's): a 0.1 m shoulder offset, a 0.4 m upper
     arm, 0.321 m from elbow to wrist; the fingertips 0.16 m beyond the wrist. Gravity-
     compensated; the site "grip" is the point between the fingertips. -->
<mujoco>
  <body name="shoulder_pan_link" childclass="arm7" gravcomp="1">
    <joint name="shoulder_pan" axis="0 0 1" range="-1.7 1.7"/>
    <geom name="shoulder" type="sphere" size="0.08" material="joint" mass="3"/>
    <body name="shoulder_lift_link" pos="0.1 0 0" gravcomp="1">
      <inertial pos="0 0 0" mass="0.2" diaginertia="2e-3 2e-3 2e-3"/>
      <joint name="shoulder_lift" axis="0 1 0" range="-1.6 1.4"/>
      <body name="upper_arm_roll_link" gravcomp="1">
        <joint name="upper_arm_roll" axis="1 0 0" range="-1.6 1.6"/>
        <geom name="upper_arm" class="arm7_link" fromto="0.06 0 0 0.4 0 0" size="0.05" mass="2"/>
        <body name="elbow_flex_link" pos="0.4 0 0" gravcomp="1">
          <joint name="elbow_flex" axis="0 1 0" range="-0.2 2.4"/>
          <geom name="elbow" type="sphere" size="0.055" material="joint" mass="0.3"/>
          <body name="forearm_roll_link" gravcomp="1">
            <joint name="forearm_roll" axis="1 0 0" range="-3.1416 3.1416"/>
            <geom name="forearm" class="arm7_link" fromto="0.05 0 0 0.29 0 0" size="0.04" mass="1.2"/>
            <body name="wrist_flex_link" pos="0.321 0 0" gravcomp="1">
              <joint name="wrist_flex" axis="0 1 0" range="-2.0 2.0"/>
              <geom name="wrist" type="sphere" size="0.035" material="joint" mass="0.2"/>
              <body name="wrist_roll_link" gravcomp="1">
                <joint name="wrist_roll" axis="1 0 0" range="-6.2832 6.2832"/>
                <geom name="palm" type="box" pos="0.055 0 0" size="0.02 0.055 0.025" mass="0.3"/>
                <body name="finger_left" pos="0.095 0.012 0" gravcomp="1">
                  <joint name="finger_left" class="arm7_finger" axis="0 1 0" range="0 0.05"/>
                  <geom name="finger_left" class="arm7_finger" pos="0.035 0.006 0" size="0.035 0.006 0.018" mass="0.05"/>
                </body>
                <body name="finger_right" pos="0.095 -0.012 0" gravcomp="1">
                  <joint name="finger_right" class="arm7_finger" axis="0 -1 0" range="0 0.05"/>
                  <geom name="finger_right" class="arm7_finger" pos="0.035 -0.006 0" size="0.035 0.006 0.018" mass="0.05"/>
                </body>
                <site name="grip" pos="0.13 0 0" size="0.008" rgba="1 1 1 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</mujoco>
