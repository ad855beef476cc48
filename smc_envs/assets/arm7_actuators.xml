<!-- The 7-joint arm's servos (arm7.xml): stiff, critically damped position servos, fast enough to
     throw (a 1 rad step of the shoulder settles in about 0.1 s), and one per finger (the task
     drives both with the same opening, m). -->
<mujoco>
  <position name="shoulder_pan" joint="shoulder_pan" kp="3000" dampratio="1" ctrlrange="-1.7 1.7" forcerange="-300 300"/>
  <position name="shoulder_lift" joint="shoulder_lift" kp="3000" dampratio="1" ctrlrange="-1.6 1.4" forcerange="-300 300"/>
  <position name="upper_arm_roll" joint="upper_arm_roll" kp="1000" dampratio="1" ctrlrange="-1.6 1.6" forcerange="-150 150"/>
  <position name="elbow_flex" joint="elbow_flex" kp="2000" dampratio="1" ctrlrange="-0.2 2.4" forcerange="-200 200"/>
  <position name="forearm_roll" joint="forearm_roll" kp="300" dampratio="1" ctrlrange="-3.1416 3.1416" forcerange="-50 50"/>
  <position name="wrist_flex" joint="wrist_flex" kp="300" dampratio="1" ctrlrange="-2.0 2.0" forcerange="-50 50"/>
  <position name="wrist_roll" joint="wrist_roll" kp="100" dampratio="1" ctrlrange="-6.2832 6.2832" forcerange="-20 20"/>
  <position name="finger_left" joint="finger_left" kp="400" dampratio="1" ctrlrange="0 0.05" forcerange="-40 40"/>
  <position name="finger_right" joint="finger_right" kp="400" dampratio="1" ctrlrange="0 0.05" forcerange="-40 40"/>
</mujoco>
