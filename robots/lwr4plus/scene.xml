<!-- The teaching cell: the LWR 4+ mounted on a work table (mounting face = world origin, table top at z = 0),
     the floor 0.75 m below, a light. Contacts are off for the arm (see README.md). -->
<mujoco model="lwr4plus scene">
  <include file="lwr4plus.xml"/>

  <statistic center="0.4 0 0.4" extent="1.2"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-25" offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
    <material name="table" rgba="0.55 0.45 0.35 1"/>
  </asset>

  <worldbody>
    <light pos="0 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" pos="0 0 -0.75" material="groundplane"
          contype="0" conaffinity="0"/>
    <geom name="table_top" type="box" size="0.6 0.5 0.02" pos="0.35 0 -0.02" material="table"
          contype="0" conaffinity="0"/>
    <geom name="table_leg" type="box" size="0.05 0.05 0.365" pos="0.35 0 -0.405" material="table"
          contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
