"""What decides which evaluation episodes fail: the arm's randomized start or the object's pose.

For each ``--cells`` entry (``label=glob`` of an evaluation's traced episodes, ``eval/episodes/*.json``,
over any number of training seeds), every reset seed's success rate is set against the start state that
seed gives (the task's own reset: the arm's 7 joints and the object's position and yaw): the correlation
per joint and the R^2 of a linear fit on the joints and on the object. With 50 seeds, a fit on 7 numbers
reaches R^2 ~ 0.14 by chance. For ``--datasets``, how much of the arm's joints at the grasp (the first
frame that closes the gripper) a linear fit explains from the start joints and from the object's start
position: what an action relative to the start has to undo. Writes JSON.

    MUJOCO_GL=egl .venv/bin/python benchmarks/start_sensitivity.py --task=PickBag \\
        --cells="default=outputs/levers_confirm/runs/PickBag/default/*/eval/episodes/*.json" \\
        --datasets=outputs/levers_confirm/learn_PickBag/dataset --output=benchmarks/results_start.json
"""

from __future__ import annotations

import argparse
import glob
import json
import math
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np
from demo_modes import dataset_frames

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.tasks import get_task

ARM_JOINTS = 7


def r_squared(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """R^2 of the least-squares fit y ~ x + 1, per column of y."""
    design = np.c_[x, np.ones(len(x))]
    weights, *_ = np.linalg.lstsq(design, y, rcond=None)
    return 1 - (y - design @ weights).var(0) / y.var(0)


def start_states(task: str, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(seeds x 7 arm joints, seeds x [x, y, yaw deg] of the task's object) after each reset."""
    env = Ag2ManipEnv(task, cameras="left", image_height=32, image_width=32)
    body = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, get_task(task).object_body)
    joints, objects = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        w, _, _, z = env.data.xquat[body]
        joints.append(obs["agent_pos"][:ARM_JOINTS])
        objects.append([*env.data.xpos[body][:2], math.degrees(2 * math.atan2(z, w))])
    env.close()
    return np.array(joints), np.array(objects)


def cell_sensitivity(task: str, pattern: str) -> tuple[dict, np.ndarray, np.ndarray]:
    """The cell's numbers, and per reset seed its success rate and start joints."""
    outcomes = defaultdict(list)
    for path in glob.glob(pattern):
        record = json.loads(Path(path).read_text())
        outcomes[record["seed"]].append(bool(record["success"]))
    if not outcomes:
        raise SystemExit(f"--cells: no episode records match {pattern}")
    seeds = sorted(outcomes)
    success = np.array([np.mean(outcomes[s]) for s in seeds])
    joints, objects = start_states(task, seeds)
    numbers = {
        "seeds": len(seeds),
        "runs_per_seed": max(len(v) for v in outcomes.values()),
        "success": round(float(success.mean()), 3),
        "corr_success_joint": [round(float(np.corrcoef(success, joints[:, j])[0, 1]), 2) for j in range(7)],
        "r2_success_on_joints": round(float(r_squared(joints, success[:, None])[0]), 2),
        "r2_success_on_object": round(float(r_squared(objects, success[:, None])[0]), 2),
    }
    return numbers, success, joints


def draw(cells: dict[str, tuple[np.ndarray, np.ndarray]], joint: int, task: str, path: Path) -> None:
    """Each reset seed's success rate against its start offset on ``joint`` (0-based), one panel per cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cells), figsize=(3.2 * len(cells), 2.8), sharey=True, squeeze=False)
    for ax, (label, (success, joints)) in zip(axes[0], cells.items(), strict=True):
        offset = joints[:, joint] - joints[:, joint].mean()
        ax.scatter(offset, 100 * success, s=14, alpha=0.7)
        ax.set_title(f"{label}: {100 * success.mean():.0f} %", fontsize=9)
        ax.set_xlabel(f"start offset of joint {joint + 1} (rad)", fontsize=8)
    axes[0][0].set_ylabel(f"{task} success per reset seed (%)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def grasp_dependence(dataset: Path) -> dict:
    frames = dataset_frames(dataset)
    start, grasp, obj = [], [], []
    for _, episode in frames.groupby("episode_index"):
        state = np.stack(episode["observation.state"].to_numpy())
        action = np.stack(episode["action"].to_numpy())
        closing = np.flatnonzero(action[:, ARM_JOINTS] < 0.5 * action[0, ARM_JOINTS])
        grasp.append(state[closing[0] if len(closing) else -1, :ARM_JOINTS])
        start.append(state[0, :ARM_JOINTS])
        obj.append(np.stack(episode["observation.environment_state"].to_numpy())[0, :2])
    start, grasp, obj = map(np.array, (start, grasp, obj))
    return {
        "episodes": len(start),
        "start_std": np.round(start.std(0).astype(float), 3).tolist(),
        "grasp_std": np.round(grasp.std(0).astype(float), 3).tolist(),
        "r2_grasp_on_start": np.round(r_squared(start, grasp), 2).tolist(),
        "r2_grasp_on_object_xy": np.round(r_squared(obj, grasp), 2).tolist(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--cells", action="append", default=[], help="label=glob of episode records")
    parser.add_argument("--datasets", default="", help="comma-separated retargeted datasets")
    parser.add_argument("--output", type=Path, required=True)
    parser.add_argument("--picture", type=Path, help="a PNG of success against one joint's start offset")
    parser.add_argument("--joint", type=int, default=2, help="the picture's joint (1-7)")
    args = parser.parse_args()
    out = {"task": args.task, "cells": {}, "datasets": {}}
    per_seed = {}
    for cell in args.cells:
        label, sep, pattern = cell.partition("=")
        if not sep:
            raise SystemExit(f"--cells={cell}: expected label=glob")
        out["cells"][label], *per_seed[label] = cell_sensitivity(args.task, pattern)
        print(label, out["cells"][label], flush=True)
    if args.picture:
        draw(per_seed, args.joint - 1, args.task, args.picture)
    for dataset in filter(None, args.datasets.split(",")):
        out["datasets"][dataset] = grasp_dependence(Path(dataset))
        print(dataset, out["datasets"][dataset], flush=True)
    previous = json.loads(args.output.read_text()) if args.output.is_file() else {}
    previous[args.task] = out
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(previous, indent=2)))


if __name__ == "__main__":
    main()
