"""LeRobot policy plugins: ``--policy.type=ag2manip_awr`` (progress-weighted regression) and
``--policy.type=ag2manip_act`` (ACT with per-sample losses, for RA-BC)."""

from lerobot_ag2manip.policies import ag2manip_act, ag2manip_awr  # noqa: F401
