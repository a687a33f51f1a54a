<!-- OpenBox: a storage box whose lid is hinged along its far edge (joint value = opening angle, radians).
     The hinge is stiff (friction loss), so the lid stays where it is left, like a real box's friction hinge. -->
<mujoco model="open_box">
  <include file="workspace.xml"/>
  <asset>
    <material name="box_shell" rgba="0.2 0.42 0.62 1"/>
    <material name="box_lid" rgba="0.86 0.88 0.9 1"/>
    <material name="box_tab" rgba="0.9 0.55 0.1 1"/>
  </asset>
  <worldbody>
    <body name="box" pos="0.6 0 0">
      <geom name="box_bottom" type="box" size="0.1 0.13 0.005" pos="0 0 0.005" material="box_shell"/>
      <geom name="box_near" type="box" size="0.005 0.13 0.045" pos="-0.095 0 0.05" material="box_shell"/>
      <geom name="box_far" type="box" size="0.005 0.13 0.045" pos="0.095 0 0.05" material="box_shell"/>
      <geom name="box_left" type="box" size="0.09 0.005 0.045" pos="0 0.125 0.05" material="box_shell"/>
      <geom name="box_right" type="box" size="0.09 0.005 0.045" pos="0 -0.125 0.05" material="box_shell"/>
      <!-- The lid's frame sits on the hinge line (far top edge); it opens by rotating its near edge up. -->
      <body name="lid" pos="0.1 0 0.1">
        <joint name="lid_hinge" type="hinge" axis="0 1 0" range="0 1.9" damping="0.3" frictionloss="0.4"
               armature="0.01" limited="true"/>
        <geom name="lid_plate" type="box" size="0.1 0.135 0.006" pos="-0.1 0 0.006" material="box_lid"
              mass="0.25"/>
        <!-- A tab over the near edge to lift it by. -->
        <geom name="lid_tab" type="box" size="0.025 0.04 0.006" pos="-0.215 0 0.006" material="box_tab"
              mass="0.02"/>
      </body>
    </body>
  </worldbody>
</mujoco>
