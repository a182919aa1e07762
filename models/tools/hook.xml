<!-- Hot-stick hook (cotter-key puller), thesis Section 4.2, Fig. 4.3(b, c). Attach to the end of a
     hot stick with MjSpec.attach. Frame: origin = `mount` (the stick's end), stick axis +x, the
     hook extends beyond the stick end along +x and its finger points down (-z). Units: m, kg.
     Catch the cotter key's eye from above, then pull along -x. See README.md. -->
<mujoco model="hook">
  <default>
    <default class="hook">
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
    <body name="hook" childclass="hook">
      <site name="mount"/>
      <!-- Universal splined fitting (aluminium) clamped on the stick's end. -->
      <geom class="visual" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" material="tool_fitting"/>
      <geom class="collision" type="cylinder" size="0.02 0.02" pos="0.02 0 0"
            quat="0.7071068 0 0.7071068 0" density="2700"/>
      <!-- Shank (16 mm steel rod) and finger (10 mm, 35 mm long, pointing down; short
           enough to pass between a cotter eye and the insulator shed above it). -->
      <geom class="visual" type="capsule" size="0.008" fromto="0.04 0 0 0.12 0 0"
            material="tool_steel"/>
      <geom class="visual" type="capsule" size="0.005" fromto="0.12 0 0 0.12 0 -0.03"
            material="tool_steel"/>
      <geom class="collision" type="capsule" size="0.008" fromto="0.04 0 0 0.12 0 0"/>
      <geom name="hook_finger" class="collision" type="capsule" size="0.005"
            fromto="0.12 0 0 0.12 0 -0.03"/>
      <!-- Catch point: put it at a cotter key's eye centre (e.g. site upper_pin_axis). -->
      <site name="tool_tip" pos="0.12 0 -0.025"/>
    </body>
  </worldbody>
</mujoco>
