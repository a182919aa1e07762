<!-- Hot-stick U-tool (fork) for ball-and-socket couplings, thesis Section 4.2, Fig. 4.3(d).
     Attach to the end of a hot stick with MjSpec.attach. Frame: origin = `mount` (the stick's
     end), stick axis +x; a horizontal fork with two prongs along +x, 72 mm apart, straddles a
     socket's housing (r 32 mm) under its collar (r 52 mm): lifting pushes on the collar, sideways
     motion pushes the housing. Units: m, kg. See README.md. -->
<mujoco model="u_tool">
  <default>
    <default class="u_tool">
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
    <body name="u_tool" childclass="u_tool">
      <site name="mount"/>
      <geom class="visual" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" material="tool_fitting"/>
      <geom class="collision" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" density="2700"/>
      <!-- Stem, bridge (96 mm wide) and two 12 x 12 mm prongs, 228 mm long: the
           bridge and the fitting then stay clear of a pulled-out cotter key (eye up to 0.19 m
           off the socket axis). -->
      <geom class="visual" type="box" size="0.006 0.006 0.006" pos="0.046 0 0"
            material="tool_steel"/>
      <geom class="visual" type="box" size="0.006 0.048 0.006" pos="0.056 0 0"
            material="tool_steel"/>
      <geom class="visual" type="box" size="0.114 0.006 0.006" pos="0.176 0.042 0"
            material="tool_steel"/>
      <geom class="visual" type="box" size="0.114 0.006 0.006" pos="0.176 -0.042 0"
            material="tool_steel"/>
      <geom class="collision" type="box" size="0.006 0.006 0.006" pos="0.046 0 0"/>
      <geom class="collision" type="box" size="0.006 0.048 0.006" pos="0.056 0 0"/>
      <geom name="u_prong_left" class="collision" type="box" size="0.114 0.006 0.006"
            pos="0.176 0.042 0"/>
      <geom name="u_prong_right" class="collision" type="box" size="0.114 0.006 0.006"
            pos="0.176 -0.042 0"/>
      <!-- Working point between the prongs, on their mid-plane: put it at a socket's
           *_socket_target site (the prong tops then touch the collar). -->
      <site name="tool_tip" pos="0.25 0 0"/>
    </body>
  </worldbody>
</mujoco>
