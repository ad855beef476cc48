<!-- The camera head's position servos (see camera_head.xml), critically damped: a 0.1 rad
     (5.7 degree) shift settles to within 0.001 degree in 0.1 s, a 10 degree one in 0.25 s. -->
<mujoco>
  <position name="pan" joint="pan" kp="40" dampratio="1" ctrlrange="-0.8727 0.8727"/>
  <position name="tilt" joint="tilt" kp="40" dampratio="1" ctrlrange="-0.6109 0.6109"/>
</mujoco>
