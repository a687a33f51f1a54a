"""Per-frame progress toward the goal in the agent-agnostic embedding, for every frame of a LeRobotDataset.

progress_t = (S(z_t, z_g) - S(z_0, z_g)) / |S(z_0, z_g)|: 0 at the episode's first frame, 1 at the goal
(for the negative-L2 similarity), negative when the scene moves away from it. The goal is the episode's
last frame or one task goal image. Being normalised per episode, it is comparable across encoders, which
the raw similarity is not.

One table serves two consumers:
- the ``ag2manip_awr`` policy's advantage weights (it reads the table through ``cached_progress``);
- LeRobot's RA-BC sample weighting, which reads ``sarm_progress.parquet`` keyed by the global frame
  ``index``, column ``progress_<head_mode>``: ``lerobot-train --sample_weighting.type=rabc`` finds it at the
  dataset root by default. In LeRobot, ``progress_sparse`` and ``progress_dense`` are the outputs of SARM's
  two heads (coarse subtask stages, fine-grained annotations); one encoder gives one progress signal, so it
  is written as ``progress_sparse`` (RA-BC's default head) and ``progress_dense`` is left out, as LeRobot's
  own single-signal annotators (Robometer, TopReward) do. ``--sample_weighting.head_mode=dense`` is then
  refused by LeRobot when it reads the table, not silently given a copy.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lerobot_ag2manip import fileio
from lerobot_ag2manip.datasets.frames import camera_keys, check_dataset_root, load_clips
from lerobot_ag2manip.encoder.modeling_encoder import WEIGHTS_NAME, AgentAgnosticEncoder
from lerobot_ag2manip.encoder.objectives import progress_fraction, similarity
from lerobot_ag2manip.images import read_goal_image, resize_frames

log = logging.getLogger(__name__)

RABC_FILE = "sarm_progress.parquet"  # the name lerobot-train's RA-BC weighter looks for at the dataset root
COLUMNS = [
    "index",
    "episode_index",
    "frame_index",
    "similarity",
    "progress",
    "progress_sparse",
]


def camera_shape(root: Path, camera: str) -> tuple[str, tuple[int, int, int]]:
    """The key and (H, W, 3) of one camera: progress is measured in one view, so ``all`` is refused."""
    info = json.loads((root / "meta" / "info.json").read_text())
    keys = camera_keys(info, camera, root)
    if len(keys) != 1:
        names = [k.removeprefix("observation.images.") for k in keys]
        raise ValueError(f"camera={camera!r}: progress is measured in one camera; pick one of {names}")
    return keys[0], tuple(info["features"][keys[0]]["shape"])


def annotate_progress(
    root: str | Path,
    encoder: AgentAgnosticEncoder,
    camera: str,
    goal_image: str | Path | None = None,
    show_progress: bool = True,
) -> pd.DataFrame:
    """One row per frame of the dataset at ``root`` (columns ``COLUMNS``), from the frames of ``camera``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    root = check_dataset_root(root)
    key, shape = camera_shape(root, camera)
    size = encoder.config.image_size
    z_goal_image = None
    if goal_image is not None:
        z_goal_image = encoder.embed(resize_frames(read_goal_image(goal_image, shape)[None], size))[0]
    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    clips, _ = load_clips([root], key, size, min_frames=1, progress=show_progress)
    tables = []
    for clip in clips:
        try:
            z = encoder.embed(clip.frames)  # (T, K)
            z_goal = z[-1] if z_goal_image is None else z_goal_image
            progress = progress_fraction(z, z[:1], z_goal[None], encoder.config.similarity)
        except ValueError as error:
            raise ValueError(f"dataset {root}, episode {clip.episode} ({key}): {error}") from None
        start = int(meta.episodes[clip.episode]["dataset_from_index"])
        frames = np.arange(len(z))
        tables.append(
            pd.DataFrame(
                {
                    "index": start + frames,
                    "episode_index": clip.episode,
                    "frame_index": frames,
                    "similarity": similarity(z, z_goal[None], encoder.config.similarity).numpy(),
                    "progress": progress.numpy(),
                }
            )
        )
    table = pd.concat(tables, ignore_index=True)
    table["progress_sparse"] = table["progress"]  # the column name RA-BC reads by default
    return table[COLUMNS]


def write_parquet(table: pd.DataFrame, path: str | Path) -> Path:
    """Atomic: a reader never sees a half-written file."""
    path = Path(path)
    fileio.write_file(path, lambda tmp: table.to_parquet(tmp, index=False))
    return path


def dataset_fingerprint(root: Path) -> str:
    """Changes whenever the dataset's episodes, frames or videos change: the metadata, the frame tables and
    the videos are hashed by content (SHA-256 reads ~1 GB/s here: a second for a large dataset, far less
    than annotating it)."""
    digest = hashlib.sha256()
    for pattern in ("meta/info.json", "meta/episodes/**/*.parquet", "data/**/*.parquet", "videos/**/*.mp4"):
        for file in sorted(root.glob(pattern)):
            digest.update(f"{file.relative_to(root)}:{fileio.file_sha256(file)}".encode())
    return digest.hexdigest()


def cached_progress(
    root: str | Path,
    encoder_path: str | Path,
    camera: str,
    goal_image: str | Path | None = None,
    cache_dir: str | Path | None = None,
    device: str = "cpu",
) -> tuple[pd.DataFrame, Path]:
    """``annotate_progress`` computed once per (dataset content, encoder weights, camera, goal image) and
    kept in ``cache_dir``: a changed dataset or encoder gets a new key, so a stale table is never read."""
    root, encoder_dir = Path(root), Path(encoder_path)
    if not (encoder_dir / WEIGHTS_NAME).is_file():
        raise FileNotFoundError(
            f"encoder_path {encoder_dir} is not a saved encoder (no {WEIGHTS_NAME}; expected the "
            "'encoder' folder written by ag2manip-pretrain)"
        )
    check_dataset_root(root)
    key = {
        "dataset": dataset_fingerprint(root),
        "encoder": fileio.file_sha256(encoder_dir / WEIGHTS_NAME),
        "encoder_config": (encoder_dir / "config.json").read_text(),
        "camera": camera,
        "goal": None if goal_image is None else fileio.file_sha256(goal_image),
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:24]
    path = Path(cache_dir or fileio.cache_dir("progress")) / f"{root.name}-{digest}.parquet"
    if path.is_file():
        return pd.read_parquet(path), path
    # Building the encoder draws its initial weights before loading them: without the fork, a policy's
    # training took another random course when its table was computed than when it was read.
    with torch.random.fork_rng(devices=[]), torch.inference_mode():
        encoder = AgentAgnosticEncoder.from_pretrained(encoder_dir, device=device)
        table = annotate_progress(root, encoder, camera, goal_image)
    return table, write_parquet(table, path)
