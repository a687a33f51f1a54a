"""LeRobotDataset in, agent-agnostic LeRobotDataset out: mask the agent in every frame and inpaint the hole.

The output keeps the input's episodes, fps, tasks, ``observation.state`` and ``action``; its camera videos
are the inpainted frames. ``ag2manip_mask.json`` beside the data records the masker, dilation and
inpainter; ``previews/`` holds before / mask / after pictures of a few frames. Masks that the job made itself
(``person``, ``robot_silhouette``) are kept in the output's ``agent_masks/``, the layout of provided masks, so
that another job can take them as they are (``masker="provided"``). Written to a temporary
sibling directory and moved into place when complete.

Resuming: every finished episode's inpainted frames are kept in ``.<output>.episodes/`` beside the output
until the job completes, so ``resume=True`` after an interruption skips the masking and inpainting of those
episodes (LeRobot's v3 writer completes its files only at ``finalize``, so the dataset itself is re-written
from them; that is video encoding, a fraction of the work).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from lerobot_ag2manip.datasets.frames import check_dataset_root, decode_episode
from lerobot_ag2manip.datasets.inpaint import CLASSICAL_INPAINTERS, dilate_masks, load_inpainter
from lerobot_ag2manip.datasets.person import PersonMaskSettings, PersonSegmenter
from lerobot_ag2manip.datasets.recorder import MASKS_DIR, load_agent_masks, save_agent_masks
from lerobot_ag2manip.datasets.silhouette import CameraPose, RobotSilhouette
from lerobot_ag2manip.fileio import (
    file_sha256,
    finalize,
    partial_dir,
    quiet_dataset_writes,
    save_episode,
    swap_into_place,
    write_file,
)

METADATA = "ag2manip_mask.json"
MASKERS = ("simulation", "provided", "robot_silhouette", "person")
MADE_MASKS = ("robot_silhouette", "person")  # the maskers whose masks are kept in the output
PREVIEWS_DIR = "previews"
INPAINTERS = CLASSICAL_INPAINTERS  # or "module:factory" for a learned one (see inpaint.load_inpainter)


@dataclass
class RecordedMasks:
    """Masks stored as ``agent_masks/episode_XXXXXX.npz`` (per camera, bit-packed (T, H, W)): written by
    ``ag2manip-record`` in simulation ("simulation"), or by any segmenter a user runs ("provided")."""

    root: Path

    def __call__(
        self, episode: int, camera: str, frames: np.ndarray, states: np.ndarray | None
    ) -> np.ndarray:
        masks = load_agent_masks(self.root, episode)
        if camera not in masks:
            raise ValueError(
                f"masks of episode {episode} in {self.root} have no camera {camera!r}: {list(masks)}"
            )
        return masks[camera]


class SilhouetteMasks:
    """The FR3 rendered from ``observation.state`` through each camera's calibrated pose."""

    def __init__(self, poses: dict[str, CameraPose]):
        self.poses = poses
        self._renderers: dict[tuple[str, int, int], RobotSilhouette] = {}

    def __call__(
        self, episode: int, camera: str, frames: np.ndarray, states: np.ndarray | None
    ) -> np.ndarray:
        if states is None:
            raise ValueError("masker=robot_silhouette needs observation.state (7 FR3 joints + gripper width)")
        if camera not in self.poses:
            raise ValueError(f"no calibrated pose for camera {camera!r}: have {list(self.poses)}")
        key = (camera, *frames.shape[1:3])
        if key not in self._renderers:
            self._renderers[key] = RobotSilhouette(self.poses[camera], *frames.shape[1:3])
        return self._renderers[key](states)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()


def episode_frames(dataset, episode: int, keys: list[str]) -> tuple[list[dict], dict[str, np.ndarray]]:
    """The items of one episode of a LeRobotDataset (its non-video columns and ``task``) and, per camera
    key, its frames as (T, H, W, 3) uint8, each video decoded once."""
    meta = dataset.meta
    start, stop = meta.episodes[episode]["dataset_from_index"], meta.episodes[episode]["dataset_to_index"]
    items = [dict(dataset.hf_dataset[i]) for i in range(start, stop)]
    for item in items:
        item["task"] = meta.tasks.iloc[int(item["task_index"])].name
    for item in items:  # image features: read once below, not kept in the rows
        for key in keys:
            item.pop(key, None)
    frames = {key: decode_episode(dataset, episode, key) for key in keys}
    return items, frames


def make_agent_agnostic(
    input_root: str | Path,
    output_dir: str | Path,
    repo_id: str | None = None,
    cameras: list[str] | None = None,
    masker: str = "simulation",
    masks_dir: str | Path | None = None,
    camera_poses: dict[str, CameraPose] | None = None,
    dilation_px: int = 2,
    inpainter: str = "temporal",
    output_repo_id: str | None = None,
    progress: bool = True,
    inpainter_checkpoint: str | Path | None = None,
    device: str = "cpu",
    resume: bool = False,
    person: PersonMaskSettings | None = None,
) -> dict:
    """Write the agent-agnostic copy of the dataset at ``input_root`` to ``output_dir``; returns a summary.

    ``masker`` is one of ``MASKERS``; ``person`` sets the ``person`` masker's segmenter. ``inpainter`` is one
    of ``INPAINTERS`` or ``module:factory`` (a learned inpainter loaded from ``inpainter_checkpoint`` onto
    ``device``); ``resume`` continues an interrupted job on the same input."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    quiet_dataset_writes()
    input_root, output_dir = Path(input_root), Path(output_dir)
    if dilation_px < 0:
        raise ValueError(f"dilation_px={dilation_px}: expected >= 0 pixels")
    fill = load_inpainter(inpainter, inpainter_checkpoint, device)
    if masker == "simulation":
        get_masks = RecordedMasks(input_root)
    elif masker == "provided":
        if masks_dir is None:
            raise ValueError("masker=provided needs masks_dir (a folder with agent_masks/episode_XXXXXX.npz)")
        get_masks = RecordedMasks(Path(masks_dir))
    elif masker == "robot_silhouette":
        if not camera_poses:
            raise ValueError("masker=robot_silhouette needs camera_poses (camera -> CameraPose)")
        get_masks = SilhouetteMasks(camera_poses)
    elif masker == "person":
        get_masks = PersonSegmenter(person)
    else:
        raise ValueError(f"masker={masker!r}: expected one of {MASKERS}")
    check_dataset_root(input_root, "input")
    info = json.loads((input_root / "meta" / "info.json").read_text())
    repo_id = repo_id or f"local/{input_root.name}"
    source = LeRobotDataset(repo_id, root=input_root)
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] in ("video", "image")]
    keys = video_keys if cameras is None else [f"observation.images.{c}" for c in cameras]
    for key in keys:
        if key not in video_keys:
            raise ValueError(f"input dataset has no camera key {key!r}: it has {video_keys}")
    if output_dir.exists() and any(output_dir.iterdir()):
        raise FileExistsError(f"output_dir {output_dir} exists and is not empty: choose another")
    output_dir.parent.mkdir(parents=True, exist_ok=True)
    if not os.access(output_dir.parent, os.W_OK):
        raise PermissionError(f"output_dir {output_dir}: its parent folder is not writable")

    work = partial_dir(output_dir)
    settings = {
        "masker": masker,
        "dilation_px": dilation_px,
        "inpainter": inpainter,
        "inpainter_checkpoint": str(inpainter_checkpoint) if inpainter_checkpoint else None,
        "inpainter_checkpoint_sha256": file_sha256(inpainter_checkpoint) if inpainter_checkpoint else None,
        "cameras": keys,
        "source": str(input_root.resolve()),
        "masks_dir": str(Path(masks_dir).resolve()) if masks_dir else None,
        "person": asdict(person or PersonMaskSettings()) if masker == "person" else None,
    }
    if work.exists():
        shutil.rmtree(work)  # left by an interrupted run: nothing in it was moved into place
    done = _EpisodeCache(output_dir.parent / f".{output_dir.name}.episodes", settings, resume)
    # Cameras left out of ``cameras`` are dropped, not copied: they would still show the agent.
    dropped = set(video_keys) - set(keys)
    features = {
        k: v for k, v in info["features"].items() if k not in _LEROBOT_DEFAULT_KEYS and k not in dropped
    }
    dataset = LeRobotDataset.create(
        output_repo_id or repo_id + "_agent_agnostic",
        fps=info["fps"],
        features=features,
        root=work,
        robot_type=info.get("robot_type"),
    )
    copied = [k for k in features if k not in video_keys]
    start, masked_fraction, resumed = time.perf_counter(), [], 0
    try:
        for ep in tqdm(
            range(source.num_episodes), desc="mask + inpaint", unit="episode", disable=not progress
        ):
            items, frames = episode_frames(source, ep, keys)
            states = (
                np.stack([it["observation.state"].numpy() for it in items])
                if "observation.state" in items[0]
                else None
            )
            cached = done.load(ep)
            resumed += cached is not None
            filled, grown, made = cached or ({}, {}, {})
            for key in keys if cached is None else ():
                camera = key.removeprefix("observation.images.")
                made[camera] = get_masks(ep, camera, frames[key], states)
                grown[key] = dilate_masks(made[camera], dilation_px)
                filled[key] = fill(frames[key], grown[key])
            if cached is None:
                done.save(ep, filled, grown, made)
            if masker in MADE_MASKS:
                (work / MASKS_DIR).mkdir(exist_ok=True)
                save_agent_masks(work / MASKS_DIR / f"episode_{ep:06d}.npz", made)
            for key in keys:
                masked_fraction.append(float(grown[key].mean()))
                if ep == 0:
                    _write_preview(work / PREVIEWS_DIR, key, frames[key], grown[key], filled[key])
            for t, item in enumerate(items):
                # A (1,) feature reads back as a scalar: give it the shape the features declare.
                frame = {k: item[k].numpy().reshape(features[k]["shape"]) for k in copied}
                frame.update({k: filled[k][t] for k in keys})
                frame["task"] = item["task"]
                dataset.add_frame(frame)
            save_episode(dataset)
        finalize(dataset)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        done.remove(only_if_empty=True)  # finished episodes stay for --resume
        raise
    finally:
        if isinstance(get_masks, SilhouetteMasks):
            get_masks.close()
    summary = {
        **settings,
        "episodes": source.num_episodes,
        "frames": source.num_frames,
        "resumed_episodes": resumed,
        "wall_s": time.perf_counter() - start,
        "mean_masked_fraction": float(np.mean(masked_fraction)) if masked_fraction else 0.0,
        "notes": list(getattr(get_masks, "notes", [])),
    }
    (work / METADATA).write_text(json.dumps(summary, indent=2))
    (work / "summary.json").write_text(json.dumps(summary, indent=2))
    swap_into_place(work, output_dir)
    done.remove()
    return summary


class _EpisodeCache:
    """Finished episodes of an unfinished job: per episode, the filled frames and grown masks per camera."""

    def __init__(self, folder: Path, settings: dict, resume: bool):
        self.folder = folder
        stamp = folder / "settings.json"
        if resume and stamp.is_file():
            previous = json.loads(stamp.read_text())
            if previous != settings:
                changed = sorted(k for k in settings if previous.get(k) != settings[k])
                raise ValueError(f"--resume: the interrupted job in {folder} used other settings: {changed}")
        elif folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True, exist_ok=True)
        stamp.write_text(json.dumps(settings, indent=2))

    def _path(self, episode: int) -> Path:
        return self.folder / f"episode_{episode:06d}.npz"

    def load(self, episode: int) -> tuple[dict, dict, dict] | None:
        path = self._path(episode)
        if not path.is_file():
            return None
        with np.load(path) as z:
            parts = [
                {k.removeprefix(prefix): z[k] for k in z.files if k.startswith(prefix)}
                for prefix in ("filled/", "mask/", "made/")
            ]
        return tuple(parts)

    def save(self, episode: int, filled: dict, grown: dict, made: dict) -> None:
        """Per camera key the filled frames and grown masks; per camera the masks as the masker made them."""

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:  # np.savez would append .npz to a name without it
                np.savez_compressed(
                    f,
                    **{f"filled/{k}": v for k, v in filled.items()},
                    **{f"mask/{k}": v for k, v in grown.items()},
                    **{f"made/{k}": v for k, v in made.items()},
                )

        write_file(self._path(episode), write)  # an episode is either complete in the cache or absent

    def remove(self, only_if_empty: bool = False) -> None:
        """Delete the cache (``only_if_empty``: only when no episode finished, so nothing is lost)."""
        if not only_if_empty or not any(self.folder.glob("episode_*.npz")):
            shutil.rmtree(self.folder, ignore_errors=True)


_LEROBOT_DEFAULT_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def _write_preview(folder: Path, key: str, frames: np.ndarray, masks: np.ndarray, filled: np.ndarray) -> None:
    """Rows of before | mask | after for 4 frames spread over the episode."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for t in np.linspace(0, len(frames) - 1, 4).round().astype(int):
        mask_rgb = np.repeat((masks[t] * 255).astype(np.uint8)[..., None], 3, axis=-1)
        rows.append(np.concatenate([frames[t], mask_rgb, filled[t]], axis=1))
    Image.fromarray(np.concatenate(rows, axis=0)).save(folder / f"episode_000000_{key.split('.')[-1]}.png")
