"""``ag2manip-convert``: videos (or EPIC-KITCHENS-100 frames and annotations) to a LeRobotDataset.

ag2manip-convert --source=videos --input=my_videos --task="open the drawer" --output_dir=data/human
ag2manip-convert --source=epic --input=EPIC-KITCHENS --annotations=EPIC_100_train.csv --output_dir=data/epic
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from lerobot_ag2manip.datasets.convert import epic_clips, video_folder_clips, write_dataset
from lerobot_ag2manip.scripts import console_script, parse_flags


@dataclass
class ConvertConfig:
    """Flags of ``ag2manip-convert``.

    Attributes:
        source: ``videos`` (a folder of video files or frame folders) or ``epic`` (EPIC-KITCHENS-100 layout).
        input: the folder of videos, or the EPIC root holding ``<participant>/rgb_frames/<video_id>/``.
        annotations: EPIC action annotation CSV (participant_id, video_id, start_frame, stop_frame,
            narration).
        task: task string of every episode (videos; EPIC uses each segment's narration).
        source_fps: frame rate of frame folders and EPIC frames (videos carry their own timestamps).
        fps, image_height, image_width: the output's rate and size (clips are resampled, cropped, resized).
        camera: the output camera key is ``observation.images.<camera>``.
        on_error: ``fail`` on the first unreadable file, or ``skip`` it (listed in summary.json).
        repo_id: stored in the dataset metadata.
        output_dir: must not exist or be empty.
    """

    source: str = "videos"
    input: Path = Path("videos")
    annotations: Path | None = None
    task: str = "manipulation"
    source_fps: float = 50.0
    fps: int = 10
    image_height: int = 128
    image_width: int = 128
    camera: str = "front"
    on_error: str = "fail"
    repo_id: str = "local/converted"
    output_dir: Path = Path("outputs/converted")

    def __post_init__(self):
        if self.source_fps <= 0:
            raise ValueError(f"source_fps={self.source_fps}: expected positive frames per second")


def run(cfg: ConvertConfig) -> dict:
    if cfg.source == "videos":
        clips = video_folder_clips(cfg.input, cfg.task, frames_fps=cfg.source_fps)
    elif cfg.source == "epic":
        if cfg.annotations is None:
            raise ValueError("source=epic needs --annotations=<EPIC action annotation CSV>")
        clips = epic_clips(cfg.input, cfg.annotations, fps=cfg.source_fps)
    else:
        raise ValueError(f"source={cfg.source!r}: expected 'videos' or 'epic'")
    summary = write_dataset(
        clips,
        cfg.output_dir,
        cfg.repo_id,
        fps=cfg.fps,
        image_height=cfg.image_height,
        image_width=cfg.image_width,
        camera=cfg.camera,
        on_error=cfg.on_error,
    )
    print(json.dumps({k: v for k, v in summary.items() if k != "episode_records"}, indent=2))
    return summary


@console_script("ag2manip-convert")
def main() -> None:
    run(parse_flags(ConvertConfig))


if __name__ == "__main__":
    main()
