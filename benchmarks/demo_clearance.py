"""How close the demonstrations bring the FR3's TCP to the table, beside what the trained policy's colliding
evaluation episodes pressed on: is a collision with the table the policy's imprecision near a low
demonstration, or a departure from every demonstration?

For each ``ag2manip-learn`` run (``label=run_dir``): per episode of its retargeted dataset, the lowest TCP
height above the table top over the recorded states (forward kinematics in the task's scene) and the step of
it; and from the run's evaluation, the colliding episodes by the body pressed on (``collided_with``, as the
diagnosis records it since 2026-12-24; runs evaluated before say ``unknown``) and the step each first
pressed on something, read from the episode records.

    MUJOCO_GL=egl .venv/bin/python benchmarks/demo_clearance.py \\
      --runs=open_box-s0=outputs/novel/open_box/seed0 --output=benchmarks/results_demo_clearance.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from collections import Counter
from pathlib import Path

import mujoco
import numpy as np
from compare_novel import named_paths
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from weights_by_phase import tcp_positions

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.learn.commands import EPISODES_DIR
from lerobot_ag2manip.sim.diagnosis import RECORD_PREFIX, first_collision
from lerobot_ag2manip.sim.scene import compile_scene
from lerobot_ag2manip.sim.tasks import get_task, register_task_file

TABLE_TOP = "ws_table_top"  # the workspace's table (sim/assets/workspace.xml)


def measure(label: str, run_dir: Path) -> dict:
    summary = json.loads((run_dir / "summary.json").read_text())
    if summary.get("task_file"):
        register_task_file(summary["task_file"])
    model = compile_scene(get_task(summary["task"]).scene)
    data, top = mujoco.MjData(model), model.geom(TABLE_TOP).id
    mujoco.mj_kinematics(model, data)
    table_top = float(data.geom_xpos[top][2] + model.geom_size[top][2])
    dataset = LeRobotDataset(f"local/{label}", root=run_dir / "dataset")
    table = dataset.hf_dataset.with_format("numpy")
    states, episodes = np.stack(table["observation.state"]), np.asarray(table["episode_index"])
    heights = tcp_positions(model, states)[:, 2] - table_top
    lowest, at_step = [], []
    for episode in np.unique(episodes):
        h = heights[episodes == episode]
        lowest.append(float(h.min()))
        at_step.append(int(h.argmin()))
    pressed, press_steps = Counter(), []
    for path in sorted((run_dir / "eval" / EPISODES_DIR).glob(f"{RECORD_PREFIX}*.json")):
        record = json.loads(path.read_text())
        if record["cause"] == "collided":
            pressed[record.get("collided_with") or "unknown"] += 1
            press_steps.append(first_collision(record["trace"]))
    return {
        "label": label,
        "run": str(run_dir),
        "task": summary["task"],
        "policy_success": summary["success"]["policy"],
        "demonstrations": len(lowest),
        "demo_tcp_min_height_cm": {
            "median": round(100 * float(np.median(lowest)), 2),
            "min": round(100 * float(np.min(lowest)), 2),
        },
        "demo_lowest_at_step_median": int(np.median(at_step)),
        "collided_episodes": sum(pressed.values()),
        "collided_with": dict(sorted(pressed.items())),
        "first_press_step": {
            "median": int(np.median(press_steps)) if press_steps else None,
            "all": press_steps,
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", required=True, help="label=run_dir, comma-separated")
    parser.add_argument(
        "--output", type=Path, default=Path(__file__).with_name("results_demo_clearance.json")
    )
    args = parser.parse_args()
    runs = named_paths(args.runs, Path.is_dir, "a run folder", "--runs")
    rows = [measure(label, run) for label, run in runs.items()]
    results = {"runs": rows, "machine": {"cpus": os.cpu_count(), "platform": platform.platform()}}
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))
    for r in rows:
        print(
            f"{r['label']}: policy {100 * r['policy_success']:.0f} %, demos' TCP lowest "
            f"{r['demo_tcp_min_height_cm']['median']} cm above the table (median; min "
            f"{r['demo_tcp_min_height_cm']['min']}, step {r['demo_lowest_at_step_median']}); collided "
            f"{r['collided_episodes']} ({r['collided_with']}), first press at step "
            f"{r['first_press_step']['median']} (median)"
        )


if __name__ == "__main__":
    main()
