<!-- Live-line work station: a pole and crossarm, a 3-unit suspension string of ANSI C29.2 52-3
     cap-and-pin (bell) insulators, a yoke with a suspension clamp, a conductor stub, two cotter
     keys, two separable ball-and-socket couplings and a nut with a crank lever on a vertical
     bolt (thesis Section 4.2, Fig. 4.3/4.4). Structures only: include it from a scene in this
     folder (scene.xml), or load it with MjSpec.from_file and MjSpec.attach it (mesh paths are
     relative to this folder).
     World frame: the arm base stands at the origin; the string hangs at x = 2.6 m, y = 0; the
     conductor runs along y; tools approach along +x. Units: m, kg, s, rad. See README.md. -->
<mujoco model="liveline">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="liveline">
      <joint damping="0" frictionloss="0" armature="0"/>
      <site group="4" size="0.006" rgba="1 0.3 0.1 1"/>
      <!-- Ball-and-socket couplings: steel on galvanised steel, mu = 0.3; stiff contacts
           (solref 4 ms) so the seat sinks < 1 mm under ~500 N. -->
      <pair condim="3" friction="0.3 0.3 0.005 0.0001 0.0001" solref="0.004 1"
            solimp="0.95 0.99 0.0005"/>
      <default class="liveline_visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <!-- Hardware collides with the arm, the stick and the tools (contype 1), not with other
           hardware (contype 2 & conaffinity 1 = 0): its parts touch through the <pair>s. -->
      <default class="liveline_collision">
        <geom group="3" contype="2" conaffinity="1" condim="3" friction="0.6 0.005 0.0001"
              solref="0.004 1" solimp="0.99 0.999 0.0005" rgba="0.6 0.2 0.2 0.4"/>
      </default>
      <!-- Collision geoms that touch only through explicit <pair>s (the ball-and-socket seats
           and the cotter-key shanks): invisible to tools and to everything else. -->
      <default class="liveline_seat">
        <geom group="3" contype="0" conaffinity="0" rgba="0.2 0.6 0.2 0.4"/>
      </default>
      <!-- Nut and crank: oiled steel (mu = 0.2), priority 1 so this friction wins over a
           tool's (the handle pin turns inside the wrench's cup). -->
      <default class="liveline_nut">
        <geom group="3" contype="2" conaffinity="1" condim="3" priority="1"
              friction="0.2 0.005 0.0001" solref="0.004 1" solimp="0.99 0.999 0.0005"
              rgba="0.6 0.2 0.2 0.4"/>
      </default>
      <!-- Slides of the separable string parts: the line's weight holds them down. -->
      <default class="liveline_lift">
        <joint type="slide" axis="0 0 1" range="-0.10 0.045" damping="300" frictionloss="5"/>
      </default>
      <default class="liveline_side">
        <joint type="slide" axis="0 1 0" range="-0.003 0.15" damping="300" frictionloss="5"/>
      </default>
      <!-- Cotter key: slides along -x (towards the arm); frictionloss holds it in. -->
      <default class="liveline_cotter">
        <joint type="slide" axis="-1 0 0" range="0 0.09" damping="2" frictionloss="8"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="liveline_steel" rgba="0.62 0.63 0.65 1" specular="0.6" shininess="0.5"/>
    <material name="liveline_porcelain" rgba="0.45 0.25 0.15 1" specular="0.8" shininess="0.9"/>
    <material name="liveline_wood" rgba="0.45 0.33 0.2 1"/>
    <material name="liveline_aluminium" rgba="0.75 0.76 0.78 1" specular="0.5"/>
    <material name="liveline_zinc" rgba="0.8 0.75 0.3 1" specular="0.7"/>
    <!-- One visual mesh per body and material (hapto_sim.assets.insulator_mesh): fewer geoms
         for MuJoCo to pose each step. Their parts (one insulator unit's cap, shell and pin, the
         nut, the key's eye) are in assets/ too, for the fixtures' mesh regions. -->
    <mesh name="pole_wood" file="assets/pole_wood.stl"/>
    <mesh name="crossarm_fitting_steel" file="assets/crossarm_fitting_steel.stl"/>
    <mesh name="string_steel" file="assets/string_steel.stl"/>
    <mesh name="string_porcelain" file="assets/string_porcelain.stl"/>
    <mesh name="cotter_key_zinc" file="assets/cotter_key_zinc.stl"/>
    <mesh name="yoke_steel" file="assets/yoke_steel.stl"/>
    <mesh name="yoke_aluminium" file="assets/yoke_aluminium.stl"/>
    <mesh name="yoke_zinc" file="assets/yoke_zinc.stl"/>
    <mesh name="nut_zinc" file="assets/nut_zinc.stl"/>
    <mesh name="nut_steel" file="assets/nut_steel.stl"/>
  </asset>

  <worldbody>
    <body name="liveline" pos="2.6 0 0" childclass="liveline">
      <!-- Wood pole (0.3 m) 0.9 m behind the string and a 1.4 m crossarm along x at 1.95 m. -->
      <geom class="liveline_visual" type="mesh" mesh="pole_wood" material="liveline_wood"/>
      <geom class="liveline_collision" type="cylinder" size="0.15 1.175" pos="0.9 0 1.175"/>
      <geom class="liveline_collision" type="box" size="0.6 0.05 0.05" pos="0.45 0 1.95"/>
      <site name="crossarm_center" pos="0 0 1.95"/>
      <!-- Ball-eye fitting under the crossarm: its ball is the upper coupling's ball. -->
      <geom class="liveline_visual" type="mesh" mesh="crossarm_fitting_steel"
            material="liveline_steel"/>
      <geom name="upper_ball" class="liveline_seat" type="sphere" size="0.017" pos="0 0 1.80"/>
      <site name="upper_ball_center" pos="0 0 1.80"/>

      <!-- Insulator string: origin = seated centre of the upper ball (the top unit's socket).
           Lift (z) then side (y) slides let the upper coupling separate (README.md). Mass: three
           52-3 units (4.5 kg each) plus hardware. -->
      <body name="string" pos="0 0 1.80">
        <joint name="string_lift" class="liveline_lift"/>
        <joint name="string_side" class="liveline_side"/>
        <inertial pos="0 0 -0.22" mass="14" diaginertia="0.3 0.3 0.12"/>
        <site name="upper_socket_seat"/>
        <site name="upper_socket_target" pos="0 0 -0.016"/>
        <site name="upper_pin_axis" pos="-0.067 -0.008 -0.020"/>
        <!-- Three units, 146 mm apart. -->
        <geom class="liveline_visual" type="mesh" mesh="string_steel" material="liveline_steel"/>
        <geom class="liveline_visual" type="mesh" mesh="string_porcelain"
              material="liveline_porcelain"/>
        <!-- Collision: top socket (head r 28 mm; collar r 52 mm at z -10..5 mm, which the U-tool
             lifts; housing r 32 mm, which it pushes sideways), caps, sheds, pins between units. -->
        <geom class="liveline_collision" type="cylinder" size="0.028 0.0105" pos="0 0 0.0155"/>
        <geom class="liveline_collision" type="cylinder" size="0.052 0.0075" pos="0 0 -0.0025"/>
        <geom class="liveline_collision" type="cylinder" size="0.032 0.030" pos="0 0 -0.040"/>
        <geom class="liveline_collision" type="cylinder" size="0.056 0.005" pos="0 0 -0.080"/>
        <geom class="liveline_collision" type="cylinder" size="0.127 0.011" pos="0 0 -0.095"/>
        <geom class="liveline_collision" type="capsule" size="0.008"
              fromto="0 0 -0.106 0 0 -0.131"/>
        <geom class="liveline_collision" type="cylinder" size="0.052 0.0555" pos="0 0 -0.1755"/>
        <geom class="liveline_collision" type="cylinder" size="0.127 0.011" pos="0 0 -0.241"/>
        <geom class="liveline_collision" type="capsule" size="0.008"
              fromto="0 0 -0.252 0 0 -0.277"/>
        <geom class="liveline_collision" type="cylinder" size="0.052 0.0555" pos="0 0 -0.3215"/>
        <geom class="liveline_collision" type="cylinder" size="0.127 0.011" pos="0 0 -0.387"/>
        <!-- Upper socket seat (frame: origin = seated ball centre). The ball (r 17 mm) hangs on
             two rims either side of a 21 mm slot along y; the slot is open at -y. At the open
             end a dam reaches 3 mm below the ball centre, so a sideways push meets a vertical
             face and cannot wedge the socket up: it must be lifted > 20 mm before it can move
             +y off the ball. The back wall (+y) and the side slide's limit close the other end. -->
        <geom name="upper_rim_left" class="liveline_seat" type="box" pos="-0.0205 -0.006 0.01937"
              size="0.01 0.034 0.006"/>
        <geom name="upper_rim_right" class="liveline_seat" type="box" pos="0.0205 -0.006 0.01937"
              size="0.01 0.034 0.006"/>
        <geom name="upper_dam_left" class="liveline_seat" type="box" pos="-0.0205 -0.030 0.00518"
              size="0.01 0.01 0.00818"/>
        <geom name="upper_dam_right" class="liveline_seat" type="box" pos="0.0205 -0.030 0.00518"
              size="0.01 0.01 0.00818"/>
        <geom name="upper_back" class="liveline_seat" type="box" pos="0 0.024 -0.02232"
              size="0.0205 0.004 0.04768"/>
        <geom name="upper_floor" class="liveline_seat" type="box" pos="0 -0.006 -0.0715"
              size="0.0205 0.034 0.0035"/>
        <!-- The bottom unit's ball: the lower coupling's ball. -->
        <geom name="lower_ball" class="liveline_seat" type="sphere" size="0.017" pos="0 0 -0.438"/>
        <site name="lower_ball_center" pos="0 0 -0.438"/>

        <!-- Upper cotter key: an 80 mm shank (r 3 mm) along x through the socket, 1.5 mm under
             the ball and 8 mm towards the open end, so that while it is in, the socket cannot be
             lifted (and the ball is pushed towards the closed end, not off the shank). Its eye
             (r 17 mm, horizontal) sits outside the socket, towards the arm. -->
        <body name="upper_pin" pos="0 -0.008 -0.020">
          <joint name="upper_pin_slide" class="liveline_cotter"/>
          <inertial pos="-0.03 0 0" mass="0.02" diaginertia="2e-6 2e-5 2e-5"/>
          <site name="upper_pin_eye" pos="-0.067 0 0"/>
          <geom class="liveline_visual" type="mesh" mesh="cotter_key_zinc"
                material="liveline_zinc"/>
          <geom name="upper_pin_shank" class="liveline_seat" type="capsule" size="0.003"
                fromto="0.03 0 0 -0.05 0 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.05129 0.00651 0 -0.06049 0.01571 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.06049 0.01571 0 -0.07351 0.01571 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.07351 0.01571 0 -0.08271 0.00651 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.08271 0.00651 0 -0.08271 -0.00651 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.08271 -0.00651 0 -0.07351 -0.01571 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.07351 -0.01571 0 -0.06049 -0.01571 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.06049 -0.01571 0 -0.05129 -0.00651 0"/>
          <geom class="liveline_collision" type="capsule" size="0.003"
                fromto="-0.05129 -0.00651 0 -0.05129 0.00651 0"/>
        </body>

        <!-- Yoke: socket-eye, clevis, suspension clamp and the conductor. Origin = seated
             centre of the lower ball. Its mass stands for the line load the string carries. -->
        <body name="yoke" pos="0 0 -0.438">
          <joint name="yoke_lift" class="liveline_lift"/>
          <joint name="yoke_side" class="liveline_side"/>
          <inertial pos="0 0 -0.165" mass="33" diaginertia="44 0.2 44"/>
          <site name="lower_socket_seat"/>
          <site name="lower_socket_target" pos="0 0 -0.016"/>
          <site name="lower_pin_axis" pos="-0.067 -0.008 -0.020"/>
          <site name="conductor_axis" pos="0 0 -0.17"/>
          <!-- The nut's vertical bolt, at the height of `nut_handle` with the nut seated: the
               centre of the nut's circle fixture. -->
          <site name="bolt_axis" pos="-0.10 0 -0.102"/>
          <!-- Socket-eye (same collar/housing as an insulator cap). -->
          <geom class="liveline_visual" type="mesh" mesh="yoke_steel" material="liveline_steel"/>
          <geom class="liveline_visual" type="mesh" mesh="yoke_aluminium"
                material="liveline_aluminium"/>
          <geom class="liveline_visual" type="mesh" mesh="yoke_zinc" material="liveline_zinc"/>
          <geom class="liveline_collision" type="cylinder" size="0.028 0.0105" pos="0 0 0.0155"/>
          <geom class="liveline_collision" type="cylinder" size="0.052 0.0075" pos="0 0 -0.0025"/>
          <geom class="liveline_collision" type="cylinder" size="0.032 0.030" pos="0 0 -0.040"/>
          <!-- Clevis tongue and clamp body (keeper over the conductor). -->
          <geom class="liveline_collision" type="box" size="0.008 0.025 0.0325" pos="0 0 -0.1075"/>
          <geom class="liveline_collision" type="box" size="0.035 0.07 0.03" pos="0 0 -0.17"/>
          <!-- Bracket on the clamp's arm-side face (10 mm plate, top = nut seat at z -0.137)
               carrying a vertical M16 bolt 0.10 m in front of the string: head under the
               plate, 37 mm of thread above the seat. -->
          <geom class="liveline_collision" type="box" size="0.0435 0.022 0.005"
                pos="-0.0785 0 -0.142"/>
          <geom class="liveline_collision" type="cylinder" size="0.008 0.026"
                pos="-0.10 0 -0.126"/>
          <!-- Conductor stub along y: 25 mm (e.g. 477 kcmil ACSR class), 4 m long. -->
          <geom class="liveline_collision" type="capsule" size="0.0125"
                fromto="0 -2 -0.17 0 2 -0.17"/>
          <!-- Lower socket seat: identical to the upper one. -->
          <geom name="lower_rim_left" class="liveline_seat" type="box"
                pos="-0.0205 -0.006 0.01937" size="0.01 0.034 0.006"/>
          <geom name="lower_rim_right" class="liveline_seat" type="box"
                pos="0.0205 -0.006 0.01937" size="0.01 0.034 0.006"/>
          <geom name="lower_dam_left" class="liveline_seat" type="box"
                pos="-0.0205 -0.030 0.00518" size="0.01 0.01 0.00818"/>
          <geom name="lower_dam_right" class="liveline_seat" type="box"
                pos="0.0205 -0.030 0.00518" size="0.01 0.01 0.00818"/>
          <geom name="lower_back" class="liveline_seat" type="box" pos="0 0.024 -0.02232"
                size="0.0205 0.004 0.04768"/>
          <geom name="lower_floor" class="liveline_seat" type="box" pos="0 -0.006 -0.0715"
                size="0.0205 0.034 0.0035"/>

          <body name="lower_pin" pos="0 -0.008 -0.020">
            <joint name="lower_pin_slide" class="liveline_cotter"/>
            <inertial pos="-0.03 0 0" mass="0.02" diaginertia="2e-6 2e-5 2e-5"/>
            <site name="lower_pin_eye" pos="-0.067 0 0"/>
            <geom class="liveline_visual" type="mesh" mesh="cotter_key_zinc"
                  material="liveline_zinc"/>
            <geom name="lower_pin_shank" class="liveline_seat" type="capsule" size="0.003"
                  fromto="0.03 0 0 -0.05 0 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.05129 0.00651 0 -0.06049 0.01571 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.06049 0.01571 0 -0.07351 0.01571 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.07351 0.01571 0 -0.08271 0.00651 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.08271 0.00651 0 -0.08271 -0.00651 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.08271 -0.00651 0 -0.07351 -0.01571 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.07351 -0.01571 0 -0.06049 -0.01571 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.06049 -0.01571 0 -0.05129 -0.00651 0"/>
            <geom class="liveline_collision" type="capsule" size="0.003"
                  fromto="-0.05129 -0.00651 0 -0.05129 0.00651 0"/>
          </body>

          <!-- M16 nut (24 mm A/F, 13 mm thick) on the vertical bolt, with a crank lever fitted
               to it: a box-end bar along -x (towards the arm, at nut_turn = 0) and a round
               handle pin (r 6 mm) standing up 60 mm from the bolt axis. The socket wrench's cup
               drops over the pin; moving the tool tip round the horizontal circle (centre
               bolt_axis, radius 60 mm) turns the nut. nut_turn > 0 (counter-clockwise seen from
               above) loosens; a right-hand 2 mm thread couples nut_slide = 2 mm / (2 pi) *
               nut_turn (equality below), so the nut rises. At 0 the nut is seated on the
               bracket. Breakaway torque = frictionloss 2 N m (33 N at the pin). -->
          <body name="nut" pos="-0.10 0 -0.1305">
            <!-- Armatures (0.01 kg m2, 5 kg) and a hard solimp condition the thread equality:
                 MuJoCo scales a joint equality's softness by the sum of both joints' inverse
                 inertias, so a bare nut (1e-4 kg m2) would make the thread a weak spring. The
                 hinge's 0.01 kg m2 weighs 2.8 kg at the handle pin (see README.md). -->
            <joint name="nut_turn" type="hinge" axis="0 0 1" range="0 94" frictionloss="2"
                   damping="0.02" armature="0.01"/>
            <joint name="nut_slide" type="slide" axis="0 0 1" range="0 0.03" armature="5"/>
            <!-- Nut 30 g, bar 45 g, pin and boss 35 g. -->
            <inertial pos="-0.03 0 0.008" mass="0.11" diaginertia="1e-5 8e-5 8e-5"/>
            <site name="nut_center"/>
            <site name="nut_handle" pos="-0.06 0 0.0285"/>
            <geom class="liveline_visual" type="mesh" mesh="nut_zinc" material="liveline_zinc"/>
            <geom class="liveline_visual" type="mesh" mesh="nut_steel" material="liveline_steel"/>
            <!-- The hexagon as the union of three boxes (corners on the hexagon's corners). -->
            <geom class="liveline_nut" type="box" size="0.0069282 0.012 0.0065"/>
            <geom class="liveline_nut" type="box" size="0.0069282 0.012 0.0065"
                  quat="0.8660254 0 0 0.5"/>
            <geom class="liveline_nut" type="box" size="0.0069282 0.012 0.0065"
                  quat="0.5 0 0 0.8660254"/>
            <!-- Lever bar, boss and handle pin (top 39.5 mm above the nut's centre). -->
            <geom class="liveline_nut" type="box" size="0.03 0.006 0.004" pos="-0.03 0 0.0025"/>
            <geom class="liveline_nut" type="cylinder" size="0.009 0.004" pos="-0.06 0 0.0025"/>
            <geom class="liveline_nut" type="capsule" size="0.006"
                  fromto="-0.06 0 0.0045 -0.06 0 0.0335"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <pair class="liveline" geom1="upper_ball" geom2="upper_rim_left"/>
    <pair class="liveline" geom1="upper_ball" geom2="upper_rim_right"/>
    <pair class="liveline" geom1="upper_ball" geom2="upper_dam_left"/>
    <pair class="liveline" geom1="upper_ball" geom2="upper_dam_right"/>
    <pair class="liveline" geom1="upper_ball" geom2="upper_back"/>
    <pair class="liveline" geom1="upper_ball" geom2="upper_floor"/>
    <pair class="liveline" geom1="upper_ball" geom2="upper_pin_shank"/>
    <!-- Explicit pairs also bypass the parent-child filter (yoke is a child of string). -->
    <pair class="liveline" geom1="lower_ball" geom2="lower_rim_left"/>
    <pair class="liveline" geom1="lower_ball" geom2="lower_rim_right"/>
    <pair class="liveline" geom1="lower_ball" geom2="lower_dam_left"/>
    <pair class="liveline" geom1="lower_ball" geom2="lower_dam_right"/>
    <pair class="liveline" geom1="lower_ball" geom2="lower_back"/>
    <pair class="liveline" geom1="lower_ball" geom2="lower_floor"/>
    <pair class="liveline" geom1="lower_ball" geom2="lower_pin_shank"/>
  </contact>

  <equality>
    <!-- Thread: nut_slide = (2e-3 / 2 pi) nut_turn  [m/rad]. -->
    <joint name="nut_thread" class="liveline" joint1="nut_slide" joint2="nut_turn"
           polycoef="0 3.1830989e-4 0 0 0" solref="0.002 1" solimp="0.999 0.9999 0.001"/>
  </equality>
</mujoco>
