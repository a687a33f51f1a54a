"""A trial, not a feature: ``ag2manip-learn`` with the proxy's reward computed on the encoder trunk's
feature map after stage ``--layer`` (flattened, no pooling) instead of the embedding; every other setting
is the default. ``reward_start_slope.py --signals`` screens the same features without training.

    MUJOCO_GL=egl .venv/bin/python benchmarks/spatial_reward_trial.py --layer=4 -- \
      --task_file=examples/tasks/push_block.yaml --seed=0 --stop_after=proxy \
      --output_dir=outputs/spatial/push_block/seed0
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

import lerobot_ag2manip.proxy.reward as reward
import lerobot_ag2manip.proxy.train as train
from lerobot_ag2manip.encoder.modeling_encoder import AgentAgnosticEncoder
from lerobot_ag2manip.policies.ag2manip_awr.modeling_ag2manip_awr import EncoderBackbone
from lerobot_ag2manip.scripts.learn import main as learn


def map_embedding(layer: int):
    backbones: dict[int, EncoderBackbone] = {}  # per encoder: built once, not at every reward step

    def embed(encoder: AgentAgnosticEncoder, images: np.ndarray, precision: str = "fp32") -> torch.Tensor:
        if id(encoder) not in backbones:
            backbones[id(encoder)] = EncoderBackbone(encoder, spatial_layer=layer).eval()  # frozen
        backbone = backbones[id(encoder)]
        bf16 = reward.resolve_precision(precision) == "bf16"
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            batches = [images[i : i + 64] for i in range(0, len(images), 64)]
            return torch.cat([backbone(encoder.preprocess(batch)).float() for batch in batches])

    return embed


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--layer", type=int, default=4, choices=(1, 2, 3, 4))
    parser.add_argument("learn_flags", nargs="*", help="ag2manip-learn's flags, after --")
    args = parser.parse_args()
    reward.embed = train.embed = map_embedding(args.layer)  # the two places the proxy's reward embeds
    sys.argv = ["ag2manip-learn", *args.learn_flags]
    learn()


if __name__ == "__main__":
    main()
