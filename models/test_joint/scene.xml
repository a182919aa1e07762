<!-- One hydraulic joint for controller tests: the shoulder of models/arm (theta2) with everything
     distal locked at the arm's `home` pose and lumped into one rigid link. The shoulder cylinder is
     pinned between the fixed turret and the upper arm (a spatial tendon), exactly as in arm.xml.
     Numbers and their derivation: README.md. Hydraulic parameters (stiction and valve overlap
     on): hydraulics.toml. View with `python -m mujoco.viewer --mjcf=scene.xml`. -->
<mujoco model="test_joint">
  <compiler angle="radian" autolimits="true"/>

  <!-- The hydraulic adapter integrates its own actuator states: single-stage integrator, 1 ms. -->
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="test_joint">
      <!-- As the arm's joints: a little viscous damping, the seal friction is the actuator's. -->
      <joint damping="2" armature="0.01"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" rgba="0.93 0.6 0.1 1"/>
        <default class="visual_dark">
          <geom rgba="0.25 0.25 0.28 1"/>
        </default>
      </default>
      <default class="pin">
        <site group="4" size="0.012" rgba="0.1 0.8 0.1 1"/>
      </default>
      <default class="cylinder">
        <tendon width="0.02" rgba="0.7 0.7 0.75 1"/>
      </default>
    </default>
    <default class="hydraulic">
      <general dyntype="user" actdim="6" gaintype="fixed" gainprm="1" biastype="none"
               ctrllimited="true" ctrlrange="-10 10" actearly="true"/>
    </default>
  </default>

  <worldbody>
    <light pos="0.5 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" rgba="0.2 0.3 0.4 1"/>

    <!-- Fixed turret: the arm's turret_link at base yaw 0 (no joint here). -->
    <body name="turret_link" pos="0 0 0.6" childclass="test_joint">
      <geom class="visual_dark" type="box" size="0.2 0.15 0.3" pos="0.05 0 0.0"/>
      <site name="shoulder_cylinder_base" class="pin" pos="0.27 0 0.3"/>

      <!-- theta2, as arm.xml's shoulder_joint. The inertial is the arm's upper arm, forearm,
           wrist, roll flange and hot stick (55.6 kg) with the elbow at -110 deg, wrist pitch at
           40 deg, wrist yaw and roll at 0, about their common centre of mass, in this link's
           frame: 43.2 kg.m^2 about the shoulder axis. -->
      <body name="upper_arm_link" pos="0.15 0 0.4">
        <joint name="shoulder_joint" axis="0 -1 0" range="0.2618 2.1817"/>
        <inertial pos="0.6069 0 -0.3871" mass="55.6"
                  fullinertia="10.9746 14.3840 3.5285 0 2.7012 0"/>
        <geom class="visual" type="box" size="0.4 0.06 0.07" pos="0.45 0 0"/>
        <geom class="visual" type="box" size="0.06 0.06 0.06" pos="0.6 0 -0.09"/>
        <geom class="visual" type="capsule" size="0.05" fromto="0.9 0 0 0.95 0 -0.75"/>
        <site name="shoulder_cylinder_rod" class="pin" pos="0.6 0 -0.15"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Pin-to-pin length = actuator length; piston y = length - closed_length. -->
    <spatial name="shoulder_cylinder" class="cylinder">
      <site site="shoulder_cylinder_base"/>
      <site site="shoulder_cylinder_rod"/>
    </spatial>
  </tendon>

  <actuator>
    <general name="shoulder" class="hydraulic" tendon="shoulder_cylinder"/>
  </actuator>

  <sensor>
    <jointpos name="shoulder_joint_pos" joint="shoulder_joint"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="1.2217"/>
  </keyframe>
</mujoco>
