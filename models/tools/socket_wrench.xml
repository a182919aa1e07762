<!-- Hot-stick crank wrench for the nut's crank lever, thesis Section 4.2, Fig. 4.3(a): "loosen /
     tighten a nut", a circle fixture in a horizontal plane. Attach to the end of a hot stick with
     MjSpec.attach. Frame: origin = `mount` (the stick's end), stick axis +x, +z up with the stick
     level. A round cup, open downward, hangs 0.13 m beyond the mount; lowered over the nut lever's
     vertical handle pin, it turns the nut when the tool tip moves round the horizontal circle about
     the bolt, by translation only (no roll). The pin turns freely inside the cup, so the tool keeps
     its heading. Units: m, kg. See README.md. (File and body keep the name `socket_wrench`.) -->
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
      <!-- Splined fitting (aluminium). -->
      <geom class="visual" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" material="tool_fitting"/>
      <geom class="collision" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" density="2700"/>
      <!-- 12 mm square arm out to the cup, its underside 10 mm below the stick's axis. -->
      <geom class="visual" type="box" size="0.045 0.006 0.006" pos="0.085 0 -0.004"
            material="tool_steel"/>
      <geom class="collision" type="box" size="0.045 0.006 0.006" pos="0.085 0 -0.004"/>
      <!-- Cup roof (underside at z = -0.010). -->
      <geom class="visual" type="cylinder" size="0.015 0.002" pos="0.13 0 -0.008"
            material="tool_steel"/>
      <geom class="collision" type="cylinder" size="0.015 0.002" pos="0.13 0 -0.008"/>
      <!-- Cup wall, 30 mm deep (z -0.010 to -0.040): twelve 3 mm boxes whose inner faces are
           12 mm from the cup's vertical axis (6 mm clearance round a 12 mm pin: room for the
           arm's few-mm tracking error when the cup is lowered onto the pin; the nut lags the
           tool by up to 6°). -->
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.14304 0.00349 -0.025"
            quat="0.9914449 0 0 0.1305262" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.13955 0.00955 -0.025"
            quat="0.9238795 0 0 0.3826834" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.13349 0.01304 -0.025"
            quat="0.7933533 0 0 0.6087614" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.12651 0.01304 -0.025"
            quat="0.6087614 0 0 0.7933533" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.12045 0.00955 -0.025"
            quat="0.3826834 0 0 0.9238795" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.11696 0.00349 -0.025"
            quat="0.1305262 0 0 0.9914449" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.11696 -0.00349 -0.025"
            quat="0.1305262 0 0 -0.9914449" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.12045 -0.00955 -0.025"
            quat="0.3826834 0 0 -0.9238795" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.12651 -0.01304 -0.025"
            quat="0.6087614 0 0 -0.7933533" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.13349 -0.01304 -0.025"
            quat="0.7933533 0 0 -0.6087614" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.13955 -0.00955 -0.025"
            quat="0.9238795 0 0 -0.3826834" material="tool_steel"/>
      <geom class="visual" type="box" size="0.0015 0.0040 0.015" pos="0.14304 -0.00349 -0.025"
            quat="0.9914449 0 0 -0.1305262" material="tool_steel"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.14304 0.00349 -0.025"
            quat="0.9914449 0 0 0.1305262"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.13955 0.00955 -0.025"
            quat="0.9238795 0 0 0.3826834"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.13349 0.01304 -0.025"
            quat="0.7933533 0 0 0.6087614"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.12651 0.01304 -0.025"
            quat="0.6087614 0 0 0.7933533"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.12045 0.00955 -0.025"
            quat="0.3826834 0 0 0.9238795"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.11696 0.00349 -0.025"
            quat="0.1305262 0 0 0.9914449"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.11696 -0.00349 -0.025"
            quat="0.1305262 0 0 -0.9914449"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.12045 -0.00955 -0.025"
            quat="0.3826834 0 0 -0.9238795"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.12651 -0.01304 -0.025"
            quat="0.6087614 0 0 -0.7933533"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.13349 -0.01304 -0.025"
            quat="0.7933533 0 0 -0.6087614"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.13955 -0.00955 -0.025"
            quat="0.9238795 0 0 -0.3826834"/>
      <geom class="collision" type="box" size="0.0015 0.0040 0.015" pos="0.14304 -0.00349 -0.025"
            quat="0.9914449 0 0 -0.1305262"/>
      <!-- Working point on the cup's axis, 11 mm above its mouth: the centre of the 22 mm of
           handle pin the cup covers when the pin's top is 8 mm below the roof. Put it at the
           liveline `nut_handle` site. -->
      <site name="tool_tip" pos="0.13 0 -0.029"/>
    </body>
  </worldbody>
</mujoco>
