<!-- PullTray: a low chest with a shallow tray on runners that slides out toward the robot (joint value = how
     far it is out, metres). Its handle is an upright bar, to be hooked or gripped and pulled. -->
<mujoco model="pull_tray">
  <include file="workspace.xml"/>
  <asset>
    <material name="chest_body" rgba="0.3 0.5 0.32 1"/>
    <material name="chest_tray" rgba="0.92 0.9 0.82 1"/>
    <material name="chest_grip" rgba="0.15 0.15 0.17 1"/>
  </asset>
  <worldbody>
    <!-- The chest opens toward -x; its front face is at x = 0.6. -->
    <body name="chest" pos="0.75 0 0">
      <geom name="chest_bottom" type="box" size="0.15 0.16 0.01" pos="0 0 0.01" material="chest_body"/>
      <geom name="chest_top" type="box" size="0.15 0.16 0.01" pos="0 0 0.11" material="chest_body"/>
      <geom name="chest_left" type="box" size="0.15 0.01 0.04" pos="0 0.15 0.06" material="chest_body"/>
      <geom name="chest_right" type="box" size="0.15 0.01 0.04" pos="0 -0.15 0.06" material="chest_body"/>
      <geom name="chest_back" type="box" size="0.01 0.14 0.04" pos="0.14 0 0.06" material="chest_body"/>
      <body name="tray" pos="0 0 0.06">
        <joint name="tray_slide" type="slide" axis="-1 0 0" range="0 0.24" damping="6" frictionloss="1"
               armature="0.05" limited="true"/>
        <geom name="tray_front" type="box" size="0.008 0.135 0.035" pos="-0.142 0 0" material="chest_tray"
              mass="0.3"/>
        <geom name="tray_floor" type="box" size="0.13 0.13 0.004" pos="0 0 -0.03" material="chest_tray"
              mass="0.2"/>
        <geom name="tray_back" type="box" size="0.004 0.13 0.02" pos="0.126 0 -0.01" material="chest_tray"
              mass="0.05"/>
        <!-- An upright grip bar on two short stand-offs. -->
        <geom name="tray_grip" type="capsule" fromto="-0.19 0 -0.02 -0.19 0 0.045" size="0.008"
              material="chest_grip" mass="0.03"/>
        <geom name="tray_grip_low" type="capsule" fromto="-0.15 0 -0.015 -0.19 0 -0.015" size="0.006"
              material="chest_grip" mass="0.01"/>
        <geom name="tray_grip_high" type="capsule" fromto="-0.15 0 0.02 -0.19 0 0.02" size="0.006"
              material="chest_grip" mass="0.01"/>
      </body>
    </body>
  </worldbody>
</mujoco>
