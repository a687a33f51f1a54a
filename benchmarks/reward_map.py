"""Where a free object's picture scores: the visual reward's progress over the object's position on the table.

The task's free object is put at every point of a grid over the table (its start height and orientation
kept), rendered agent-free from the reward camera and scored by each encoder's progress toward the task's
rendered goal image (0 at the start, 1 at the goal; what Eq. 4 transforms). Each point is also marked in or
out of bounds (``ProxyEnv.objects_in_bounds``: the proxy's workspace box and the camera's view), the frames
the proxy's ``--out_of_bounds=worst`` scores at the floor. Per encoder, ``order_rho`` is the Spearman
correlation of progress with closeness to the goal over the in-bounds points: how well the reward alone ranks
where the object is (1: every step toward the goal scores higher); ``drop_one_step`` is how much lower the
points one grid step from the goal score (the peak's sharpness). Writes the grids as JSON and heat maps.

    MUJOCO_GL=egl .venv/bin/python benchmarks/reward_map.py --task_file=examples/tasks/push_block.yaml \
      --output=benchmarks/results_reward_map_push_block.json --figure=docs/reward_map_push_block.png
    MUJOCO_GL=egl .venv/bin/python benchmarks/reward_map.py --task=MoveBasket \\
      --encoders=ours=default,random=random --output=benchmarks/results_reward_map_move_basket.json \\
      --figure=docs/reward_map_move_basket.png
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
from scipy.stats import spearmanr

from lerobot_ag2manip.encoder.modeling_encoder import load_encoder, parse_encoders
from lerobot_ag2manip.encoder.objectives import progress_fraction
from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.reward import embed
from lerobot_ag2manip.sim.tasks import register_task_file


def grid_images(env: ProxyEnv, xs: np.ndarray, ys: np.ndarray, seed: int) -> dict:
    """The reward images of the start, the goal and the object's centre at each grid point, and the
    in-bounds flags of those points."""
    m = env.model
    env.reset(seed=seed)
    goal = env.goal_image(seed)
    d = env.data  # goal_image leaves the episode's data as it was, in a copy
    joint = m.joint(env.task_spec.object_joint)
    if m.jnt_type[joint.id] != mujoco.mjtJoint.mjJNT_FREE:
        raise SystemExit(f"task {env.task}: its object joint {joint.name!r} is not a free joint")
    address = joint.qposadr[0]
    start = d.qpos[address : address + 3].copy()
    start_image = env.reward_image()
    images, bounds = [], []
    for x in xs:
        for y in ys:
            d.qpos[address : address + 3] = [x, y, start[2]]
            mujoco.mj_forward(m, d)
            images.append(env.reward_image())
            bounds.append(env.objects_in_bounds())
    shape = (len(xs), len(ys))
    return {
        "start": start[:2].tolist(),
        "images": np.stack(images),
        "ends": np.stack([start_image, goal]),
        "in_bounds": np.array(bounds).reshape(shape),
    }


def progress_map(encoder, grid: dict, shape: tuple[int, int]) -> np.ndarray:
    """(len(xs), len(ys)) progress of each grid point's image toward the goal image."""
    z_start, z_goal = embed(encoder, grid["ends"])
    z = embed(encoder, grid["images"])
    kind = encoder.config.similarity
    return progress_fraction(z, z_start.expand_as(z), z_goal.expand_as(z), kind).numpy().reshape(shape)


def summarize(progress: np.ndarray, inside: np.ndarray, xs, ys, start, goal) -> dict:
    nearest = lambda p: (np.abs(xs - p[0]).argmin(), np.abs(ys - p[1]).argmin())  # noqa: E731
    distance = np.hypot(xs[:, None] - goal[0], ys[None, :] - goal[1])
    step = min(np.diff(xs).min(), np.diff(ys).min())
    ring = inside & (distance > 0.5 * step) & (distance < 1.5 * step)
    return {
        "max_in_bounds": float(progress[inside].max()),
        "median_out_of_bounds": float(np.median(progress[~inside])) if (~inside).any() else None,
        "share_out_of_bounds": float((~inside).mean()),
        "at_goal": float(progress[nearest(goal)]),
        "at_start": float(progress[nearest(start)]),
        "order_rho": float(spearmanr(progress[inside], -distance[inside]).statistic),
        # what a shove of one grid step off the goal costs (the mean over the ring of points at that
        # distance): a flat peak leaves an object pushed about inside its zone unpunished
        "drop_one_step": float(progress[nearest(goal)] - progress[ring].mean()),
    }


def draw(result: dict, path: Path, title: str) -> None:
    """One heat map per encoder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys = np.array(result["x"]), np.array(result["y"])
    outside = ~np.array(result["in_bounds"])
    names = list(result["encoders"])
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 5), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        extent = [ys[0], ys[-1], xs[-1], xs[0]]
        image = ax.imshow(np.array(result["encoders"][name]["progress"]), extent=extent, cmap="viridis")
        ax.contourf(ys, xs, outside, levels=[0.5, 1.5], colors="none", hatches=["//"])
        ax.plot(*result["start"][::-1], "w^", markersize=9, label="start")
        ax.plot(*result["goal"][::-1], "r*", markersize=12, label="goal")
        ax.set_xlabel("y (m)")
        ax.set_ylabel("x (m), away from the robot")
        ax.legend(loc="lower right", fontsize=8)
        rho = result["encoders"][name]["summary"]["order_rho"]
        ax.set_title(
            f"{title}, encoder {name} (order rho {rho:.2f})\n"
            "hatched: out of bounds (scored -1 by --out_of_bounds=worst)",
            fontsize=9,
        )
        fig.colorbar(image, ax=ax, label="progress toward the goal image")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    task_arg = parser.add_mutually_exclusive_group(required=True)
    task_arg.add_argument("--task", help="a built-in task whose object is a free body")
    task_arg.add_argument("--task_file", type=Path, help="a task file of one's own (a free object)")
    parser.add_argument("--encoders", default="ours=default", help="name=PATH[,...] (default, random)")
    parser.add_argument("--camera", default=None, help="default: the task's reward camera")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--x", default="0.1,1.3,25", help="start,stop,count of the grid in x (m)")
    parser.add_argument("--y", default="-0.7,0.7,29", help="start,stop,count of the grid in y (m)")
    parser.add_argument("--output", type=Path, required=True)
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoders = {name: load_encoder(path) for name, path in parse_encoders(args.encoders).items()}
    task = args.task or register_task_file(args.task_file).name
    grid = {
        axis: np.linspace(*map(float, spec.split(",")[:2]), int(spec.split(",")[2]))
        for axis, spec in (("x", args.x), ("y", args.y))
    }
    shape = (len(grid["x"]), len(grid["y"]))
    renders = {}  # image size -> the grid's reward images at that size (each encoder sees its own input size)
    for size in sorted({encoder.config.image_size for encoder in encoders.values()}):
        env = ProxyEnv(task, args.camera, size)
        try:
            renders[size] = grid_images(env, grid["x"], grid["y"], args.seed)
            solved, camera = env.solved_state, env.camera
        finally:
            env.close()
    first = next(iter(renders.values()))
    inside = first["in_bounds"]
    result = {
        "task": task,
        "camera": camera,
        "seed": args.seed,
        "x": grid["x"].round(4).tolist(),
        "y": grid["y"].round(4).tolist(),
        "start": first["start"],
        "goal": solved[:2].tolist(),
        "in_bounds": inside.tolist(),
        "encoders": {},
    }
    for name, encoder in encoders.items():
        progress = progress_map(encoder, renders[encoder.config.image_size], shape)
        summary = summarize(progress, inside, grid["x"], grid["y"], first["start"], solved[:2])
        result["encoders"][name] = {
            "image_size": encoder.config.image_size,
            "progress": progress.round(4).tolist(),
            "summary": summary,
        }
    result["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform()}
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(result, indent=1)))
    print(json.dumps({name: e["summary"] for name, e in result["encoders"].items()}))
    if args.figure is not None:
        draw(result, args.figure, f"{task}, camera {camera}, seed {args.seed}")


if __name__ == "__main__":
    main()
