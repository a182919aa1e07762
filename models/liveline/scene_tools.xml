<!-- The work station with the three hot-stick tool heads on mocap bodies, parked near their
     tasks (drag them in the viewer with Ctrl + mouse): python -m mujoco.viewer --mjcf=scene_tools.xml
     The tools are kinematic here (welded rigidly to their mocap body). The mechanism tests drive
     them through a compliant weld instead (tests/test_liveline.py), which is closer to an arm. -->
<mujoco model="liveline_scene_tools">
  <include file="scene.xml"/>

  <asset>
    <model name="hook" file="../tools/hook.xml"/>
    <model name="u_tool" file="../tools/u_tool.xml"/>
    <model name="socket_wrench" file="../tools/socket_wrench.xml"/>
  </asset>

  <worldbody>
    <!-- Hook: catch point 60 mm behind and 30 mm above the upper cotter eye. -->
    <body name="hook_target" mocap="true" pos="2.353 -0.008 1.835">
      <attach model="hook" body="hook" prefix="hook/"/>
    </body>
    <!-- U-tool: fork 150 mm short of the lower socket, 10 mm under its collar. -->
    <body name="u_tool_target" mocap="true" pos="2.2 0 1.336">
      <attach model="u_tool" body="u_tool" prefix="u_tool/"/>
    </body>
    <!-- Wrench: cup 150 mm beside (-y) and 40 mm above the nut lever's handle pin. -->
    <body name="socket_wrench_target" mocap="true" pos="2.31 -0.15 1.329">
      <attach model="socket_wrench" body="socket_wrench" prefix="socket_wrench/"/>
    </body>
  </worldbody>
</mujoco>
