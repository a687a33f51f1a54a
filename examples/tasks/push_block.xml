<!-- PushBlock: a wooden block to be pushed (or carried) across the table onto a marked square. -->
<mujoco model="push_block">
  <include file="workspace.xml"/>
  <asset>
    <material name="block_wood" rgba="0.25 0.45 0.8 1"/>
    <material name="zone_mark" rgba="0.2 0.7 0.25 1"/>
  </asset>
  <worldbody>
    <body name="zone" pos="0.55 -0.14 0">
      <geom name="zone_square" type="box" size="0.075 0.075 0.0008" pos="0 0 0.0008" material="zone_mark"
            contype="0" conaffinity="0"/>
      <site name="block_zone" pos="0 0 0"/>
    </body>
    <body name="block" pos="0.55 0.14 0.035">
      <freejoint name="block_free"/>
      <geom name="block_body" type="box" size="0.035 0.035 0.035" material="block_wood" mass="0.3"
            friction="0.6 0.01 0.001"/>
    </body>
  </worldbody>
</mujoco>
