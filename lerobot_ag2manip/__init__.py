"""Ag2Manip for LeRobot.

Importing the package registers its gymnasium envs (``Ag2Manip/<Task>-v0``). Its LeRobot plugins
(``--env.type=ag2manip``, ``--policy.type=ag2manip_awr`` / ``ag2manip_act``, ``--robot.type=franka_fr3``,
camera ``type: video_file``) register when their modules are imported: LeRobot's commands import them all
through the ``lerobot_env_ag2manip`` distribution, and this package's commands import the ones they parse.
Importing them all here made every ``ag2manip-*`` command import LeRobot's policy configs (and diffusers)
before its first line.
"""

import os

# Offscreen rendering with no display: MuJoCo picks its GL backend when it is first imported, so this must
# come before any submodule imports mujoco (scripts import this package first for it).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole config for every video it encodes otherwise

from lerobot_ag2manip import sim  # noqa: E402, F401

__version__ = "0.1.0"
