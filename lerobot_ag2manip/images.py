"""Images and frames in and out, shared by every stage: the goal image a user gives, centre-crop fitting,
frame resizing, and MP4 writing."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from PIL import Image

from lerobot_ag2manip import fileio

log = logging.getLogger(__name__)


def read_goal_image(
    path: str | Path, expected_shape: tuple[int, int, int], resize: bool = False, crop: bool = False
) -> np.ndarray:
    """A goal image file as (H, W, 3) uint8. It must be RGB; one of another size is refused, or with
    ``resize`` resized when its aspect ratio matches (a crop from another camera would not), or with
    ``crop`` centre-cropped to the expected aspect ratio and resized (for a user's own photo)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"goal image {path} does not exist")
    try:
        image = Image.open(path)
        image.load()
    except (OSError, SyntaxError) as err:  # PIL's UnidentifiedImageError is an OSError
        raise ValueError(f"goal image {path} cannot be read as an image ({err})") from None
    if image.mode != "RGB":
        raise ValueError(
            f"goal image {path} has mode {image.mode} ({len(image.getbands())} channels): expected RGB"
        )
    height, width = expected_shape[:2]
    if image.size == (width, height):
        return np.array(image)
    same_aspect = abs(image.width / image.height - width / height) <= 0.05 * width / height
    if crop or (resize and same_aspect):
        how = "resized" if same_aspect else "centre-cropped and resized"
        log.warning(
            "goal image %s is %dx%d px: %s to %dx%d", path, image.width, image.height, how, width, height
        )
        return fit(np.array(image), height, width)
    allowed = " (or the same aspect ratio)" if resize else ""
    raise ValueError(
        f"goal image {path} is {image.width}x{image.height} px: expected the camera's "
        f"{width}x{height}{allowed}; render or crop it at that size"
    )


def fit(image: np.ndarray, height: int, width: int, interpolation=cv2.INTER_AREA) -> np.ndarray:
    """Centre-crop to the output aspect ratio, then resize (any input size works)."""
    h, w = image.shape[:2]
    scale = min(h / height, w / width)
    crop_h, crop_w = round(height * scale), round(width * scale)
    top, left = (h - crop_h) // 2, (w - crop_w) // 2
    return cv2.resize(
        image[top : top + crop_h, left : left + crop_w], (width, height), interpolation=interpolation
    )


def resize_frames(frames: torch.Tensor | np.ndarray, size: int | None) -> np.ndarray:
    """(T, 3, H, W) or (T, H, W, 3) uint8 -> (T, size, size, 3) uint8 (None: the frames' own size)."""
    x = torch.as_tensor(frames)
    if x.shape[-1] == 3 and x.shape[1] != 3:
        x = x.permute(0, 3, 1, 2)
    if size is not None and x.shape[-2:] != (size, size):
        x = F.interpolate(x.float(), size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        x = x.round().clamp(0, 255).byte()
    return x.permute(0, 2, 3, 1).contiguous().numpy()


def write_video(frames: list[np.ndarray], path: Path, fps: int) -> Path:
    """H.264 MP4 through PyAV (LeRobot's video backend), written to a temporary name first."""
    import av

    fileio.quiet_dataset_writes()  # libx264 prints its statistics per file otherwise

    def encode(tmp: Path) -> None:
        with av.open(str(tmp), "w", format="mp4") as container:
            stream = container.add_stream("libx264", rate=fps)
            stream.height, stream.width = frames[0].shape[:2]
            stream.pix_fmt = "yuv420p"
            for frame in frames:
                container.mux(
                    stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24"))
                )
            container.mux(stream.encode())

    fileio.write_file(path, encode)
    return path
