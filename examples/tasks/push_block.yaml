name: PushBlock
description: push the block onto the green square
scene: push_block.xml
episode_steps: 240
object_body: block
object_joint: block_free
randomize: {position: [0.03, 0.03, 0.0], yaw_deg: 10, robot_joints: 0.05}
success: {type: rests_in_zone, body: block, site: block_zone, radius: 0.04, upright_cos: 0.95, max_speed: 0.05}
solved: {bodies: {block: {to_site: block_zone}}}
cameras: [front, left, right]
