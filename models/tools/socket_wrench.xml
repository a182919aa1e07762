<!-- Hot-stick socket wrench for a 24 mm A/F (M16) nut, thesis Section 4.2, Fig. 4.3(a). Attach to
     the end of a hot stick with MjSpec.attach. Frame: origin = `mount` (the stick's end), stick
     axis +x; the hexagonal socket opens towards +x and turns the nut by rolling about +x. Its
     flats face +-y at zero roll, like the nut's at zero turn. Units: m, kg. See README.md. -->
<mujoco model="socket_wrench">
  <default>
    <default class="socket_wrench">
      <site group="4" size="0.005" rgba="0.1 0.9 0.1 1"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1" condim="3" friction="0.6 0.005 0.0001"
              density="7850" solref="0.004 1" solimp="0.99 0.999 0.0005"
              rgba="0.2 0.2 0.8 0.4"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="tool_steel" rgba="0.55 0.56 0.6 1" specular="0.6" shininess="0.6"/>
    <material name="tool_fitting" rgba="0.75 0.75 0.78 1" specular="0.5"/>
  </asset>

  <worldbody>
    <body name="socket_wrench" childclass="socket_wrench">
      <site name="mount"/>
      <geom class="visual" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" material="tool_fitting"/>
      <geom class="collision" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" density="2700"/>
      <!-- Drive shaft and the socket's closed end. -->
      <geom class="visual" type="cylinder" size="0.01 0.009" pos="0.049 0 0"
            quat="0.7071068 0 0.7071068 0" material="tool_steel"/>
      <geom class="visual" type="cylinder" size="0.0175 0.002" pos="0.06 0 0"
            quat="0.7071068 0 0.7071068 0" material="tool_steel"/>
      <geom class="collision" type="cylinder" size="0.01 0.009" pos="0.049 0 0"
            quat="0.7071068 0 0.7071068 0"/>
      <geom class="collision" type="cylinder" size="0.0175 0.002" pos="0.06 0 0"
            quat="0.7071068 0 0.7071068 0"/>
      <!-- Hexagonal socket, 35 mm deep: six 4 mm walls whose inner faces are 12.25 mm from the
           axis (0.25 mm clearance on the nut's flats, about 2 deg of backlash). -->
      <geom class="visual" type="box" size="0.0175 0.002 0.01107" pos="0.0775 0.01425 0"
            material="tool_steel"/>
      <geom class="visual" type="box" size="0.0175 0.002 0.01107" pos="0.0775 0.00713 0.01234"
            quat="0.8660254 0.5 0 0" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0175 0.002 0.01107" pos="0.0775 -0.00712 0.01234"
            quat="0.5 0.8660254 0 0" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0175 0.002 0.01107" pos="0.0775 -0.01425 0"
            quat="0 1 0 0" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0175 0.002 0.01107" pos="0.0775 -0.00713 -0.01234"
            quat="-0.5 0.8660254 0 0" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0175 0.002 0.01107" pos="0.0775 0.00713 -0.01234"
            quat="-0.8660254 0.5 0 0" material="tool_steel"/>
      <geom class="collision" type="box" size="0.0175 0.002 0.01107" pos="0.0775 0.01425 0"/>
      <geom class="collision" type="box" size="0.0175 0.002 0.01107" pos="0.0775 0.00713 0.01234"
            quat="0.8660254 0.5 0 0"/>
      <geom class="collision" type="box" size="0.0175 0.002 0.01107"
            pos="0.0775 -0.00712 0.01234" quat="0.5 0.8660254 0 0"/>
      <geom class="collision" type="box" size="0.0175 0.002 0.01107" pos="0.0775 -0.01425 0"
            quat="0 1 0 0"/>
      <geom class="collision" type="box" size="0.0175 0.002 0.01107"
            pos="0.0775 -0.00713 -0.01234" quat="-0.5 0.8660254 0 0"/>
      <geom class="collision" type="box" size="0.0175 0.002 0.01107"
            pos="0.0775 0.00713 -0.01234" quat="-0.8660254 0.5 0 0"/>
      <!-- Working point on the axis, 3.5 mm inside the mouth (x = 0.095): at the nut_center site
           (centre of a 13 mm nut) the socket covers 10 mm of the nut and its mouth stays 3 mm off
           the face the nut is seated on. -->
      <site name="tool_tip" pos="0.0915 0 0"/>
    </body>
  </worldbody>
</mujoco>
