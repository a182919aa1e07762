<!-- The thesis' 1-DOF bilateral test rig (Fig. 3.5): a servovalve-controlled symmetric cylinder
     (slave) and a one-axis haptic master with the operator's arm. Table 3.1 values; see README.md.
     The environment spring is added by the scene files. -->
<mujoco model="bilateral_rig">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="rig">
      <joint type="slide" axis="1 0 0" armature="0" frictionloss="0"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="hydraulic">
        <general dyntype="user" actdim="6" gaintype="fixed" gainprm="1" biastype="none"
                 ctrllimited="true" ctrlrange="-10 10" actearly="true"/>
      </default>
      <default class="force_input">
        <motor ctrllimited="false" gear="1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="rig_base" childclass="rig">
      <geom class="visual" type="box" size="0.16 0.04 0.04" pos="-0.16 0 0" rgba="0.35 0.35 0.4 1"/>
      <!-- Slave: piston and rod, m_s = 12.3 kg, d = 250 N·s/m; x_s = 0 at mid-stroke (L = 0.2 m). -->
      <body name="slave_piston">
        <joint name="slave_joint" range="-0.1 0.1" damping="250"/>
        <inertial pos="0 0 0" mass="12.3" diaginertia="0.01 0.01 0.01"/>
        <geom class="visual" type="cylinder" size="0.012 0.15" pos="0.15 0 0" euler="0 1.5708 0"
              rgba="0.8 0.8 0.82 1"/>
        <site name="rod_end" pos="0.3 0 0"/>
      </body>
      <!-- Master: haptic device plus operator's arm (3.1): m_m = 0.545 kg, k_d = 2 N·s/m,
           k_h = 10 N/m; the arm's stiffness is the joint's spring to x_m = 0. -->
      <body name="master_stylus" pos="0 0.4 0">
        <joint name="master_joint" range="-0.5 0.5" stiffness="10" springref="0" damping="2"/>
        <inertial pos="0 0 0" mass="0.545" diaginertia="1e-4 1e-4 1e-4"/>
        <geom class="visual" type="capsule" size="0.008 0.06" euler="1.5708 0 0"
              rgba="0.2 0.4 0.8 1"/>
        <site name="stylus_tip" pos="0 0 0.06"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- u [V]: the servovalve; activation [x_sp, P1, P2, z, ẋ_sp, F] (hapto_sim.hydraulics.adapter). -->
    <general name="valve" class="hydraulic" joint="slave_joint"/>
    <!-- F_m [N]: the master device's actuators; F_h [N]: the operator's hand. -->
    <motor name="master_force" class="force_input" joint="master_joint"/>
    <motor name="operator_force" class="force_input" joint="master_joint"/>
  </actuator>

  <sensor>
    <jointpos name="xs" joint="slave_joint"/>
    <jointvel name="xs_dot" joint="slave_joint"/>
    <jointpos name="xm" joint="master_joint"/>
    <jointvel name="xm_dot" joint="master_joint"/>
  </sensor>
</mujoco>
