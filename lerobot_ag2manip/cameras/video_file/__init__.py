"""A camera that plays a video file in a loop at its configured rate (``type: video_file``)."""

from lerobot_ag2manip.cameras.video_file.camera_video_file import VideoFileCamera
from lerobot_ag2manip.cameras.video_file.configuration_video_file import VideoFileCameraConfig

__all__ = ["VideoFileCamera", "VideoFileCameraConfig"]
