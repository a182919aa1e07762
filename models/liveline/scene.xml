<!-- Live-line work station on a ground plane: python -m mujoco.viewer --mjcf=scene.xml -->
<mujoco model="liveline_scene">
  <include file="liveline.xml"/>

  <option timestep="0.001"/>

  <statistic center="2.6 0 1.4" extent="1.5"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-15"/>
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
    <light pos="1.5 -1 4" dir="0.3 0.2 -1" directional="true"/>
    <!-- Ground: collides like the hardware (contype 2, conaffinity 1), with the stick
         and the tools only (arm.xml). -->
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="2"
          conaffinity="1"/>
    <camera name="work" pos="1.6 -1.0 1.9" xyaxes="0.7 -0.7 0 0.25 0.25 0.93"/>
  </worldbody>
</mujoco>
