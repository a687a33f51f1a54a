name: PickBag
description: pick up the bag by its handle
scene: pick_bag.xml
episode_steps: 240
object_body: bag
object_joint: bag_free
randomize: {position: [0.04, 0.05, 0.0], yaw_deg: 6, robot_joints: 0.05}
success: {type: lifted_and_held, body: bag, height: 0.10, hold_s: 0.5}
solved: {bodies: {bag: {offset: [0.0, 0.0, 0.15]}}}
cameras: [front, left, right]
reward_camera: left
# The human hand's fingers wrap across the strap, forearm toward the robot's side of the table.
hand: {yaw_deg: -90, offset: [0.0, 0.0, 0.0]}
expert:
  - {type: gripper, width: 0.08, duration: 0.3}
  - {type: move, site: bag_grasp, offset: [0.0, 0.0, -0.12], duration: 1.6}
  - {type: move, site: bag_grasp, offset: [0.0, 0.0, 0.0], duration: 1.0, grasp: true}
  - {type: gripper, width: 0.0, duration: 0.6}
  - {type: shift, offset: [0.0, 0.0, 0.18], duration: 1.5, moves_object: true}
  - {type: wait, duration: 2.0}
