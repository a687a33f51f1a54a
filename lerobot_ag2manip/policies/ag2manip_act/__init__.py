"""``ag2manip_act``: LeRobot's ACT, unchanged, plus per-sample losses (``forward(batch, reduction="none")``).

LeRobot 0.6's in-tree ACT returns only a batch-mean loss, so ``lerobot-train --sample_weighting.type=rabc``
cannot weight it (RA-BC calls ``forward(batch, reduction="none")``). This type is what trains ACT on
agent-agnostic progress: ``--policy.type=ag2manip_act --sample_weighting.type=rabc``.
"""

from lerobot_ag2manip.policies.ag2manip_act.configuration_ag2manip_act import Ag2ManipACTConfig

__all__ = ["Ag2ManipACTConfig"]
