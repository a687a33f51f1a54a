"""Where a free object's picture scores: the visual reward's progress over the object's position on the table.

The task's free object is put at every point of a grid over the table (its start height and orientation
kept), rendered agent-free from the reward camera and scored by the shipped encoder's progress toward the
task's rendered goal image (0 at the start, 1 at the goal; what Eq. 4 transforms). Each point is also marked
in or out of bounds (``ProxyEnv.objects_in_bounds``: the proxy's workspace box and the camera's view), the
frames the proxy's ``--out_of_bounds=worst`` scores at the floor. Writes the grid as JSON and a heat map.

    MUJOCO_GL=egl .venv/bin/python benchmarks/reward_map.py --task_file=examples/tasks/push_block.yaml \\
      --output=benchmarks/results_reward_map_push_block.json --figure=docs/reward_map_push_block.png
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import mujoco
import numpy as np
import torch

from lerobot_ag2manip.encoder.modeling_encoder import load_encoder
from lerobot_ag2manip.encoder.objectives import progress_fraction
from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.reward import embed
from lerobot_ag2manip.sim.tasks import register_task_file


def progress_map(env: ProxyEnv, encoder, xs: np.ndarray, ys: np.ndarray, seed: int) -> dict:
    """(len(xs), len(ys)) progress and in-bounds flags of the object's centre at each grid point."""
    m = env.model
    env.reset(seed=seed)
    goal = env.goal_image(seed)
    d = env.data  # goal_image leaves the episode's data as it was, in a copy
    joint = m.joint(env.task_spec.object_joint)
    if m.jnt_type[joint.id] != mujoco.mjtJoint.mjJNT_FREE:
        raise SystemExit(f"task {env.task}: its object joint {joint.name!r} is not a free joint")
    address = joint.qposadr[0]
    start = d.qpos[address : address + 3].copy()
    z_start, z_goal = embed(encoder, np.stack([env.reward_image(), goal]))
    images, bounds = [], []
    for x in xs:
        for y in ys:
            d.qpos[address : address + 3] = [x, y, start[2]]
            mujoco.mj_forward(m, d)
            images.append(env.reward_image())
            bounds.append(env.objects_in_bounds())
    z = embed(encoder, np.stack(images))
    kind = encoder.config.similarity
    progress = progress_fraction(z, z_start.expand_as(z), z_goal.expand_as(z), kind).numpy().ravel()
    shape = (len(xs), len(ys))
    return {
        "start": start[:2].tolist(),
        "progress": progress.reshape(shape).round(4).tolist(),
        "in_bounds": np.array(bounds).reshape(shape).tolist(),
    }


def draw(result: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys = np.array(result["x"]), np.array(result["y"])
    progress = np.array(result["progress"])
    fig, ax = plt.subplots(figsize=(6, 5))
    extent = [ys[0], ys[-1], xs[-1], xs[0]]
    image = ax.imshow(progress, extent=extent, cmap="viridis", aspect="equal")
    outside = ~np.array(result["in_bounds"])
    ax.contourf(ys, xs, outside, levels=[0.5, 1.5], colors="none", hatches=["//"])
    ax.plot(*result["start"][::-1], "w^", markersize=9, label="start")
    if result.get("goal") is not None:
        ax.plot(*result["goal"][::-1], "r*", markersize=12, label="goal")
    ax.set_xlabel("y (m)")
    ax.set_ylabel("x (m), away from the robot")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title + "\nhatched: out of bounds (scored -1 by --out_of_bounds=worst)", fontsize=9)
    fig.colorbar(image, ax=ax, label="progress toward the goal image")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task_file", type=Path, required=True, help="a task whose object is a free body")
    parser.add_argument("--camera", default="left")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--x", default="0.1,1.3,25", help="start,stop,count of the grid in x (m)")
    parser.add_argument("--y", default="-0.7,0.7,29", help="start,stop,count of the grid in y (m)")
    parser.add_argument("--output", type=Path, required=True)
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoder = load_encoder("default")
    task = register_task_file(args.task_file).name
    env = ProxyEnv(task, args.camera, encoder.config.image_size)
    grid = {
        axis: np.linspace(*map(float, spec.split(",")[:2]), int(spec.split(",")[2]))
        for axis, spec in (("x", args.x), ("y", args.y))
    }
    try:
        result = progress_map(env, encoder, grid["x"], grid["y"], args.seed)
        solved = env.solved_state
    finally:
        env.close()
    result = {
        "task": task,
        "camera": args.camera,
        "seed": args.seed,
        "x": grid["x"].round(4).tolist(),
        "y": grid["y"].round(4).tolist(),
        "goal": solved[:2].tolist(),
        **result,
    }
    progress, inside = np.array(result["progress"]), np.array(result["in_bounds"])
    result["summary"] = {
        "max_in_bounds": float(progress[inside].max()),
        "median_out_of_bounds": float(np.median(progress[~inside])) if (~inside).any() else None,
        "share_out_of_bounds": float((~inside).mean()),
        "at_goal": float(
            progress[np.abs(grid["x"] - solved[0]).argmin(), np.abs(grid["y"] - solved[1]).argmin()]
        ),
        "at_start": float(
            progress[
                np.abs(grid["x"] - result["start"][0]).argmin(),
                np.abs(grid["y"] - result["start"][1]).argmin(),
            ]
        ),
    }
    result["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform()}
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(result, indent=1)))
    print(json.dumps(result["summary"]))
    if args.figure is not None:
        draw(result, args.figure, f"{task}, camera {args.camera}, seed {args.seed}")


if __name__ == "__main__":
    main()
