"""Benchmark of agent removal on human-hand recordings (the stand-in for human videos) and Franka ones.

Records scripted episodes with their agent-hidden renders (the ground truth), decodes the recorded videos,
then times masking + inpainting (dilating the recorded agent masks by 2 px, then filling them) with: temporal
propagation (static camera), temporal propagation with DIS optical-flow alignment, spatial `cv2.inpaint` per
frame (our wrapper), and the bare `cv2.inpaint` loop on the same frames, in the same run. Quality: PSNR /
SSIM inside the agent mask against the truth. Also: IoU of robot-silhouette masks (rendered from the joint
states alone) with the renderer's agent masks.

    MUJOCO_GL=egl python benchmarks/bench_inpaint.py --output benchmarks/results_inpaint.json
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

from lerobot_ag2manip.datasets.agent_agnostic import episode_frames
from lerobot_ag2manip.datasets.inpaint import (
    dilate_masks,
    inpaint_spatial,
    inpaint_temporal,
    load_inpainter,
    psnr_in_mask,
    ssim_in_mask,
)
from lerobot_ag2manip.datasets.recorder import load_agent_hidden, load_agent_masks, record


def decoded_clips(root: Path, repo_id: str, cameras: list[str]):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id, root=root)
    keys = [f"observation.images.{cam}" for cam in cameras]
    for ep in range(dataset.num_episodes):
        _, frames = episode_frames(dataset, ep, keys)
        masks, truth = load_agent_masks(root, ep), load_agent_hidden(root, ep)
        for cam, key in zip(cameras, keys, strict=True):
            yield frames[key], masks[cam], truth[cam]


def silhouette_iou(task: str, px: int, steps: int = 60) -> list[dict]:
    """Robot-silhouette masks (FR3 rendered from the joint states through the scene's calibrated cameras)
    against the renderer's agent masks, per camera; rate next to a bare segmentation render of the scene."""
    from lerobot_ag2manip.datasets.silhouette import CameraPose, RobotSilhouette, intersection_over_union
    from lerobot_ag2manip.sim.env import Ag2ManipEnv
    from lerobot_ag2manip.sim.scripted.fr3 import ScriptedExpert

    env = Ag2ManipEnv(task, cameras="front,left,right", image_height=px, image_width=px)
    expert = ScriptedExpert(env)
    env.reset(seed=0)
    expert.reset(0)
    states, truth = [], {cam: [] for cam in env.cameras}
    for _ in range(steps):
        states.append(env.agent_pos())
        for cam, mask in env.agent_masks().items():
            truth[cam].append(mask)
        env.step(expert.act())
    rows = []
    for cam in env.cameras:
        silhouette = RobotSilhouette(CameraPose.from_scene(env.task_spec.scene, cam), px, px)
        start = time.perf_counter()
        predicted = silhouette(np.stack(states))
        rate = steps / (time.perf_counter() - start)
        silhouette.close()
        start = time.perf_counter()
        for _ in range(steps):
            env.renderer.segmentation(env.data, cam)
        bare = steps / (time.perf_counter() - start)
        rows.append(
            {
                "task": task,
                "camera": cam,
                "px": px,
                "iou": intersection_over_union(predicted, np.stack(truth[cam])),
                "frames_s": rate,
                "bare_scene_segmentation_frames_s": bare,
            }
        )
    env.close()
    return rows


def bare_cv2_inpaint(frames, masks):
    return np.stack(
        [cv2.inpaint(f, m.astype(np.uint8), 3, cv2.INPAINT_TELEA) for f, m in zip(frames, masks, strict=True)]
    )


# Every method gets the raw recorded masks; ours dilate them first (that is the masking step).
METHODS = {
    "temporal (static camera)": lambda f, m, d: inpaint_temporal(f, dilate_masks(m, d))[0],
    "temporal (DIS flow)": lambda f, m, d: inpaint_temporal(f, dilate_masks(m, d), static_camera=False)[0],
    "spatial (cv2.inpaint, ours)": lambda f, m, d: inpaint_spatial(f, dilate_masks(m, d)),
    "bare cv2.inpaint loop": lambda f, m, d: bare_cv2_inpaint(f, dilate_masks(m, d)),
    "masked input (no fill)": lambda f, m, d: f,
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="PushDrawer,CloseCabinet,PickBag,MoveBasket")
    parser.add_argument("--embodiments", default="hand,fr3")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--sizes", default="128,224")
    parser.add_argument("--dilation", type=int, default=2)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_inpaint.json"))
    parser.add_argument("--learned_inpainter", help="also measure a learned one: module:factory (see docs)")
    parser.add_argument("--learned_checkpoint", help="its local checkpoint")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    if args.learned_inpainter:
        fill = load_inpainter(args.learned_inpainter, args.learned_checkpoint, args.device)
        METHODS[f"learned ({args.learned_inpainter})"] = lambda f, m, d: fill(f, dilate_masks(m, d))
    cameras = ["front", "left"]
    rows = []
    work = Path(tempfile.mkdtemp())
    try:
        for embodiment in args.embodiments.split(","):
            for px in map(int, args.sizes.split(",")):
                rows += measure(embodiment, px, args, cameras, work)
    finally:
        shutil.rmtree(work)
    silhouettes = [row for task in args.tasks.split(",") for row in silhouette_iou(task, 128)]
    args.output.write_text(json.dumps({"inpainting": rows, "robot_silhouette": silhouettes}, indent=2))
    for row in rows + silhouettes:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()})


def measure(embodiment: str, px: int, args, cameras: list[str], work: Path) -> list[dict]:
    totals = {name: {"frames": 0, "seconds": 0.0, "psnr": [], "ssim": []} for name in METHODS}
    for task in args.tasks.split(","):
        root = work / f"{task}_{embodiment}_{px}"
        summary = record(
            task,
            args.episodes,
            root,
            cameras=",".join(cameras),
            image_height=px,
            image_width=px,
            agent_hidden=True,
            progress=False,
            embodiment=embodiment,
        )
        for frames, masks, truth in decoded_clips(root, summary["repo_id"], cameras):
            for name, method in METHODS.items():
                start = time.perf_counter()
                filled = method(frames, masks, args.dilation)
                totals[name]["seconds"] += time.perf_counter() - start
                totals[name]["frames"] += len(frames)
                totals[name]["psnr"].append(psnr_in_mask(filled, truth, masks))
                totals[name]["ssim"].append(ssim_in_mask(filled, truth, masks))
    bare = totals["bare cv2.inpaint loop"]
    bare_rate = bare["frames"] / bare["seconds"]
    return [
        {
            "embodiment": embodiment,
            "px": px,
            "method": name,
            "clips": len(t["psnr"]),
            "frames_s": t["frames"] / t["seconds"] if t["seconds"] else float("inf"),
            "ratio_vs_bare_cv2": (t["frames"] / t["seconds"]) / bare_rate if t["seconds"] else float("inf"),
            "psnr_db_median": float(np.median(t["psnr"])),
            "ssim_median": float(np.median(t["ssim"])),
        }
        for name, t in totals.items()
    ]


if __name__ == "__main__":
    main()
