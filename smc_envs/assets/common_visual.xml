<!-- Shared look of every SMC scene: lean lighting for software rendering (no shadows,
     reflections or skybox), one floor, a small palette of materials. -->
<mujoco>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.77"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
    <material name="robot" rgba="0.25 0.35 0.55 1" reflectance="0"/>
    <material name="joint" rgba="0.15 0.15 0.18 1" reflectance="0"/>
    <material name="target" rgba="0.2 0.8 0.3 0.35" reflectance="0"/>
    <material name="setpoint" rgba="0.1 0.85 0.25 1" reflectance="0"/>
    <material name="wood" rgba="0.70 0.52 0.32 1" reflectance="0"/>
    <material name="ball" rgba="0.90 0.25 0.15 1" reflectance="0"/>
    <material name="human" rgba="0.85 0.65 0.50 1" reflectance="0"/>
    <material name="payload" rgba="0.55 0.55 0.58 1" reflectance="0"/>
  </asset>
  <worldbody>
    <light name="top" pos="0 0 4" dir="0 0 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="floor" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
