"""``ag2manip-pretrain``: pre-train the agent-agnostic encoder (or the R3M-style / VIP baselines).

ag2manip-pretrain --datasets=data/hand_agnostic/PushDrawer,data/hand_agnostic/PickBag --output_dir=enc/ours
ag2manip-pretrain --datasets=data/hand/PushDrawer --objective=r3m --output_dir=enc/r3m
ag2manip-pretrain ... --paper_model=true                    # ResNet-50, K = 1024, 256 px
accelerate launch --multi_gpu -m lerobot_ag2manip.scripts.pretrain ...   # several GPUs, no code change
"""

from __future__ import annotations

import json
import logging

from lerobot_ag2manip.encoder.train import PretrainConfig, pretrain
from lerobot_ag2manip.scripts import console_script, parse_flags


def run(cfg: PretrainConfig) -> dict:
    summary = pretrain(cfg)
    if summary:
        print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=2))
    return summary


@console_script("ag2manip-pretrain")
def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    run(parse_flags(PretrainConfig))


if __name__ == "__main__":
    main()
