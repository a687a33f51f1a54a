<!-- Shared by every scene: the table the FR3 stands on, light, and the three named cameras.
     World frame: robot base at the origin, table top at z = 0, the robot faces +x. -->
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="ws_sky" type="skybox" builtin="gradient" rgb1="0.55 0.62 0.7" rgb2="0.15 0.16 0.2"
             width="64" height="64"/>
    <texture name="ws_floor_tex" type="2d" builtin="checker" rgb1="0.32 0.34 0.36" rgb2="0.26 0.28 0.3"
             width="256" height="256"/>
    <material name="ws_floor" texture="ws_floor_tex" texrepeat="6 6"/>
    <material name="ws_table" rgba="0.72 0.62 0.5 1"/>
  </asset>
  <worldbody>
    <light name="ws_key" pos="0.4 0 1.6" dir="0 0 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <geom name="ws_floor" type="plane" size="3 3 0.05" pos="0 0 -0.75" material="ws_floor"/>
    <body name="ws_table" pos="0.45 0 -0.025">
      <geom name="ws_table_top" type="box" size="0.6 0.7 0.025" material="ws_table" friction="0.8 0.01 0.001"/>
    </body>
    <site name="robot_mount" pos="0 0 0"/>
    <camera name="front" pos="0.2 0 1.4" xyaxes="0 -1 0 0.945 0 0.327" fovy="42"/>
    <camera name="left" pos="0.1 0.8 0.65" xyaxes="-0.872 -0.490 0 0.223 -0.397 0.890" fovy="50"/>
    <camera name="right" pos="0.1 -0.8 0.65" xyaxes="0.872 -0.490 0 0.223 0.397 0.890" fovy="50"/>
  </worldbody>
</mujoco>
