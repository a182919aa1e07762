<!-- Industrial 6-DOF hydraulic manipulator holding a fibreglass hot stick, in the joint layout of
     the thesis' unilateral test rig (Section 3.1, Figs. 3.1-3.3): theta1 base yaw (z), theta2
     shoulder pitch, theta3 elbow pitch, theta4 wrist pitch, theta5 wrist yaw, theta6 tool roll.

     The robot alone (Menagerie style): scene.xml adds floor and light. Pinocchio builds its model
     from this file (pin.buildModelFromMJCF), which reads only the FIRST top-level body, so the
     whole arm, hot stick included, hangs under `base_link`; no sites on the worldbody.

     Frames: base at the world origin, forward +x, z up. At q = 0 every body frame is aligned with
     the world and the arm points straight along +x. Pitch joints turn about -y so that a positive
     angle raises the link; the hot stick is horizontal when theta2 + theta3 + theta4 = 0 and
     theta5 = 0. Numbers and their reasoning: README.md. Hydraulic parameters: hydraulics.toml. -->
<mujoco model="hydraulic_arm">
  <compiler angle="radian" autolimits="true"/>

  <!-- The hydraulic adapter integrates its own actuator states and needs a single-stage
       integrator (hapto_sim.hydraulics.adapter); 1 ms as in the rig model. -->
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="arm">
      <!-- Bearing friction is small next to the cylinder seals (their Tustin friction lives in
           hydraulics.toml and is applied by the adapter); a little viscous damping only. -->
      <joint damping="2" armature="0.01"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" rgba="0.93 0.6 0.1 1"/>
        <default class="visual_dark">
          <geom rgba="0.25 0.25 0.28 1"/>
        </default>
        <default class="visual_stick">
          <!-- Fibreglass hot stick (yellow epoxiglass). -->
          <geom rgba="0.95 0.85 0.2 1"/>
        </default>
      </default>
      <!-- Collision bits: the stick and the tool heads (class `stick_collision`, the tools'
           `collision`) are contype 1 and reach the work: the live-line hardware and the floor
           (contype 2, conaffinity 1) collide with them. The links from the pedestal to the
           wrist (contype 4, conaffinity 5) collide with each other and with the stick and
           tools, never with the hardware or the floor (2 & 5 = 0, 4 & 1 = 0): they cannot
           reach either (at any joint angle, ≥ 0.5 m from the hardware, ≥ 0.2 m above the
           floor), and MuJoCo's broad and narrow phases skip the pairs. -->
      <default class="collision">
        <geom group="3" contype="4" conaffinity="5" density="0"/>
        <default class="stick_collision">
          <geom contype="1" conaffinity="1"/>
        </default>
      </default>
      <default class="pin">
        <site group="4" size="0.012" rgba="0.1 0.8 0.1 1"/>
      </default>
      <default class="frame">
        <site group="4" size="0.015" rgba="0.8 0.1 0.1 1"/>
      </default>
      <default class="cylinder">
        <tendon width="0.02" rgba="0.7 0.7 0.75 1"/>
      </default>
    </default>
    <!-- Every joint is driven by the hydraulic actuator model (hapto_sim.hydraulics.adapter):
         activation [x_sp, P1, P2, z, ẋ_sp, F], ctrl = valve voltage [V], force = act[5]. -->
    <default class="hydraulic">
      <general dyntype="user" actdim="6" gaintype="fixed" gainprm="1" biastype="none"
               ctrllimited="true" ctrlrange="-10 10" actearly="true"/>
    </default>
  </default>

  <!-- Visual meshes, one per link and colour class: the union of that link's boxes and
       cylinders (written by `python -m hapto_sim.assets.arm_mesh`), fewer geoms for MuJoCo to
       pose each step. The paths start from the parent folder so that they hold from the scenes
       elsewhere in models/ that attach this file (models/liveline/scene_*.xml). -->
  <asset>
    <mesh name="base_dark" file="../arm/assets/base_dark.stl"/>
    <mesh name="turret" file="../arm/assets/turret.stl"/>
    <mesh name="upper_arm" file="../arm/assets/upper_arm.stl"/>
    <mesh name="forearm" file="../arm/assets/forearm.stl"/>
    <mesh name="wrist_pitch" file="../arm/assets/wrist_pitch.stl"/>
    <mesh name="hotstick_dark" file="../arm/assets/hotstick_dark.stl"/>
  </asset>

  <worldbody>
    <!-- Fixed pedestal, 0.6 m. Its mass does not enter the dynamics. -->
    <body name="base_link" childclass="arm">
      <inertial pos="0 0 0.3" mass="80" diaginertia="3.2 3.2 0.9"/>
      <geom class="visual_dark" type="mesh" mesh="base_dark"/>
      <geom class="collision" type="cylinder" size="0.14 0.3" pos="0 0 0.3"/>

      <!-- theta1: turret, base yaw about z; rotary actuator (vane) on the joint. -->
      <body name="turret_link" pos="0 0 0.6">
        <joint name="base_joint" axis="0 0 1" range="-1.0472 1.0472"/>
        <inertial pos="0.05 0 0.2" mass="35" diaginertia="0.853 1.057 0.729"/>
        <geom class="visual" type="mesh" mesh="turret"/>
        <geom class="visual_dark" type="cylinder" size="0.09 0.17" pos="0.15 0 0.4"
              euler="1.5708 0 0"/>
        <geom class="collision" type="box" size="0.2 0.15 0.22" pos="0.05 0 0.23"/>
        <site name="shoulder_cylinder_base" class="pin" pos="0.27 0 0.3"/>

        <!-- theta2: shoulder pitch; shoulder cylinder from the turret to the upper arm. -->
        <body name="upper_arm_link" pos="0.15 0 0.4">
          <joint name="shoulder_joint" axis="0 -1 0" range="0.2618 2.1817"/>
          <inertial pos="0.42 0 -0.03" mass="24" diaginertia="0.068 1.659 1.649"/>
          <geom class="visual" type="mesh" mesh="upper_arm"/>
          <geom class="visual_dark" type="cylinder" size="0.075 0.1" pos="0.9 0 0"
                euler="1.5708 0 0"/>
          <geom class="collision" type="capsule" size="0.08" fromto="0.1 0 0 0.85 0 0"/>
          <site name="shoulder_cylinder_rod" class="pin" pos="0.6 0 -0.15"/>
          <site name="elbow_cylinder_base" class="pin" pos="0.15 0 -0.15"/>

          <!-- theta3: elbow pitch; elbow cylinder under the upper arm. -->
          <body name="forearm_link" pos="0.9 0 0">
            <joint name="elbow_joint" axis="0 -1 0" range="-2.7925 -0.6981"/>
            <inertial pos="0.36 0 0.01" mass="16" diaginertia="0.0325 0.8725 0.8667"/>
            <geom class="visual" type="mesh" mesh="forearm"/>
            <geom class="visual_dark" type="cylinder" size="0.06 0.08" pos="0.8 0 0"
                  euler="1.5708 0 0"/>
            <geom class="collision" type="capsule" size="0.065" fromto="0.15 0 0 0.72 0 0"/>
            <site name="elbow_cylinder_rod" class="pin" pos="0.2 0 0.05"/>
            <site name="wrist_pitch_cylinder_base" class="pin" pos="0.2 0 0.12"/>

            <!-- theta4: wrist pitch; wrist cylinder on top of the forearm, to a lever below and
                 behind the wrist axis. -->
            <body name="wrist_pitch_link" pos="0.8 0 0">
              <joint name="wrist_pitch_joint" axis="0 -1 0" range="-0.5236 1.3963"/>
              <inertial pos="0.05 0 0" mass="6" diaginertia="0.0196 0.0226 0.0226"/>
              <geom class="visual" type="mesh" mesh="wrist_pitch"/>
              <geom class="collision" type="sphere" size="0.085" pos="0.04 0 0"/>
              <site name="wrist_pitch_cylinder_rod" class="pin" pos="-0.12 0 -0.12"/>

              <!-- theta5: wrist yaw about the wrist's z axis; rotary actuator on the joint. -->
              <body name="wrist_yaw_link" pos="0.12 0 0">
                <joint name="wrist_yaw_joint" axis="0 0 1" range="-1.0472 1.0472"/>
                <inertial pos="0.05 0 0" mass="5" diaginertia="0.009 0.01267 0.01267"/>
                <geom class="visual_dark" type="cylinder" size="0.065 0.05" euler="0 0 0"/>
                <geom class="visual" type="cylinder" size="0.06 0.05" pos="0.06 0 0"
                      euler="0 1.5708 0"/>
                <geom class="collision" type="cylinder" size="0.065 0.06" pos="0.05 0 0"
                      euler="0 1.5708 0"/>

                <!-- theta6: tool roll about the stick axis (x); rotary actuator on the joint. -->
                <body name="tool_roll_link" pos="0.1 0 0">
                  <joint name="tool_roll_joint" axis="1 0 0" range="-3.0 3.0"/>
                  <inertial pos="0.03 0 0" mass="2" diaginertia="0.0036 0.0024 0.0024"/>
                  <geom class="visual_dark" type="cylinder" size="0.06 0.03" pos="0.03 0 0"
                        euler="0 1.5708 0"/>
                  <site name="tool_flange" class="frame" pos="0.06 0 0"/>

                  <!-- Fibreglass hot stick, 1.2 m, 64 mm (2.5 in) foam-filled tube with a clamp
                       at the flange and a universal head at the far end; 2.6 kg in all. Its
                       axis is the roll axis (+x); tool heads attach at `tool_mount`. -->
                  <body name="hotstick_link" pos="0.06 0 0">
                    <inertial pos="0.563 0 0" mass="2.6" diaginertia="0.0022 0.472 0.472"/>
                    <geom class="visual_dark" type="mesh" mesh="hotstick_dark"/>
                    <geom class="visual_stick" type="cylinder" size="0.032 0.58" pos="0.6 0 0"
                          euler="0 1.5708 0"/>
                    <geom class="stick_collision" type="capsule" size="0.035"
                          fromto="0.1 0 0 1.17 0 0"/>
                    <site name="hotstick_mount" class="frame" pos="0 0 0"/>
                    <!-- +x along the stick, outward; the tools' `mount` site goes here. -->
                    <site name="tool_mount" class="frame" pos="1.2 0 0"/>
                    <site name="hotstick_tip" class="frame" pos="1.2 0 0"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Cylinders pinned at both ends: the pin-to-pin length is the actuator length, and the
         piston position is y = length - closed_length (hydraulics.toml). Extension raises the
         driven link (positive joint motion) on all three. -->
    <spatial name="shoulder_cylinder" class="cylinder">
      <site site="shoulder_cylinder_base"/>
      <site site="shoulder_cylinder_rod"/>
    </spatial>
    <spatial name="elbow_cylinder" class="cylinder">
      <site site="elbow_cylinder_base"/>
      <site site="elbow_cylinder_rod"/>
    </spatial>
    <spatial name="wrist_pitch_cylinder" class="cylinder">
      <site site="wrist_pitch_cylinder_base"/>
      <site site="wrist_pitch_cylinder_rod"/>
    </spatial>
  </tendon>

  <actuator>
    <general name="base" class="hydraulic" joint="base_joint"/>
    <general name="shoulder" class="hydraulic" tendon="shoulder_cylinder"/>
    <general name="elbow" class="hydraulic" tendon="elbow_cylinder"/>
    <general name="wrist_pitch" class="hydraulic" tendon="wrist_pitch_cylinder"/>
    <general name="wrist_yaw" class="hydraulic" joint="wrist_yaw_joint"/>
    <general name="tool_roll" class="hydraulic" joint="tool_roll_joint"/>
  </actuator>

  <sensor>
    <jointpos name="base_joint_pos" joint="base_joint"/>
    <jointpos name="shoulder_joint_pos" joint="shoulder_joint"/>
    <jointpos name="elbow_joint_pos" joint="elbow_joint"/>
    <jointpos name="wrist_pitch_joint_pos" joint="wrist_pitch_joint"/>
    <jointpos name="wrist_yaw_joint_pos" joint="wrist_yaw_joint"/>
    <jointpos name="tool_roll_joint_pos" joint="tool_roll_joint"/>
  </sensor>

  <keyframe>
    <!-- Hot stick horizontal (70 - 110 + 40 = 0 deg), tool_mount near (2.55, 0, 1.33) m. -->
    <key name="home" qpos="0 1.2217 -1.9199 0.6981 0 0"/>
  </keyframe>
</mujoco>
