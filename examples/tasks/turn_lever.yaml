name: TurnLever
description: turn the valve lever a quarter turn
scene: turn_lever.xml
episode_steps: 240
object_body: valve
object_joint: lever_turn
randomize: {position: [0.03, 0.04, 0.0], yaw_deg: 5, robot_joints: 0.05}
start_joints: {lever_turn: [0.0, 0.05]}
success: {type: joint_within, joint: lever_turn, target: 1.57, tolerance: 0.2}
solved: {joints: {lever_turn: 1.57}}
cameras: [front, left, right]
