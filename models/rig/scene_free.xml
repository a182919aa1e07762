<!-- Rig in free motion that makes contact with the environment spring at x_s = 20 mm:
     F_l = k_s·max(x_s − 0.02, 0), k_s = 125 kN/m (a dead-band tendon spring). -->
<mujoco model="bilateral_rig_free_contact">
  <include file="rig.xml"/>

  <visual>
    <global azimuth="-90" elevation="-25"/>
  </visual>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="1 1 0.05" pos="0 0 -0.1" rgba="0.9 0.9 0.9 1"/>
  </worldbody>

  <tendon>
    <fixed name="environment_spring" stiffness="125000" springlength="-1 0.02">
      <joint joint="slave_joint" coef="1"/>
    </fixed>
  </tendon>
</mujoco>
