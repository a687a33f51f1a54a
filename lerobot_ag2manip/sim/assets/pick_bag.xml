<!-- PickBag: a tote bag (rigid panels) with a strap handle across its top. -->
<mujoco model="pick_bag">
  <include file="workspace.xml"/>
  <asset>
    <material name="bag_canvas" rgba="0.2 0.55 0.45 1"/>
    <material name="bag_strap" rgba="0.15 0.12 0.1 1"/>
  </asset>
  <worldbody>
    <body name="bag" pos="0.5 0 0.001">
      <freejoint name="bag_free"/>
      <geom name="bag_base" type="box" size="0.06 0.11 0.005" pos="0 0 0.005" material="bag_canvas" mass="0.08"/>
      <geom name="bag_front" type="box" size="0.004 0.11 0.07" pos="-0.056 0 0.075" material="bag_canvas"
            mass="0.04"/>
      <geom name="bag_back" type="box" size="0.004 0.11 0.07" pos="0.056 0 0.075" material="bag_canvas"
            mass="0.04"/>
      <geom name="bag_left" type="box" size="0.052 0.004 0.07" pos="0 0.106 0.075" material="bag_canvas"
            mass="0.02"/>
      <geom name="bag_right" type="box" size="0.052 0.004 0.07" pos="0 -0.106 0.075" material="bag_canvas"
            mass="0.02"/>
      <geom name="bag_strap_l" type="capsule" fromto="0 0.07 0.14 0 0.05 0.21" size="0.007" material="bag_strap"
            mass="0.01"/>
      <geom name="bag_strap_r" type="capsule" fromto="0 -0.07 0.14 0 -0.05 0.21" size="0.007"
            material="bag_strap" mass="0.01"/>
      <geom name="bag_strap_top" type="capsule" fromto="0 0.05 0.21 0 -0.05 0.21" size="0.008"
            material="bag_strap" mass="0.01" friction="1.5 0.02 0.002"/>
      <!-- Grasp pose on the strap: fingers close across it. -->
      <site name="bag_grasp" pos="0 0 0.21" xyaxes="0 -1 0 -1 0 0"/>
    </body>
  </worldbody>
</mujoco>
