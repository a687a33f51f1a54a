"""Configuration of ``ag2manip_act``: every field is ACT's (see ``lerobot.policies.act.ACTConfig``)."""

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig


@PreTrainedConfig.register_subclass("ag2manip_act")
@dataclass
class Ag2ManipACTConfig(ACTConfig):
    """ACT with per-sample losses, so that LeRobot's sample weighting (RA-BC) applies to it."""
