"""Reading LeRobotDatasets back: one camera's frames of an episode, decoded as LeRobot decodes them, and
every episode x camera of a set of datasets as clips at an encoder's input size."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from lerobot_ag2manip.images import resize_frames

logger = logging.getLogger(__name__)


@dataclass
class Clip:
    """One camera's frames of one episode."""

    source: str  # dataset root
    episode: int
    camera: str  # the dataset's video key
    task: str
    frames: np.ndarray  # (T, S, S, 3) uint8, already at the encoder's input size
    object_state: np.ndarray | None = None  # (T, D) task-space object state (ground truth), if recorded


def check_dataset_root(root: str | Path, name: str = "dataset") -> Path:
    """``root`` as a Path, or a one-line error naming it (as ``name``) when it holds no LeRobotDataset."""
    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"{name} {root} is not a LeRobotDataset (no meta/info.json)")
    return root


def camera_keys(info: dict, camera: str, root: Path) -> list[str]:
    """``all`` -> every video key; ``front`` or ``observation.images.front`` -> that key (or an error)."""
    video = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    if camera == "all":
        return video
    key = camera if camera.startswith("observation.images.") else f"observation.images.{camera}"
    if key not in video:
        raise ValueError(f"dataset {root} has no camera key {key!r}: it has {video}")
    return [key]


def load_clips(
    roots: list[str | Path],
    camera: str = "all",
    image_size: int | None = 128,
    min_frames: int = 3,
    progress: bool = True,
) -> tuple[list[Clip], int]:
    """Decode every episode x camera of the datasets at ``roots``, resized to ``image_size`` (None: as
    recorded).

    Returns (clips, number of clips skipped because they have fewer than ``min_frames`` frames)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    clips, skipped = [], 0
    for root in map(Path, roots):
        info_file = check_dataset_root(root) / "meta" / "info.json"
        info = json.loads(info_file.read_text())
        keys = camera_keys(info, camera, root)
        dataset = LeRobotDataset(f"local/{root.name}", root=root)
        meta = dataset.meta
        states = recorded_object_states(dataset)
        for ep in tqdm(range(meta.total_episodes), desc=f"decode {root.name}", disable=not progress):
            record = meta.episodes[ep]
            length = record["dataset_to_index"] - record["dataset_from_index"]
            if length < min_frames:
                skipped += len(keys)
                continue
            task = record["tasks"][0] if record["tasks"] else ""
            start = record["dataset_from_index"]
            state = None if states is None else states[start : start + length]
            for key in keys:
                frames = decode_episode(dataset, ep, key)
                clips.append(Clip(str(root), ep, key, task, resize_frames(frames, image_size), state))
    if skipped:
        logger.warning("skipped %d clips shorter than %d frames", skipped, min_frames)
    if not clips:
        raise ValueError(f"no clip of at least {min_frames} frames in {[str(r) for r in roots]}")
    return clips, skipped


def recorded_object_states(dataset) -> np.ndarray | None:
    """(N, D) float64 task-space object state of every frame of a LeRobotDataset (positions and joint
    values of ``observation.environment_state``, orientations left out); None if it was not recorded."""
    from lerobot.utils.constants import OBS_ENV_STATE

    from lerobot_ag2manip.sim.objects import task_space_columns

    feature = dataset.meta.features.get(OBS_ENV_STATE)
    if feature is None:
        return None
    columns = task_space_columns(feature["names"])
    values = np.asarray(dataset.hf_dataset.with_format("numpy")[OBS_ENV_STATE], dtype=np.float64)
    return values.reshape(len(values), -1)[:, columns]


def decode_episode(dataset, episode: int, key: str) -> np.ndarray:
    """One camera's frames of one episode of a LeRobotDataset as (T, H, W, 3) uint8, read as LeRobot reads
    them: a video with its backend and timestamps, an ``image`` feature from the frame tables. A video that
    cannot give every frame is named, with the first episode frame it fails at."""
    from lerobot.datasets.video_utils import decode_video_frames

    root, meta = dataset.root, dataset.meta
    record = meta.episodes[episode]
    length = record["dataset_to_index"] - record["dataset_from_index"]
    if key not in meta.video_keys:  # PNGs in the rows, read back as (3, H, W) floats in [0, 1]
        start, stop = record["dataset_from_index"], record["dataset_to_index"]
        images = torch.stack(list(dataset.hf_dataset.select_columns([key])[start:stop][key]))
        return images.mul(255).round().to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()
    start = record[f"videos/{key}/from_timestamp"]
    timestamps = [start + t / meta.fps for t in range(length)]
    path = Path(root) / meta.get_video_file_path(episode, key)

    def decode(stamps: list[float]) -> torch.Tensor:
        return decode_video_frames(path, stamps, 1e-4, return_uint8=True)  # (T, 3, H, W) uint8

    try:
        frames = decode(timestamps)
        if len(frames) != length:
            raise ValueError(f"{len(frames)} frames decoded for {length} timestamps")
    except Exception as err:  # any backend's error: find the first frame that fails (error path only)
        good, bad = 0, length  # prefixes of `good` frames decode; `bad` frames do not
        while bad - good > 1:
            mid = (good + bad) // 2
            try:
                decode(timestamps[:mid])
                good = mid
            except Exception:  # noqa: BLE001 - the same failure, earlier or later
                bad = mid
        reason = " ".join(str(err).split())[:300]
        raise ValueError(
            f"dataset {root}: video {path} cannot be decoded at episode {episode} frame {bad - 1} "
            f"({key}, t = {timestamps[bad - 1]:.3f} s): {reason}"
        ) from err
    return frames.permute(0, 2, 3, 1).contiguous().numpy()
