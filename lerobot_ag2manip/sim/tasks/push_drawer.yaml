name: PushDrawer
description: push the drawer closed
scene: push_drawer.xml
episode_steps: 240
object_body: cabinet
object_joint: drawer_slide
randomize: {position: [0.03, 0.04, 0.0], yaw_deg: 5, robot_joints: 0.05}
start_joints: {drawer_slide: [0.18, 0.22]}
success: {type: joint_within, joint: drawer_slide, target: 0.0, tolerance: 0.02}
solved: {joints: {drawer_slide: 0.0}}
cameras: [front, left, right]
reward_camera: left
# The human hand pushes with its knuckles (palm down) at the handle bar's height.
hand: {yaw_deg: 0, offset: [0.005, 0.0, 0.03]}
# Offsets are in the target site's frame: its z axis points down the fingers, so -z is "back up".
expert:
  - {type: gripper, width: 0.0, duration: 0.4}
  - {type: move, site: drawer_push, offset: [-0.07, 0.0, -0.1], duration: 1.6}
  - {type: move, site: drawer_push, offset: [-0.07, 0.0, 0.0], duration: 0.8}
  - {type: move, site: drawer_push, offset: [0.0, 0.0, 0.0], duration: 0.8, grasp: true}
  - {type: follow_joint, joint: drawer_slide, target: -0.015, duration: 2.2, moves_object: true}
  - {type: wait, duration: 1.0}
