<!-- Rig in contact with the environment spring throughout: F_l = k_s·x_s (3.8), k_s = 125 kN/m. -->
<mujoco model="bilateral_rig_contact">
  <include file="rig.xml"/>

  <visual>
    <global azimuth="-90" elevation="-25"/>
  </visual>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="1 1 0.05" pos="0 0 -0.1" rgba="0.9 0.9 0.9 1"/>
  </worldbody>

  <tendon>
    <fixed name="environment_spring" stiffness="125000" springlength="0">
      <joint joint="slave_joint" coef="1"/>
    </fixed>
  </tendon>
</mujoco>
