<!-- The hydraulic arm on the floor, lit; view with `python -m mujoco.viewer --mjcf=scene.xml`.
     The live-line work area (models/liveline/) lies 2-3 m in front of the base (+x), 1.2-1.8 m
     up. The `home` keyframe is in arm.xml. -->
<mujoco model="hydraulic_arm_scene">
  <include file="arm.xml"/>

  <statistic center="1.4 0 1.0" extent="3.0"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="-120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512"
             height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
              reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="1.5 0 4" dir="0 0 -1" directional="true"/>
    <!-- Ground: collides like the hardware (contype 2, conaffinity 1), with the stick
         and the tools only (arm.xml). -->
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="2"
          conaffinity="1"/>
  </worldbody>
</mujoco>
