from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lerobot.cameras import CameraConfig


@CameraConfig.register_subclass("video_file")
@dataclass
class VideoFileCameraConfig(CameraConfig):
    """A video file played as a live camera: dry runs of a robot setup with recorded footage.

    LeRobot's OpenCV camera can open a file, but it cannot be given a size or rate for one (OpenCV refuses
    to set them on files, while robot configs must state them) and it reads the file as fast as it decodes,
    then stops at its end. This one serves the frame due at the elapsed time, resized, looping.

    Attributes:
        path: the video file (any format OpenCV reads).
        fps: playback rate (frames per second of the file's frames).
        width, height: size of the frames it returns (RGB, uint8, HWC).
    """

    path: Path | None = None

    def __post_init__(self):
        if self.path is None or not Path(self.path).is_file():
            raise ValueError(f"video_file camera path={self.path!r}: expected an existing video file")
        for name in ("fps", "width", "height"):
            value = getattr(self, name)
            if value is None or value <= 0:
                raise ValueError(f"video_file camera {name}={value!r}: expected a positive number")
