<!-- GazeForwardModel: the pan-tilt camera head (camera_head.xml) in a closed 6 x 6 x 3 m room,
     its mount upright 1.2 m above the floor, so the eye looks along +x at pan = tilt = 0.
     The control step lasts until the head has settled.
     On reset the task re-draws the wall patches and the objects (positions, sizes, colours),
     the target and the moving ball's track phase: the geoms here are placeholders. -->
<mujoco model="gaze">
  <include file="common_visual.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <map znear="0.004" zfar="2"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="wall">
      <geom type="box" material="wall"/>
    </default>
    <default class="patch">
      <geom type="box" size="0.1 0.1 0.004" rgba="0.5 0.5 0.5 1"/>
    </default>
  </default>
  <asset>
    <material name="wall" rgba="0.62 0.60 0.56 1" reflectance="0"/>
  </asset>
  <worldbody>
    <!-- the room (floor from common_visual.xml) -->
    <geom name="wall_front" class="wall" pos="3.05 0 1.5" size="0.05 3 1.5"/>
    <geom name="wall_back" class="wall" pos="-3.05 0 1.5" size="0.05 3 1.5"/>
    <geom name="wall_left" class="wall" pos="0 3.05 1.5" size="3 0.05 1.5"/>
    <geom name="wall_right" class="wall" pos="0 -3.05 1.5" size="3 0.05 1.5"/>
    <geom name="ceiling" class="wall" pos="0 0 3.05" size="3 3 0.05" rgba="0.75 0.75 0.73 1"/>
    <!-- texture patches on the walls and objects on the floor: placed by the task on reset -->
    <geom name="patch0" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch1" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch2" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch3" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch4" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch5" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch6" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch7" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch8" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch9" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch10" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch11" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch12" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch13" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch14" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch15" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch16" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch17" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch18" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch19" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch20" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch21" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch22" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch23" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch24" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch25" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch26" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch27" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch28" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch29" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch30" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch31" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch32" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch33" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch34" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch35" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch36" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch37" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch38" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch39" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch40" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch41" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch42" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch43" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch44" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch45" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch46" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch47" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch48" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch49" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch50" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch51" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch52" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch53" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch54" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch55" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch56" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch57" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch58" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch59" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch60" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch61" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch62" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="patch63" class="patch" pos="2.99 0 1" euler="0 1.5708 0"/>
    <geom name="object0" type="box" pos="2 0.8 0.15" size="0.15 0.15 0.15" rgba="0.3 0.5 0.8 1"/>
    <geom name="object1" type="cylinder" pos="2 -0.8 0.2" size="0.12 0.2" rgba="0.8 0.7 0.2 1"/>
    <geom name="object2" type="sphere" pos="2.3 0 0.18" size="0.18" rgba="0.5 0.8 0.4 1"/>
    <geom name="object3" type="box" pos="2.5 1.5 0.3" size="0.1 0.25 0.3" rgba="0.7 0.3 0.6 1"/>

    <!-- the salient target (bring it to the fovea) and the ball that moves on its own -->
    <body name="target" mocap="true" pos="2 0 1.2">
      <geom name="target" type="sphere" size="0.05" rgba="0.95 0.1 0.1 1"/>
    </body>
    <body name="mover" mocap="true" pos="0 0 -5">
      <geom name="mover" type="sphere" size="0.09" rgba="0.1 0.3 0.95 1"/>
    </body>

    <!-- the head on its pedestal -->
    <geom name="pedestal" type="cylinder" pos="0 0 0.55" size="0.05 0.55" material="joint"/>
    <body name="head_mount" pos="0 0 1.2">
      <include file="camera_head.xml"/>
    </body>
  </worldbody>
  <actuator>
    <include file="camera_head_actuators.xml"/>
  </actuator>
</mujoco>
