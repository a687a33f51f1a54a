name: MoveBasket
description: move the basket onto the red target zone
scene: move_basket.xml
episode_steps: 320
object_body: basket
object_joint: basket_free
randomize: {position: [0.03, 0.03, 0.0], yaw_deg: 6, robot_joints: 0.05}
success: {type: rests_in_zone, body: basket, site: target_zone, radius: 0.05, upright_cos: 0.95, max_speed: 0.05}
solved: {bodies: {basket: {to_site: target_zone}}}
cameras: [front, left, right]
reward_camera: left
# The human hand's fingers wrap across the handle bar, forearm toward the robot's side of the table.
hand: {yaw_deg: -90, offset: [0.0, 0.0, 0.0]}
expert:
  - {type: gripper, width: 0.08, duration: 0.3}
  - {type: move, site: basket_grasp, offset: [0.0, 0.0, -0.12], duration: 1.6}
  - {type: move, site: basket_grasp, offset: [0.0, 0.0, 0.0], duration: 1.0, grasp: true}
  - {type: gripper, width: 0.0, duration: 0.6}
  - {type: shift, offset: [0.0, 0.0, 0.08], duration: 1.0}
  - {type: carry, body: basket, site: target_zone, offset: [0.0, 0.0, 0.08], duration: 2.2, moves_object: true}
  - {type: shift, offset: [0.0, 0.0, -0.075], duration: 1.0}
  - {type: gripper, width: 0.08, duration: 0.5}
  - {type: shift, offset: [0.0, 0.0, 0.1], duration: 1.0}
  - {type: wait, duration: 1.0}
