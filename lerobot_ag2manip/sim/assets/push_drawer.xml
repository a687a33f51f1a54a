<!-- PushDrawer: a cabinet whose drawer slides toward the robot (joint value = how far it is open, metres). -->
<mujoco model="push_drawer">
  <include file="workspace.xml"/>
  <asset>
    <material name="cab_wood" rgba="0.55 0.36 0.22 1"/>
    <material name="cab_drawer" rgba="0.85 0.8 0.7 1"/>
    <material name="cab_metal" rgba="0.6 0.62 0.65 1"/>
  </asset>
  <worldbody>
    <!-- The carcass opens toward -x; its front face is at x = 0.77 (far enough that the open drawer's
         handle is not under the robot's shoulder). -->
    <body name="cabinet" pos="0.92 0 0">
      <geom name="cab_bottom" type="box" size="0.15 0.19 0.01" pos="0 0 0.01" material="cab_wood"/>
      <geom name="cab_top" type="box" size="0.15 0.19 0.01" pos="0 0 0.19" material="cab_wood"/>
      <geom name="cab_left" type="box" size="0.15 0.01 0.09" pos="0 0.18 0.1" material="cab_wood"/>
      <geom name="cab_right" type="box" size="0.15 0.01 0.09" pos="0 -0.18 0.1" material="cab_wood"/>
      <geom name="cab_back" type="box" size="0.01 0.17 0.09" pos="0.14 0 0.1" material="cab_wood"/>
      <body name="drawer" pos="0 0 0.1">
        <joint name="drawer_slide" type="slide" axis="-1 0 0" range="0 0.26" damping="8" frictionloss="1"
               armature="0.05" limited="true"/>
        <geom name="drawer_front" type="box" size="0.01 0.165 0.075" pos="-0.14 0 0" material="cab_drawer"
              mass="0.4"/>
        <geom name="drawer_floor" type="box" size="0.13 0.16 0.005" pos="0 0 -0.07" material="cab_drawer"
              mass="0.3"/>
        <geom name="drawer_back" type="box" size="0.005 0.16 0.05" pos="0.125 0 -0.02" material="cab_drawer"
              mass="0.1"/>
        <geom name="drawer_handle_bar" type="capsule" fromto="-0.185 -0.06 0.02 -0.185 0.06 0.02" size="0.008"
              material="cab_metal" mass="0.05"/>
        <geom name="drawer_handle_l" type="capsule" fromto="-0.15 0.06 0.02 -0.185 0.06 0.02" size="0.006"
              material="cab_metal" mass="0.01"/>
        <geom name="drawer_handle_r" type="capsule" fromto="-0.15 -0.06 0.02 -0.185 -0.06 0.02" size="0.006"
              material="cab_metal" mass="0.01"/>
        <!-- Pushing pose: fingers closed, pointing down, resting against the handle bar. -->
        <site name="drawer_push" pos="-0.21 0 0.02" xyaxes="1 0 0 0 -1 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
