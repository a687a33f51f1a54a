"""Benchmark of ag2manip-convert: wall time to convert 100 generated videos (3 s each at 30 fps, 320x240,
mp4v) into a 10 fps, 128 px LeRobotDataset, next to the bare decode of the same files with OpenCV.

    python benchmarks/bench_convert.py --output benchmarks/results_convert.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from lerobot_ag2manip.datasets.convert import video_folder_clips, write_dataset


def make_videos(folder: Path, n: int, frames: int = 90, size=(320, 240)) -> None:
    rng = np.random.default_rng(0)
    for v in range(n):
        writer = cv2.VideoWriter(str(folder / f"clip_{v:03d}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
        base = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
        for i in range(frames):
            writer.write(np.roll(base, 3 * i, axis=1))
        writer.release()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--videos", type=int, default=100)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_convert.json"))
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp())
    try:
        (work / "videos").mkdir()
        make_videos(work / "videos", args.videos)
        start = time.perf_counter()
        for path in sorted((work / "videos").iterdir()):
            capture = cv2.VideoCapture(str(path))
            while capture.read()[0]:
                pass
            capture.release()
        bare = time.perf_counter() - start
        start = time.perf_counter()
        summary = write_dataset(
            video_folder_clips(work / "videos", "task"),
            work / "out",
            "local/bench",
            fps=10,
            image_height=128,
            image_width=128,
            progress=False,
        )
        wall = time.perf_counter() - start
    finally:
        shutil.rmtree(work)
    result = {
        "videos": args.videos,
        "source": "90 frames 320x240 mp4v each",
        "output": "10 fps, 128x128, AV1",
        "episodes": summary["episodes"],
        "frames_written": sum(r["frames"] for r in summary["episode_records"]),
        "wall_s": wall,
        "s_per_episode": wall / args.videos,
        "bare_opencv_decode_s": bare,
        "ratio_vs_bare_decode": wall / bare,
    }
    args.output.write_text(json.dumps(result, indent=2))
    print(result)


if __name__ == "__main__":
    main()
