"""The Franka FR3 as a LeRobot robot (``--robot.type=franka_fr3``), through franky-control."""

from lerobot_ag2manip.robots.franka_fr3.config_franka_fr3 import FrankaFR3Config
from lerobot_ag2manip.robots.franka_fr3.franka_fr3 import FrankaFR3, FrankaFR3Error

__all__ = ["FrankaFR3", "FrankaFR3Config", "FrankaFR3Error"]
