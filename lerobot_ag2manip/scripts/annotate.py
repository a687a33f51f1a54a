"""``ag2manip-annotate``: per-frame agent-agnostic progress of a LeRobotDataset, as the parquet LeRobot's
RA-BC sample weighting reads (keyed by ``index``; column ``progress_sparse``, its default head), so that any
policy whose ``forward`` gives per-sample losses trains on it:

    ag2manip-annotate --dataset_root=data/PushDrawer --encoder_path=enc/ours/encoder --camera=front
    lerobot-train --dataset.root=data/PushDrawer ... --sample_weighting.type=rabc

By default the file goes where RA-BC looks for it, ``<dataset_root>/sarm_progress.parquet``. When
``dataset_root`` is the agent-agnostic copy (``ag2manip-mask``), pass ``--output`` to place the file by the
raw dataset you train on (both index the same frames).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import torch

from lerobot_ag2manip.datasets.frames import check_dataset_root
from lerobot_ag2manip.encoder.modeling_encoder import encoder_or_default, load_encoder
from lerobot_ag2manip.progress.annotation import RABC_FILE, annotate_progress, write_parquet
from lerobot_ag2manip.scripts import console_script, parse_flags


@dataclass
class AnnotateConfig:
    """Flags of ``ag2manip-annotate``.

    Attributes:
        dataset_root: the LeRobotDataset whose frames are embedded.
        encoder_path: a saved encoder (directory or Hub id); unset: the shipped default encoder.
        camera: the camera name or ``observation.images.<camera>`` key to embed.
        goal_image: a task goal image at the camera's size; default: each episode's last frame.
        output: the parquet to write (default ``<dataset_root>/sarm_progress.parquet``).
        device: where the encoder runs.
    """

    dataset_root: Path | None = None
    encoder_path: str | None = None
    camera: str = "front"
    goal_image: Path | None = None
    output: Path | None = None
    device: str = "cpu"


def run(cfg: AnnotateConfig) -> dict:
    if cfg.dataset_root is None:
        raise ValueError("pass --dataset_root=DIR")
    check_dataset_root(cfg.dataset_root)  # before the encoder loads (and is announced)
    encoder = load_encoder(encoder_or_default(cfg.encoder_path, "--encoder_path"), cfg.device)
    with torch.inference_mode():
        table = annotate_progress(cfg.dataset_root, encoder, cfg.camera, cfg.goal_image)
    output = write_parquet(table, cfg.output or Path(cfg.dataset_root) / RABC_FILE)
    final = table.groupby("episode_index")["progress"].last()
    summary = {
        "output": str(output),
        "frames": len(table),
        "episodes": int(table["episode_index"].nunique()),
        "final_progress_median": float(final.median()),
    }
    print(json.dumps(summary))
    return summary


@console_script("ag2manip-annotate")
def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    run(parse_flags(AnnotateConfig))


if __name__ == "__main__":
    main()
