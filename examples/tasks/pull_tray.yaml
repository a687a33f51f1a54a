name: PullTray
description: pull the tray out of the chest
scene: pull_tray.xml
episode_steps: 240
object_body: chest
object_joint: tray_slide
randomize: {position: [0.03, 0.04, 0.0], yaw_deg: 5, robot_joints: 0.05}
start_joints: {tray_slide: [0.0, 0.02]}
success: {type: joint_within, joint: tray_slide, target: 0.2, tolerance: 0.04}
solved: {joints: {tray_slide: 0.2}}
cameras: [front, left, right]
