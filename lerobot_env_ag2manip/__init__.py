"""LeRobot plugin entry point: LeRobot imports it by distribution name; it registers everything."""

import lerobot_ag2manip  # noqa: F401
