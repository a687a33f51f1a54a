name: OpenBox
description: open the box's lid
scene: open_box.xml
episode_steps: 240
object_body: box
object_joint: lid_hinge
randomize: {position: [0.03, 0.04, 0.0], yaw_deg: 5, robot_joints: 0.05}
start_joints: {lid_hinge: [0.0, 0.03]}
success: {type: joint_within, joint: lid_hinge, target: 1.45, tolerance: 0.45}
solved: {joints: {lid_hinge: 1.45}}
cameras: [front, left, right]
