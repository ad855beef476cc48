<!-- Defaults of the 7-joint arm (arm7.xml): include inside the task's <default>. Links are
     capsules that collide with the scene (contype 1) but not with each other; the fingers
     collide with objects (condim 4: torsional friction, for turning a cap). -->
<mujoco>
  <default class="arm7">
    <joint type="hinge" damping="1.0" armature="0.02"/>
    <geom contype="0" conaffinity="0" material="robot"/>
    <default class="arm7_link">
      <geom type="capsule" contype="2" conaffinity="1"/>
    </default>
    <default class="arm7_finger">
      <joint type="slide" damping="5" armature="0.01"/>
      <geom type="box" material="joint" contype="2" conaffinity="1" condim="4" friction="1.5 0.02 0.002"/>
    </default>
  </default>
</mujoco>
