<!-- CloseCabinet: a cabinet with a door hinged on its left edge (joint value = opening angle, radians). -->
<mujoco model="close_cabinet">
  <include file="workspace.xml"/>
  <asset>
    <material name="cab_wood" rgba="0.35 0.45 0.6 1"/>
    <material name="cab_door" rgba="0.88 0.86 0.8 1"/>
    <material name="cab_metal" rgba="0.6 0.62 0.65 1"/>
  </asset>
  <worldbody>
    <!-- The carcass opens toward -x; its front face is at x = 0.63, the door hangs just in front of it. -->
    <body name="cabinet" pos="0.78 0 0">
      <geom name="cab_bottom" type="box" size="0.15 0.16 0.01" pos="0 0 0.01" material="cab_wood"/>
      <geom name="cab_top" type="box" size="0.15 0.16 0.01" pos="0 0 0.27" material="cab_wood"/>
      <geom name="cab_left" type="box" size="0.15 0.01 0.13" pos="0 0.15 0.14" material="cab_wood"/>
      <geom name="cab_right" type="box" size="0.15 0.01 0.13" pos="0 -0.15 0.14" material="cab_wood"/>
      <geom name="cab_back" type="box" size="0.01 0.14 0.13" pos="0.14 0 0.14" material="cab_wood"/>
      <geom name="cab_shelf" type="box" size="0.13 0.14 0.005" pos="0 0 0.14" material="cab_wood"/>
      <!-- Hinge at the front-left edge; opening swings the free edge toward the robot. -->
      <body name="door" pos="-0.165 0.15 0.14">
        <joint name="door_hinge" type="hinge" axis="0 0 -1" range="0 1.5" damping="0.6" frictionloss="0.15"
               armature="0.01" limited="true"/>
        <geom name="door_panel" type="box" size="0.005 0.145 0.13" pos="0 -0.15 0" material="cab_door" mass="0.6"/>
        <geom name="door_handle_bar" type="capsule" fromto="-0.045 -0.26 -0.05 -0.045 -0.26 0.05" size="0.008"
              material="cab_metal" mass="0.03"/>
        <geom name="door_handle_t" type="capsule" fromto="-0.005 -0.26 0.05 -0.045 -0.26 0.05" size="0.006"
              material="cab_metal" mass="0.01"/>
        <geom name="door_handle_b" type="capsule" fromto="-0.005 -0.26 -0.05 -0.045 -0.26 -0.05" size="0.006"
              material="cab_metal" mass="0.01"/>
        <!-- Pushing pose on the outer face near the top edge, finger axis along the door. -->
        <site name="door_push" pos="-0.03 -0.19 0.105" xyaxes="1 0 0 0 -1 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
