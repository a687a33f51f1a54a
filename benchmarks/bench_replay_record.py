"""Benchmark of ``ag2manip-replay-record`` against franky-sim on loopback: a dataset of FR3 joint targets
played on the arm while a ``video_file`` camera stands in for a real one, recorded as a new LeRobotDataset.

Measured: episodes kept of those played, the tracking of the recorded states (measured joints against the
action sent one tick earlier: median, p95, max) and of the commanded joints (libfranka's ``q_d``), ticks
clamped, the pre-flight check's time, what the source asks of the arm (its fastest joint's speed and
acceleration per frame), and the wall time against the episodes' own duration (frames / fps; the rest is
each episode's ``move_to`` its start and the video encoding).

    MUJOCO_GL=egl python benchmarks/bench_replay_record.py \\
        --dataset_root=outputs/cosine/learn_PushDrawer/dataset --output benchmarks/results_replay_record.json

Without ``--dataset_root`` it replays ``--episodes`` PushDrawer expert episodes recorded first.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from lerobot_ag2manip.cameras.video_file import VideoFileCameraConfig
from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.datasets.replay_record import preflight, read_source, replay_and_record
from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config
from lerobot_ag2manip.robots.franka_fr3.sim_server import FrankySimServer
from lerobot_ag2manip.sim.scene import fr3_arm_limits


def _camera_video(path: Path, size: int) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (size, size))
    for i in range(60):
        writer.write(np.full((size, size, 3), (i * 4) % 256, np.uint8))
    writer.release()
    return path


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset_root", type=Path, default=None)
    parser.add_argument("--episodes", type=int, default=5, help="expert episodes when no --dataset_root")
    parser.add_argument("--image_size", type=int, default=128, help="the stand-in camera's width = height")
    parser.add_argument("--ip", default="127.0.2.3")
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_replay_record.json"))
    args = parser.parse_args()
    logging.getLogger("lerobot_ag2manip.robots.franka_fr3").setLevel(logging.ERROR)  # clamps are counted
    work = Path(tempfile.mkdtemp())
    try:
        root = args.dataset_root
        if root is None:
            root = work / "experts"
            record("PushDrawer", args.episodes, root, cameras="front", image_height=48, image_width=48,
                   progress=False, environment_state=False)  # fmt: skip
        source = read_source(root)
        start = time.perf_counter()
        preflight(source, *fr3_arm_limits(), FrankaFR3Config.max_joint_speed)
        preflight_s = time.perf_counter() - start
        video = _camera_video(work / "camera.mp4", args.image_size)
        camera = VideoFileCameraConfig(path=video, fps=30, width=args.image_size, height=args.image_size)
        with FrankySimServer(args.ip) as ip:
            robot = FrankaFR3(FrankaFR3Config(ip=ip, cameras={"front": camera}))
            start = time.perf_counter()
            summary = replay_and_record(robot, source, work / "recorded", progress=True)
            wall_s = time.perf_counter() - start
    finally:
        shutil.rmtree(work)
    frames = sum(e["frames"] for e in summary["episodes"])
    episode_stats = [e["tracking_error_rad"] for e in summary["episodes"]]
    commanded_stats = [e["commanded_error_rad"] for e in summary["episodes"]]
    # What the source asks of the arm: its fastest joint's speed and acceleration per frame.
    fps = source.fps
    speed = np.concatenate([np.abs(np.diff(a[:, :7], axis=0)).max(1) for a in source.actions]) * fps
    accel = np.concatenate([np.abs(np.diff(a[:, :7], 2, axis=0)).max(1) for a in source.actions]) * fps**2
    results = {
        "dataset_root": str(root if args.dataset_root else "PushDrawer experts"),
        "source_speed_rad_s": {"median": float(np.median(speed)), "p95": float(np.percentile(speed, 95))},
        "source_acceleration_rad_s2": {
            "median": float(np.median(accel)),
            "p95": float(np.percentile(accel, 95)),
            "max": float(accel.max()),
        },
        "episodes_played": len(source.episodes),
        "episodes_kept": summary["episodes_kept"],
        "frames": frames,
        "fps": source.fps,
        "camera": f"video_file {args.image_size}x{args.image_size}",
        "tracking_error_rad": {
            "median_of_episode_medians": float(np.median([s["median"] for s in episode_stats])),
            "p95_of_episode_p95s": float(np.percentile([s["p95"] for s in episode_stats], 95)),
            "max": float(max(s["max"] for s in episode_stats)),
        },
        "commanded_error_rad": {
            "median_of_episode_medians": float(np.median([s["median"] for s in commanded_stats])),
            "p95_of_episode_p95s": float(np.percentile([s["p95"] for s in commanded_stats], 95)),
            "max": float(max(s["max"] for s in commanded_stats)),
        },
        "ticks_clamped": int(sum(e["ticks_clamped"] for e in summary["episodes"])),
        "preflight_s": preflight_s,
        "wall_s": wall_s,
        "episodes_duration_s": frames / source.fps,
        "wall_over_duration": wall_s / (frames / source.fps),
        "fault": summary["fault"],
    }
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
