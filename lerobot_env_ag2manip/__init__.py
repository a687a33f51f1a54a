"""LeRobot plugin entry point: LeRobot imports it by distribution name; it registers every plugin."""

import lerobot_ag2manip  # noqa: F401  first: it sets MUJOCO_GL before anything imports mujoco

# isort: split
from lerobot_ag2manip import policies  # noqa: F401  --policy.type=ag2manip_awr / ag2manip_act
from lerobot_ag2manip.cameras import video_file  # noqa: F401  camera type: video_file
from lerobot_ag2manip.robots import franka_fr3  # noqa: F401  --robot.type=franka_fr3
from lerobot_ag2manip.sim import lerobot_env  # noqa: F401  --env.type=ag2manip
