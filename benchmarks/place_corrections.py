"""Where the FR3 sets a released body down, with and without ``RetargetSettings.place_corrections``: per
task and number of corrections, the retargeted success, the failures, how many episodes were planned
again, where each body ended relative to its zone's centre (where the predicate first held, or where a
failed episode left it) and, for the failures, how far from where the proxy left it.

The proxy trajectories are scripted ones or a retarget stage's saved rollouts (``grasp_tilt.trajectories``),
planned the way ``retarget`` plans a dataset (``grasp_tilt.plan_episodes``).

    MUJOCO_GL=egl .venv/bin/python benchmarks/place_corrections.py --tasks=examples/tasks/push_block.yaml \\
        --trajectories=outputs/push_block/dataset/proxy_trajectories --corrections=0,2 \\
        --output=benchmarks/results_place_corrections.json --figure=docs/place_corrections.png
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import Counter
from pathlib import Path

import numpy as np
from grasp_tilt import add_episode_arguments, plan_episodes, task_names, trajectories
from PIL import Image, ImageDraw

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.retarget.planner import RetargetSettings
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.tasks import get_task


def zone_of(task: str, seeds: list[int]) -> tuple[dict[int, np.ndarray], float]:
    """Each seed's zone centre (xy, m) after reset, and the zone's radius (m)."""
    success = get_task(task).success
    if success.get("type") != "rests_in_zone":
        raise SystemExit(f"task {task}: expected a rests_in_zone task, its success is {success.get('type')}")
    env = Ag2ManipEnv(task, obs_type="agent_pos")
    try:
        site = env.model.site(success["site"]).id
        centres = {}
        for seed in seeds:
            env.reset(seed=seed)
            centres[seed] = env.data.site_xpos[site, :2].copy()
        return centres, float(success["radius"])
    finally:
        env.close()


def top_view(task: str, cells: dict[str, list[dict]], radius: float, size: int = 320) -> np.ndarray:
    """Where each episode's body ended relative to its zone's centre, one panel per cell: the zone as a
    circle, successes green, failures red."""
    scale = size / (4 * radius)  # px per m: the panel spans two radii either side
    panels = []
    for label, rows in cells.items():
        image = Image.new("RGB", (size, size), (30, 30, 30))
        draw = ImageDraw.Draw(image)
        c = size / 2
        draw.ellipse(
            [c - radius * scale, c - radius * scale, c + radius * scale, c + radius * scale],
            outline=(0, 160, 0),
        )
        for row in rows:
            if "from_centre_xy_m" not in row:
                continue
            x, y = row["from_centre_xy_m"]
            px, py = c + x * scale, c - y * scale
            colour = (80, 220, 80) if row["success"] else (230, 70, 70)
            draw.ellipse([px - 3, py - 3, px + 3, py + 3], fill=colour)
        done = sum(r["success"] for r in rows)
        draw.text((6, 6), f"{task}, {label}: {done}/{len(rows)}", fill=(255, 255, 255))
        panels.append(np.asarray(image))
    return np.concatenate(panels, axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_episode_arguments(parser, default_tasks="MoveBasket")
    parser.add_argument("--corrections", default=f"0,{RetargetSettings().place_corrections}")
    parser.add_argument(
        "--output", type=Path, default=Path(__file__).with_name("results_place_corrections.json")
    )
    parser.add_argument("--figure", type=Path, help="per task and cell, where the bodies ended (PNG)")
    args = parser.parse_args()
    tasks = task_names(args)
    counts = [int(c) for c in args.corrections.split(",")]
    result = {
        "machine": platform.processor() or platform.machine(),
        "corrections": counts,
        "trajectories": str(args.trajectories) if args.trajectories else "scripted",
        "tasks": {},
    }
    picture = []
    for name in tasks:
        episodes = trajectories(name, args.seeds, args.trajectories)
        centres, radius = zone_of(name, [t.seed for t in episodes])
        cells, summary = {}, {}
        for count in counts:
            t0 = time.perf_counter()
            rows, plans = plan_episodes(
                name, episodes, RetargetSettings(place_corrections=count), f"{count=}"
            )
            wall = time.perf_counter() - t0
            for row, plan in zip(rows, plans, strict=True):
                if plan is None:
                    continue
                final = np.array(row["final_position_m"])
                row["from_centre_xy_m"] = [round(float(v), 4) for v in final[:2] - centres[row["seed"]]]
                if not row["success"]:
                    row["miss_m"] = round(float(np.linalg.norm((plan.object_target - final)[:2])), 4)
            label = f"corrections={count}"
            cells[label] = rows
            planned = [r for r in rows if "from_centre_xy_m" in r]
            misses = [r["miss_m"] for r in planned if "miss_m" in r]
            summary[label] = {
                "episodes": len(rows),
                "retargeted_success": round(100 * float(np.mean([r["success"] for r in rows])), 1),
                "failures": dict(Counter(r["reason"] for r in rows if not r["success"])),
                "corrected": sum(any(r["place_offset_m"]) for r in planned),
                "failure_miss_median_m": round(float(np.median(misses)), 4) if misses else None,
                "from_centre_median_m": round(
                    float(np.median([np.linalg.norm(r["from_centre_xy_m"]) for r in planned])), 4
                ),
                "wall_s_per_episode": round(wall / len(rows), 2),
            }
            print(f"{name} {label}: {summary[label]}")
        result["tasks"][name] = {"radius_m": radius, "summary": summary, "episodes": cells}
        picture.append(top_view(name, cells, radius))
    write_file(args.output, lambda p: p.write_text(json.dumps(result, indent=2)))
    if args.figure:
        grid = np.concatenate(picture, axis=0)
        write_file(args.figure, lambda p: Image.fromarray(grid).save(p, format="png"))


if __name__ == "__main__":
    main()
