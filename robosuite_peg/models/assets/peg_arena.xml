<mujoco model="peg_arena">
  <asset>
    <texture builtin="gradient" height="256" rgb1=".9 .9 1." rgb2=".2 .3 .4" type="skybox" width="256"/>
    <texture builtin="checker" name="texplane" rgb1="0.55 0.55 0.55" rgb2="0.6 0.6 0.6" width="256" height="256"/>
    <material name="floorplane" reflectance="0.0" shininess="0.0" specular="0.0" texrepeat="8 8" texture="texplane" texuniform="true"/>
    <material name="table_mat" rgba="0.62 0.5 0.38 1" specular="0.1" shininess="0.1"/>
    <material name="block_mat" rgba="0.35 0.45 0.6 1" specular="0.2" shininess="0.2"/>
    <material name="walls_mat" rgba="0.8 0.8 0.78 1" specular="0.0"/>
  </asset>
  <worldbody>
    <!-- The task geometry (table, blocks, pegs) is in geom group 2: visible to robosuite's renderers
         and to the fast workspace camera, which hides group 1 (the robot's heavy visual meshes) and
         draws group 0 (its collision meshes) instead. The background (floor, rear wall) is in group 1,
         as robosuite's own arenas put their floor: robosuite's renderers show it, the workspace
         camera skips it (it cost ~40 % of the camera's render time and carries no task information). -->
    <geom condim="3" group="1" material="floorplane" name="floor" pos="0 0 0" size="3 3 .125" type="plane"/>
    <geom pos="-1.6 0 1.5" quat="0.7071 0 0.7071 0" size="1.5 3 0.01" type="box" conaffinity="0" contype="0" group="1" name="wall_rear" material="walls_mat"/>
    <body name="table" pos="0 0 0.4">
      <geom pos="0 0 0" size="0.4 0.4 0.4" type="box" group="2" name="table_collision" material="table_mat" friction="1 0.005 0.0001"/>
      <site pos="0 0 0.4" name="table_top" size="0.001 0.001 0.001" rgba="0 0 0 0"/>
    </body>
    <light name="key_light" pos="0.5 0.5 2.0" dir="-0.2 -0.2 -1" specular="0.3 0.3 0.3" diffuse="0.7 0.7 0.7" directional="true" castshadow="false"/>
    <light name="fill_light" pos="1.0 -0.8 1.8" dir="-0.5 0.4 -0.8" specular="0.1 0.1 0.1" diffuse="0.3 0.3 0.3" directional="true" castshadow="false"/>
    <camera mode="fixed" name="frontview" pos="1.6 0 1.45" quat="0.56 0.43 0.43 0.56"/>
    <camera mode="fixed" name="birdview" pos="-0.2 0 3.0" quat="0.7071 0 0 0.7071"/>
    <camera mode="fixed" name="agentview" pos="0.5 0 1.35" quat="0.653 0.271 0.271 0.653"/>
    <camera mode="fixed" name="sideview" pos="-0.0565 1.2761 1.4880" quat="0.0099 0.0069 0.5912 0.8064"/>
  </worldbody>
</mujoco>
