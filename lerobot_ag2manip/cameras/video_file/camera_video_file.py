from __future__ import annotations

import threading
import time
from typing import Any

import cv2
import numpy as np
from lerobot.cameras import Camera

from lerobot_ag2manip.cameras.video_file.configuration_video_file import VideoFileCameraConfig


class VideoFileCamera(Camera):
    """Serves the frame of a video file that is due at the time of the call, looping at its end."""

    def __init__(self, config: VideoFileCameraConfig):
        super().__init__(config)
        self.config = config
        self._capture: cv2.VideoCapture | None = None
        self._index = -1  # index of the frame in self._frame
        self._frame: np.ndarray | None = None
        self._start = 0.0
        self._lock = threading.Lock()

    def __str__(self) -> str:
        return f"VideoFileCamera({self.config.path})"

    @property
    def is_connected(self) -> bool:
        return self._capture is not None

    @staticmethod
    def find_cameras() -> list[dict[str, Any]]:
        return []

    def connect(self, warmup: bool = True) -> None:
        capture = cv2.VideoCapture(str(self.config.path))
        if not capture.isOpened():
            raise ConnectionError(f"{self}: OpenCV cannot open the file")
        self._capture, self._index, self._start = capture, -1, time.monotonic()
        self.read()  # fails now, not mid-run, if the file has no decodable frame

    def read(self) -> np.ndarray:
        if self._capture is None:
            raise ConnectionError(f"{self} is not connected")
        due = int((time.monotonic() - self._start) * self.config.fps)
        with self._lock:
            while self._index < due or self._frame is None:
                ok, bgr = self._capture.read()
                if not ok:
                    if self._index < 0:
                        raise RuntimeError(f"{self}: the file has no decodable frame")
                    # End of file: loop. Frame indices keep counting so the clock stays monotonic.
                    self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    continue
                self._index += 1
                if self._index >= due:
                    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                    size = (self.config.width, self.config.height)
                    self._frame = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
            return self._frame.copy()

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        return self.read()

    def read_latest(self, max_age_ms: int = 500) -> np.ndarray:
        return self.read()

    def disconnect(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None
