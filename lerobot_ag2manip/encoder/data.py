"""Frames for pre-training and progress: episodes of LeRobotDatasets decoded once into memory, and the
seeded samplers of frame tuples the objectives need."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from tqdm import tqdm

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
        info_file = root / "meta" / "info.json"
        if not info_file.is_file():
            raise FileNotFoundError(f"dataset {root} is not a LeRobotDataset (no meta/info.json)")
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


def resize_frames(frames: torch.Tensor | np.ndarray, size: int | None) -> np.ndarray:
    """(T, 3, H, W) or (T, H, W, 3) uint8 -> (T, size, size, 3) uint8 (None: the frames' own size)."""
    x = torch.as_tensor(frames)
    if x.shape[-1] == 3 and x.shape[1] != 3:
        x = x.permute(0, 3, 1, 2)
    if size is not None and x.shape[-2:] != (size, size):
        x = F.interpolate(x.float(), size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        x = x.round().clamp(0, 255).byte()
    return x.permute(0, 2, 3, 1).contiguous().numpy()


SAMPLE_FROM = ("all", "scene_change")
SCENE_CHANGE = 0.1  # of the clip's largest change from its first frame


def scene_change_start(frames: np.ndarray) -> int:
    """The first frame whose mean absolute difference from frame 0 exceeds ``SCENE_CHANGE`` of the clip's
    largest such difference: in agent-agnostic video, about where the object starts to move. From pixels
    alone, so it works on human videos without any annotation."""
    first = frames[0].astype(np.float32)
    change = np.array([np.abs(f.astype(np.float32) - first).mean() for f in frames])
    if change.max() <= 0:
        return 0
    return int(np.argmax(change > SCENE_CHANGE * change.max()))


class FrameTupleSampler:
    """Seeded batches of frame tuples from clips; its state (the generator) is saved with checkpoints so a
    resumed run draws the same data as an uninterrupted one.

    ``tcn``/``r3m``: (i < j < k) from one clip, the clip's episode id for negatives. ``vip``: (start, t, t+1,
    end) of a random sub-clip. Clips are drawn without replacement inside a batch when there are enough.

    ``sample_from="scene_change"`` draws the tuples only from a clip's frames from ``scene_change_start`` on:
    in agent-agnostic video the frames before the object first moves differ by inpainting residue alone,
    and contrasting them in time teaches the encoder to read that residue instead of the object.
    """

    def __init__(
        self, clips: list[Clip], objective: str, batch_size: int, seed: int = 0, sample_from: str = "all"
    ):
        if objective not in ("tcn", "r3m", "vip"):
            raise ValueError(f"objective={objective!r}: expected 'tcn', 'r3m' or 'vip'")
        if sample_from not in SAMPLE_FROM:
            raise ValueError(f"sample_from={sample_from!r}: expected one of {SAMPLE_FROM}")
        self.clips, self.objective, self.batch_size = clips, objective, batch_size
        starts = [scene_change_start(c.frames) if sample_from == "scene_change" else 0 for c in clips]
        self.first = [min(start, len(c.frames) - 4) for start, c in zip(starts, clips, strict=True)]
        self.rng = np.random.default_rng(seed)
        # Negatives must come from other episodes, not from another camera of the same one.
        episodes = {(c.source, c.episode) for c in clips}
        self._episode_id = {key: i for i, key in enumerate(sorted(episodes))}

    def sample(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(frames (B, n, S, S, 3) uint8, episode ids (B,)) with n = 3 (tcn, r3m) or 4 (vip)."""
        rng = self.rng
        replace = len(self.clips) < self.batch_size
        chosen = rng.choice(len(self.clips), self.batch_size, replace=replace)
        tuples, ids = [], []
        for c in chosen:
            clip, first = self.clips[c], self.first[c]
            n = len(clip.frames) - first
            if self.objective == "vip":
                start, end = np.sort(rng.choice(n, 2, replace=False))
                t = rng.integers(start, end)  # start <= t < end, so t + 1 <= end
                index = first + np.array([start, t, t + 1, end])
            else:
                index = first + np.sort(rng.choice(n, 3, replace=False))
            tuples.append(clip.frames[index])
            ids.append(self._episode_id[(clip.source, clip.episode)])
        return torch.from_numpy(np.stack(tuples)), torch.tensor(ids)

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]


def augment(images: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Mild augmentation of (N, 3, S, S) float images in [0, 1]: a random crop of 85-100 % of the side,
    resized back, and brightness / contrast jitter of +-20 %."""
    n, _, size, _ = images.shape
    scale = torch.empty(n).uniform_(0.85, 1.0, generator=generator)
    out = torch.empty_like(images)
    for b in range(n):
        side = max(8, int(round(size * scale[b].item())))
        top = int(torch.randint(0, size - side + 1, (1,), generator=generator))
        left = int(torch.randint(0, size - side + 1, (1,), generator=generator))
        crop = images[b : b + 1, :, top : top + side, left : left + side]
        out[b] = F.interpolate(crop, size=(size, size), mode="bilinear", align_corners=False)[0]
    brightness = torch.empty(n, 1, 1, 1).uniform_(0.8, 1.2, generator=generator)
    contrast = torch.empty(n, 1, 1, 1).uniform_(0.8, 1.2, generator=generator)
    mean = out.mean(dim=(1, 2, 3), keepdim=True)
    return ((out - mean) * contrast + mean * brightness).clamp(0, 1)
