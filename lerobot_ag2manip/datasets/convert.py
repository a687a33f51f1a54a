"""Videos to LeRobotDatasets: a folder of videos (or of frame folders), or the EPIC-KITCHENS-100 layout.

Every clip is resampled to one fps by its frame timestamps (variable frame rates included), centre-cropped to
the output aspect and resized, and written as ``observation.images.<camera>``, one episode per video or per
annotated segment. Masks given with a video (``<name>.masks.npz`` holding a (T, H, W) ``masks`` array) go
through the same resampling and are stored as ``agent_masks/`` sidecars that ``ag2manip-mask
--masker=provided`` reads. A file that cannot be read raises ``ClipReadError`` naming the file and frame, or
is skipped and listed in the summary (``on_error="skip"``).
"""

from __future__ import annotations

import csv
import json
import logging
import shutil
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from lerobot_ag2manip.datasets.recorder import MASKS_DIR, save_agent_masks
from lerobot_ag2manip.errors import Ag2ManipError
from lerobot_ag2manip.fileio import finalize, partial_dir, save_episode, swap_into_place
from lerobot_ag2manip.images import fit

VIDEO_SUFFIXES = (".mp4", ".avi", ".webm", ".mov", ".mkv")
FRAME_SUFFIXES = (".jpg", ".jpeg", ".png")
logger = logging.getLogger(__name__)


class ClipReadError(Ag2ManipError):
    """A video or frame file that cannot be decoded; the message names the file and frame."""


@dataclass
class SourceClip:
    """One episode to write: frames at their source timestamps, and where they came from."""

    name: str
    task: str
    frames: list[np.ndarray]  # RGB uint8, source size
    times_s: np.ndarray  # (T,) source timestamp of each frame
    masks: np.ndarray | None = None  # (T, H, W) bool, source size


def read_video(path: Path) -> tuple[list[np.ndarray], np.ndarray]:
    """All frames (RGB) of a video file and their timestamps in seconds."""
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ClipReadError(f"{path}: cannot be opened as a video")
    expected = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    fps = capture.get(cv2.CAP_PROP_FPS) or 30.0
    frames, times = [], []
    while True:
        ok, bgr = capture.read()
        if not ok:
            break
        msec = capture.get(cv2.CAP_PROP_POS_MSEC)
        times.append(msec / 1000.0 if msec > 0 or not times else len(times) / fps)
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    capture.release()
    if not frames:
        raise ClipReadError(f"{path}: frame 0 could not be decoded (empty or corrupt file)")
    if expected > 0 and len(frames) < expected:
        raise ClipReadError(
            f"{path}: frame {len(frames)} of {expected} could not be decoded (truncated file?)"
        )
    return frames, _monotonic(np.asarray(times), fps)


def read_frame_files(files: list[Path], fps: float) -> tuple[list[np.ndarray], np.ndarray]:
    frames = []
    for i, file in enumerate(files):
        bgr = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ClipReadError(f"{file}: frame {i} could not be decoded")
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    if not frames:
        raise ClipReadError("no frame files given")
    return frames, np.arange(len(frames)) / fps


def _monotonic(times: np.ndarray, fps: float) -> np.ndarray:
    # Containers without usable timestamps give zeros or repeats: fall back to the nominal rate there.
    if len(times) > 1 and np.any(np.diff(times) <= 0):
        return np.arange(len(times)) / fps
    return times - times[0]


def resample_indices(times_s: np.ndarray, fps: float) -> np.ndarray:
    """Indices of the source frames nearest to a uniform ``fps`` grid over the clip."""
    grid = np.arange(0.0, times_s[-1] + 1e-9, 1.0 / fps)
    idx = np.searchsorted(times_s, grid)
    idx = np.clip(idx, 1, len(times_s) - 1) if len(times_s) > 1 else np.zeros_like(idx)
    if len(times_s) > 1:
        left_closer = (grid - times_s[idx - 1]) <= (times_s[idx] - grid)
        idx = np.where(left_closer, idx - 1, idx)
    return idx


# -- sources -----------------------------------------------------------------------------------------------


def video_folder_clips(
    folder: Path, task: str, frames_fps: float = 30.0
) -> Iterator[SourceClip | ClipReadError]:
    """One clip per video file, or per sub-folder of frame images, sorted by name (the folder is checked
    now, the clips are read as they are taken)."""
    if not folder.is_dir():
        raise FileNotFoundError(f"input folder {folder} does not exist")
    entries = sorted(p for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES or p.is_dir())
    if not entries:
        raise FileNotFoundError(
            f"input folder {folder} has no videos ({', '.join(VIDEO_SUFFIXES)}) or frame folders"
        )
    return _read_clips(entries, task, frames_fps)


def _read_clips(entries: list[Path], task: str, frames_fps: float) -> Iterator[SourceClip | ClipReadError]:
    for entry in entries:
        try:
            if entry.is_dir():
                files = sorted(p for p in entry.iterdir() if p.suffix.lower() in FRAME_SUFFIXES)
                frames, times = read_frame_files(files, frames_fps)
            else:
                frames, times = read_video(entry)
            masks = _masks_beside(entry, len(frames), frames[0].shape[:2])
            yield SourceClip(entry.stem, task, frames, times, masks)
        except ClipReadError as err:
            yield err


def _masks_beside(entry: Path, n_frames: int, size: tuple[int, int]) -> np.ndarray | None:
    path = entry.with_name(entry.stem + ".masks.npz")
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            masks = z["masks"].astype(bool)
    except Exception as err:  # a truncated zip, a missing array, a pickle: all one unreadable file
        raise ClipReadError(
            f"{path}: not a readable masks file (expected an npz with a 'masks' array: {err})"
        ) from err
    if masks.shape != (n_frames, *size):
        raise ClipReadError(
            f"{path}: masks have shape {masks.shape}, but the video has {n_frames} frames of {size}"
        )
    return masks


def epic_clips(root: Path, annotations: Path, fps: float = 50.0) -> Iterator[SourceClip | ClipReadError]:
    """EPIC-KITCHENS-100: ``<root>/<participant>/rgb_frames/<video_id>/frame_%010d.jpg`` (1-based) and an
    annotation CSV with ``participant_id, video_id, start_frame, stop_frame, narration``; one clip per row
    (the annotations are checked now, the frames read as the clips are taken)."""
    if not annotations.is_file():
        raise FileNotFoundError(f"annotation file {annotations} does not exist")
    with open(annotations, newline="") as f:
        rows = list(csv.DictReader(f))
    needed = {"participant_id", "video_id", "start_frame", "stop_frame", "narration"}
    if not rows or not needed <= set(rows[0]):
        raise ValueError(f"{annotations}: expected columns {sorted(needed)}")
    return _read_epic_segments(root, rows, fps)


def _read_epic_segments(root: Path, rows: list[dict], fps: float) -> Iterator[SourceClip | ClipReadError]:
    for row in rows:
        video_dir = root / row["participant_id"] / "rgb_frames" / row["video_id"]
        start, stop = int(row["start_frame"]), int(row["stop_frame"])
        files = [video_dir / f"frame_{i:010d}.jpg" for i in range(start, stop + 1)]
        missing = next((f for f in files if not f.is_file()), None)
        name = f"{row['video_id']}_{start}_{stop}"
        if missing is not None:
            yield ClipReadError(f"{missing}: frame {files.index(missing)} of segment {name} does not exist")
            continue
        try:
            frames, times = read_frame_files(files, fps)
            yield SourceClip(name, row["narration"], frames, times)
        except ClipReadError as err:
            yield err


# -- writing -----------------------------------------------------------------------------------------------


def write_dataset(
    clips: Iterable[SourceClip | ClipReadError],
    output_dir: str | Path,
    repo_id: str,
    fps: int = 10,
    image_height: int = 128,
    image_width: int = 128,
    camera: str = "front",
    on_error: str = "fail",
    progress: bool = True,
) -> dict:
    """Write clips as a LeRobotDataset (temporary directory, moved into place when finalized)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if on_error not in ("fail", "skip"):
        raise ValueError(f"on_error={on_error!r}: expected 'fail' or 'skip'")
    if fps <= 0 or image_height <= 0 or image_width <= 0:
        raise ValueError(
            f"fps={fps}, image_height={image_height}, image_width={image_width}: expected positive integers"
        )
    output_dir = Path(output_dir)
    if output_dir.exists() and any(output_dir.iterdir()):
        raise FileExistsError(f"output_dir {output_dir} exists and is not empty: choose another")
    output_dir.parent.mkdir(parents=True, exist_ok=True)
    work = partial_dir(output_dir)
    if work.exists():
        shutil.rmtree(work)
    key = f"observation.images.{camera}"
    features = {
        key: {
            "dtype": "video",
            "shape": (image_height, image_width, 3),
            "names": ["height", "width", "channels"],
        }
    }
    dataset = LeRobotDataset.create(repo_id, fps=fps, features=features, root=work)
    written, skipped, start = [], [], time.perf_counter()
    try:
        for clip in tqdm(clips, desc="convert", unit="clip", disable=not progress):
            if isinstance(clip, ClipReadError):
                if on_error == "fail":
                    raise clip
                logger.warning("skipped: %s", clip)
                skipped.append(str(clip))
                continue
            idx = resample_indices(clip.times_s, fps)
            for i in idx:
                dataset.add_frame({key: fit(clip.frames[i], image_height, image_width), "task": clip.task})
            save_episode(dataset)
            if clip.masks is not None:
                masks = np.stack(
                    [
                        fit(clip.masks[i].astype(np.uint8), image_height, image_width, cv2.INTER_NEAREST) > 0
                        for i in idx
                    ]
                )
                (work / MASKS_DIR).mkdir(exist_ok=True)
                save_agent_masks(work / MASKS_DIR / f"episode_{len(written):06d}.npz", {camera: masks})
            written.append(
                {"episode": len(written), "source": clip.name, "task": clip.task, "frames": len(idx)}
            )
        if not written:
            raise ClipReadError("no clip could be read: nothing to write")
        finalize(dataset)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    summary = {
        "repo_id": repo_id,
        "fps": fps,
        "camera": key,
        "image_height": image_height,
        "image_width": image_width,
        "episodes": len(written),
        "skipped": skipped,
        "wall_s": time.perf_counter() - start,
        "episode_records": written,
    }
    (work / "summary.json").write_text(json.dumps(summary, indent=2))
    swap_into_place(work, output_dir)
    return summary
