<!-- MoveBasket: a low basket with an arched handle, and a marked target zone on the table. -->
<mujoco model="move_basket">
  <include file="workspace.xml"/>
  <asset>
    <material name="basket_wicker" rgba="0.78 0.6 0.3 1"/>
    <material name="basket_handle" rgba="0.5 0.33 0.15 1"/>
    <material name="zone_mark" rgba="0.85 0.15 0.15 1"/>
  </asset>
  <worldbody>
    <body name="target_zone" pos="0.5 -0.18 0">
      <geom name="zone_disc" type="cylinder" size="0.09 0.0008" pos="0 0 0.0008" material="zone_mark" contype="0"
            conaffinity="0"/>
      <site name="target_zone" pos="0 0 0"/>
    </body>
    <body name="basket" pos="0.5 0.16 0.001">
      <freejoint name="basket_free"/>
      <geom name="basket_floor" type="box" size="0.09 0.12 0.005" pos="0 0 0.005" material="basket_wicker"
            mass="0.1"/>
      <geom name="basket_front" type="box" size="0.004 0.12 0.04" pos="-0.086 0 0.045" material="basket_wicker"
            mass="0.03"/>
      <geom name="basket_back" type="box" size="0.004 0.12 0.04" pos="0.086 0 0.045" material="basket_wicker"
            mass="0.03"/>
      <geom name="basket_left" type="box" size="0.082 0.004 0.04" pos="0 0.116 0.045" material="basket_wicker"
            mass="0.03"/>
      <geom name="basket_right" type="box" size="0.082 0.004 0.04" pos="0 -0.116 0.045" material="basket_wicker"
            mass="0.03"/>
      <geom name="basket_post_l" type="capsule" fromto="0 0.112 0.08 0 0.08 0.15" size="0.007"
            material="basket_handle" mass="0.01"/>
      <geom name="basket_post_r" type="capsule" fromto="0 -0.112 0.08 0 -0.08 0.15" size="0.007"
            material="basket_handle" mass="0.01"/>
      <geom name="basket_handle_bar" type="capsule" fromto="0 0.08 0.15 0 -0.08 0.15" size="0.008"
            material="basket_handle" mass="0.01" friction="1.5 0.02 0.002"/>
      <site name="basket_grasp" pos="0 0 0.15" xyaxes="0 -1 0 -1 0 0"/>
    </body>
  </worldbody>
</mujoco>
