"""The ``ag2manip_awr`` policy. Importing registers its config (``--policy.type=ag2manip_awr``) and its
clamp processor step; LeRobot finds the model and processors by its naming convention."""

from lerobot_ag2manip.policies.ag2manip_awr import processor_ag2manip_awr  # noqa: F401
from lerobot_ag2manip.policies.ag2manip_awr.configuration_ag2manip_awr import Ag2ManipAWRConfig

__all__ = ["Ag2ManipAWRConfig"]
