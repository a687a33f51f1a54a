"""LeRobot plugin entry point: LeRobot imports this module by its distribution name; it registers everything."""

import lerobot_ag2manip  # noqa: F401
