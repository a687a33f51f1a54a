name: CloseCabinet
description: close the cabinet door
scene: close_cabinet.xml
episode_steps: 260
object_body: cabinet
object_joint: door_hinge
randomize: {position: [0.03, 0.03, 0.0], yaw_deg: 4, robot_joints: 0.05}
start_joints: {door_hinge: [1.1, 1.3]}
success: {type: joint_within, joint: door_hinge, target: 0.0, tolerance: 0.1}
solved: {joints: {door_hinge: 0.0}}
cameras: [front, left, right]
reward_camera: left
# The human hand pushes the door with its knuckles (palm down).
hand: {yaw_deg: 0, offset: [0.007, 0.0, 0.03]}
expert:
  - {type: gripper, width: 0.0, duration: 0.4}
  - {type: move, site: door_push, offset: [0.0, 0.0, -0.14], duration: 1.8}
  - {type: move, site: door_push, offset: [0.0, 0.0, 0.0], duration: 1.0, grasp: true}
  - {type: follow_joint, joint: door_hinge, target: -0.06, duration: 3.2, moves_object: true}
  - {type: wait, duration: 1.0}
