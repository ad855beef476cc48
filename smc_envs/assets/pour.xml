<!-- Pour: the 7-joint arm (arm7.xml) on a pedestal beside a table (top 0.7 m high), its shoulder
     0.35 m above the table top, holds a bottle (a weld to the hand, set at reset). The bottle
     is hollow, built from primitives: a floor disc, 8 wall segments (inner apothem 0.04 m, up
     to 0.112 m), a shoulder: a cone of 8 segments at 45 degrees, and a neck of 8 segments (inner
     apothem 0.024 m, from 0.128 m up to the mouth at 0.16 m), so the particles flow out a few
     at a time, and all of them once the bottle is tilted beyond 135 degrees (the cone then
     slopes down to the neck everywhere). Few segments and the
     CG solver keep the step cheap (particle contacts dominate its cost).
     The task (smc_envs/pour.py) adds the rest with mujoco.MjSpec when it builds the model:
     the mug shapes (static bodies, the inactive ones parked under the floor) and the
     n_particles "liquid" spheres (free bodies, class "particle" below).
     Collision bits: 1 the table, the ground and the mugs; 2 the arm's links (arm7_defaults.xml);
     4 the bottle; 8 the particles. The particles collide with each other, the bottle, the
     table, the ground and the mugs (not with the arm); the bottle with the particles only: a
     welded bottle pressed into the table by the stiff servos would take huge contact forces
     and make the simulation unstable (it passes through the table and the mugs instead; the
     arm's links still collide with both).
     Particles and the bottle are frictionless (condim 1: a liquid slides), the table and the
     mugs have friction (condim 3), and the particles' free joints carry a little damping (a
     viscous drag), so that spilled particles come to rest. Timestep 2 ms; every contact's
     solref is 0.004 s, twice the timestep, so particles cannot explode or tunnel. -->
<mujoco model="pour">
  <include file="common_visual.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81" solver="CG" iterations="20" ls_iterations="10">
    <flag energy="disable" frictionloss="disable"/>
  </option>
  <visual>
    <map znear="0.02" zfar="8"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <include file="arm7_defaults.xml"/>
    <default class="table">
      <geom contype="1" conaffinity="9" condim="3" solref="0.004 1" friction="0.6 0.005 0.0001" material="wood"/>
    </default>
    <default class="mug">
      <geom type="box" contype="1" conaffinity="9" condim="3" solref="0.004 1" friction="0.5 0.005 0.0001" rgba="0.9 0.15 0.1 1"/>
    </default>
    <default class="bottle">
      <geom type="box" contype="4" conaffinity="8" condim="1" solref="0.004 1" density="600" rgba="0.55 0.8 0.9 0.45"/>
    </default>
    <default class="particle">
      <joint type="free" damping="0.003"/>
      <geom type="sphere" size="0.008" contype="8" conaffinity="13" condim="1" solref="0.004 1" density="1000"
            rgba="0.15 0.4 0.95 1"/>
    </default>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="3 3 0.05" rgba="0 0 0 0" group="3" class="table"/>
    <geom name="pedestal" type="cylinder" pos="0 0 0.49" size="0.08 0.49" material="joint"/>
    <body name="arm_mount" pos="0 0 1.05">
      <include file="arm7.xml"/>
    </body>
    <body name="table" pos="0.55 0 0">
      <geom name="table_top" type="box" pos="0 0 0.68" size="0.45 0.5 0.02" class="table"/>
      <geom name="table_leg0" type="box" pos="0.4 0.45 0.33" size="0.025 0.025 0.33" material="wood"/>
      <geom name="table_leg1" type="box" pos="0.4 -0.45 0.33" size="0.025 0.025 0.33" material="wood"/>
      <geom name="table_leg2" type="box" pos="-0.4 0.45 0.33" size="0.025 0.025 0.33" material="wood"/>
      <geom name="table_leg3" type="box" pos="-0.4 -0.45 0.33" size="0.025 0.025 0.33" material="wood"/>
    </body>
    <!-- The bottle's frame: origin at the centre of its base, z along its axis. Placed in the hand at every reset. -->
    <body name="bottle" pos="0.4 0 0.91">
      <freejoint name="bottle"/>
      <geom name="bottle_floor" class="bottle" type="cylinder" pos="0 0 0.004" size="0.048 0.004"/>
      <replicate count="8" euler="0 0 0.7853982">
        <geom name="bottle_wall" class="bottle" pos="0.043 0 0.064" size="0.003 0.0195 0.056"/>
      </replicate>
      <replicate count="8" euler="0 0 0.7853982">  <!-- a cone at 45 degrees, from the walls in to the neck -->
        <geom name="bottle_shoulder" class="bottle" pos="0.0324 0 0.1224" euler="0 -0.7853982 0" size="0.002 0.019 0.0145"/>
      </replicate>
      <replicate count="8" euler="0 0 0.7853982">
        <geom name="bottle_neck" class="bottle" pos="0.026 0 0.144" size="0.002 0.012 0.016"/>
      </replicate>
    </body>
    <camera name="observer" pos="1.25 -0.85 1.4" xyaxes="0.75 0.662 0 -0.31 0.351 0.884" fovy="50"/>
  </worldbody>
  <equality>
    <weld name="hold" body1="wrist_roll_link" body2="bottle" solref="0.004 1" solimp="0.95 0.99 0.001"/>
  </equality>
  <actuator>
    <include file="arm7_actuators.xml"/>
  </actuator>
</mujoco>
