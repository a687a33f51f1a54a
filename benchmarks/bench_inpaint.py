"""Benchmark of agent removal (groundwork of the agent-agnostic data issue) on Franka recordings.

Records expert episodes with their agent-hidden renders (the ground truth), decodes the recorded videos,
dilates the recorded agent masks by 2 px and fills them with: temporal propagation (static camera), temporal
propagation with DIS optical-flow alignment, spatial `cv2.inpaint` per frame (our wrapper), and the bare
`cv2.inpaint` loop, timed in the same run. Quality: PSNR / SSIM inside the agent mask against the truth.

    MUJOCO_GL=egl python benchmarks/bench_inpaint.py --output benchmarks/results_inpaint.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from lerobot_ag2manip.datasets.agent_agnostic import episode_frames  # noqa: E402
from lerobot_ag2manip.datasets.inpaint import (  # noqa: E402
    dilate_masks,
    inpaint_spatial,
    inpaint_temporal,
    psnr_in_mask,
    ssim_in_mask,
)
from lerobot_ag2manip.datasets.recorder import load_agent_hidden, load_agent_masks, record  # noqa: E402


def decoded_clips(root: Path, task: str, cameras: list[str]):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(f"local/ag2manip_{task}", root=root)
    keys = [f"observation.images.{cam}" for cam in cameras]
    for ep in range(dataset.num_episodes):
        _, frames = episode_frames(dataset, ep, keys)
        masks, truth = load_agent_masks(root, ep), load_agent_hidden(root, ep)
        for cam, key in zip(cameras, keys, strict=True):
            yield frames[key], masks[cam], truth[cam]


def bare_cv2_inpaint(frames, masks):
    return np.stack(
        [cv2.inpaint(f, m.astype(np.uint8), 3, cv2.INPAINT_TELEA) for f, m in zip(frames, masks, strict=True)]
    )


METHODS = {
    "temporal (static camera)": lambda f, m: inpaint_temporal(f, m)[0],
    "temporal (DIS flow)": lambda f, m: inpaint_temporal(f, m, static_camera=False)[0],
    "spatial (cv2.inpaint, ours)": inpaint_spatial,
    "bare cv2.inpaint loop": bare_cv2_inpaint,
    "masked input (no fill)": lambda f, m: f,
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="PushDrawer,PickBag")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--sizes", default="128,224")
    parser.add_argument("--dilation", type=int, default=2)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_inpaint.json"))
    args = parser.parse_args()
    cameras = ["front", "left"]
    rows = []
    work = Path(tempfile.mkdtemp())
    try:
        for px in map(int, args.sizes.split(",")):
            totals = {name: {"frames": 0, "seconds": 0.0, "psnr": [], "ssim": []} for name in METHODS}
            for task in args.tasks.split(","):
                root = work / f"{task}_{px}"
                record(
                    task,
                    args.episodes,
                    root,
                    cameras=",".join(cameras),
                    image_height=px,
                    image_width=px,
                    agent_hidden=True,
                    progress=False,
                )
                for frames, masks, truth in decoded_clips(root, task, cameras):
                    grown = dilate_masks(masks, args.dilation)
                    for name, method in METHODS.items():
                        start = time.perf_counter()
                        filled = method(frames, grown)
                        totals[name]["seconds"] += time.perf_counter() - start
                        totals[name]["frames"] += len(frames)
                        totals[name]["psnr"].append(psnr_in_mask(filled, truth, masks))
                        totals[name]["ssim"].append(ssim_in_mask(filled, truth, masks))
            bare = totals["bare cv2.inpaint loop"]
            for name, t in totals.items():
                rows.append(
                    {
                        "px": px,
                        "method": name,
                        "clips": len(t["psnr"]),
                        "frames_s": t["frames"] / t["seconds"] if t["seconds"] else float("inf"),
                        "ratio_vs_bare_cv2": (t["frames"] / t["seconds"]) / (bare["frames"] / bare["seconds"])
                        if t["seconds"]
                        else float("inf"),
                        "psnr_db_median": float(np.median(t["psnr"])),
                        "ssim_median": float(np.median(t["ssim"])),
                    }
                )
    finally:
        shutil.rmtree(work)
    args.output.write_text(json.dumps(rows, indent=2))
    for row in rows:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()})


if __name__ == "__main__":
    main()
