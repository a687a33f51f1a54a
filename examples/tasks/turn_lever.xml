<!-- TurnLever: a valve on a post with a horizontal lever that turns about the post's upright axis (joint value
     = turn angle, radians, clockwise seen from above). It starts pointing toward +y (the robot's
     left) and is turned a quarter turn to point away from the robot. -->
<mujoco model="turn_lever">
  <include file="workspace.xml"/>
  <asset>
    <material name="valve_post" rgba="0.45 0.47 0.5 1"/>
    <material name="valve_lever" rgba="0.8 0.12 0.12 1"/>
    <material name="valve_knob" rgba="0.12 0.12 0.14 1"/>
  </asset>
  <worldbody>
    <body name="valve" pos="0.56 -0.08 0">
      <geom name="valve_base" type="cylinder" size="0.06 0.01" pos="0 0 0.01" material="valve_post"/>
      <geom name="valve_post" type="cylinder" size="0.025 0.06" pos="0 0 0.08" material="valve_post"/>
      <body name="lever" pos="0 0 0.155">
        <joint name="lever_turn" type="hinge" axis="0 0 -1" range="-0.2 1.9" damping="0.4" frictionloss="0.3"
               armature="0.01" limited="true"/>
        <geom name="lever_hub" type="cylinder" size="0.03 0.012" material="valve_lever" mass="0.05"/>
        <geom name="lever_arm" type="box" size="0.018 0.1 0.01" pos="0 0.11 0" material="valve_lever"
              mass="0.05"/>
        <geom name="lever_knob" type="capsule" fromto="0 0.2 -0.005 0 0.2 0.05" size="0.015"
              material="valve_knob" mass="0.02"/>
      </body>
    </body>
  </worldbody>
</mujoco>
