"""``ag2manip-mask``: a LeRobotDataset in, its agent-agnostic copy out (agent masked and inpainted).

ag2manip-mask --input_root=data/push_drawer --output_dir=data/push_drawer_agnostic
ag2manip-mask --input_root=... --masker=provided --masks_dir=my_masks --inpainter=flow --dilation_px=4
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import draccus

from lerobot_ag2manip.datasets.agent_agnostic import make_agent_agnostic


@dataclass
class MaskConfig:
    """Flags of ``ag2manip-mask``.

    Attributes:
        input_root: the input LeRobotDataset's root folder.
        output_dir: where the agent-agnostic dataset is written (must not exist or be empty).
        repo_id: the input's repo id (default ``local/<folder name>``).
        output_repo_id: the output's repo id (default ``<repo_id>_agent_agnostic``).
        cameras: comma-separated cameras to process (default: every camera of the input).
        masker: ``simulation`` (masks recorded with the dataset) or ``provided`` (``masks_dir``, same layout:
            ``agent_masks/episode_XXXXXX.npz``, per camera a bit-packed (T, H, W) array).
        masks_dir: folder of provided masks.
        dilation_px: how far masks grow before inpainting (agent edges and shadows go too).
        inpainter: ``temporal`` (static cameras), ``flow`` (moving cameras, DIS optical flow), ``spatial``.
    """

    input_root: Path = Path("outputs/record")
    output_dir: Path = Path("outputs/agent_agnostic")
    repo_id: str | None = None
    output_repo_id: str | None = None
    cameras: str | None = None
    masker: str = "simulation"
    masks_dir: Path | None = None
    dilation_px: int = 2
    inpainter: str = "temporal"


def run(cfg: MaskConfig) -> dict:
    summary = make_agent_agnostic(
        cfg.input_root,
        cfg.output_dir,
        repo_id=cfg.repo_id,
        cameras=[c.strip() for c in cfg.cameras.split(",")] if cfg.cameras else None,
        masker=cfg.masker,
        masks_dir=cfg.masks_dir,
        dilation_px=cfg.dilation_px,
        inpainter=cfg.inpainter,
        output_repo_id=cfg.output_repo_id,
    )
    print(json.dumps(summary, indent=2))
    return summary


def main() -> None:
    run(draccus.parse(MaskConfig))


if __name__ == "__main__":
    main()
