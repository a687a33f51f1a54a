"""How a free object is held once ``RetargetSettings.tilt_cost`` weighs the grasp approach's tilt from
straight down: per task and cost, the grasp every episode holds, its tilt, and whether the FR3 execution
check passes.

Episodes are planned the way ``retarget`` plans a dataset (the preferred hold is the most common one among
the successful episodes so far). The proxy trajectories are scripted ones (``proxy/scripted.py``), or the
learned proxy's rollouts that a retarget stage saved (``--trajectories=<dataset>/proxy_trajectories``).

    MUJOCO_GL=egl .venv/bin/python benchmarks/grasp_tilt.py --tasks=PickBag,MoveBasket --seeds=10 \
        --tilt_costs=0,40 --output=benchmarks/results_grasp_tilt.json --figure=docs/grasp_tilt.png
    MUJOCO_GL=egl .venv/bin/python benchmarks/grasp_tilt.py --tasks=examples/tasks/push_block.yaml \
        --trajectories=outputs/push_block/retarget/proxy_trajectories --tilt_costs=0,40 --output=...
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw
from tqdm import tqdm

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.scripted import scripted_trajectory
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory
from lerobot_ag2manip.retarget.execute import ExecutionCheck, plan_and_check
from lerobot_ag2manip.retarget.pictures import fr3_episode
from lerobot_ag2manip.retarget.planner import Retargeter, RetargetSettings
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.tasks import register_task_file


def add_episode_arguments(parser: argparse.ArgumentParser, default_tasks: str) -> None:
    """``--tasks``, ``--seeds`` and ``--trajectories``: which episodes a retargeting benchmark plans."""
    parser.add_argument("--tasks", default=default_tasks, help="built-in names or task files (a,b)")
    parser.add_argument("--seeds", type=int, default=10, help="episodes per task")
    parser.add_argument("--trajectories", type=Path, help="saved proxy trajectories (one task only)")


def task_names(args: argparse.Namespace) -> list[str]:
    """The task names of ``--tasks`` (task files registered), one only with ``--trajectories``."""
    tasks = args.tasks.split(",")
    if args.trajectories is not None and len(tasks) != 1:
        raise SystemExit(f"--trajectories={args.trajectories}: expected one task, got --tasks={args.tasks}")
    return [register_task_file(t).name if t.endswith((".yaml", ".yml")) else t for t in tasks]


def trajectories(task: str, seeds: int, directory: Path | None) -> list[ProxyTrajectory]:
    """The successful proxy trajectories of a saved directory, or ``seeds`` scripted ones."""
    if directory is not None:
        loaded = [ProxyTrajectory.load(p) for p in sorted(directory.glob("*.npz"))]
        return [t for t in loaded if t.success][:seeds]
    proxy = ProxyEnv(task, render_reward=False)
    try:
        return [t for t in (scripted_trajectory(proxy, seed) for seed in range(seeds)) if t.success]
    finally:
        proxy.close()


def plan_episodes(
    task: str, episodes: list[ProxyTrajectory], settings: RetargetSettings, label: str
) -> tuple[list[dict], list]:
    """Per episode its row, and the plans (None where no grasp was reachable)."""
    env = Ag2ManipEnv(task, obs_type="agent_pos", action_bounds="clip")
    try:
        retargeter = Retargeter(env, settings)
        checker, rows, plans = ExecutionCheck(env), [], []
        for trajectory in tqdm(episodes, desc=f"{task} {label}", leave=False):
            env.reset(seed=trajectory.seed)
            started = time.perf_counter()
            try:
                plan, report = plan_and_check(retargeter, checker, trajectory)
            except ValueError:
                rows.append({"seed": trajectory.seed, "success": False, "reason": "unreachable"})
                plans.append(None)
                continue
            wall = time.perf_counter() - started
            final = report.object_path[-1]
            chosen = next(c for c in plan.candidates if c.hold == plan.hold)
            retargeter.history.add(plan.hold, plan.slipped, report.success, report.reason)
            plans.append(plan)
            rows.append(
                {
                    "seed": trajectory.seed,
                    "proxy_grasp": plan.proxy_grasp,
                    "grasp": plan.grasp,
                    "flipped": plan.flipped,
                    "turn_deg": plan.turn_deg,
                    "tilt_rad": round(chosen.tilt_rad, 3),
                    "clearance_mm": None
                    if chosen.clearance_m is None
                    else round(1000 * chosen.clearance_m, 1),
                    "withdraw": round(chosen.withdraw, 3),
                    "ik_error_mm": round(1000 * chosen.max_position_error, 1),
                    "success": report.success,
                    "reason": report.reason,
                    "place_offset_m": [round(float(v), 4) for v in plan.place_offset],
                    "slipped": len(plan.slipped),
                    "final_position_m": [round(float(v), 4) for v in final],
                    "plan_and_check_s": round(wall, 3),
                }
            )
        return rows, plans
    finally:
        env.close()


def grasp_tile(trajectory: ProxyTrajectory, plan, label: str, size: int = 192) -> np.ndarray:
    """The FR3 from the right camera at the end of its grasp's close segment, labelled."""
    frames, _ = fr3_episode(trajectory, plan, "right", size, 20, plan.held_body)
    image = Image.fromarray(frames[min(plan.segment("close")[1], len(frames) - 1)])
    ImageDraw.Draw(image).text((4, 4), label, fill=(255, 255, 255))
    return np.asarray(image)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_episode_arguments(parser, default_tasks="PickBag,MoveBasket")
    parser.add_argument("--tilt_costs", default=f"0,{RetargetSettings().tilt_cost:g}")
    parser.add_argument(
        "--place_corrections",
        type=int,
        default=RetargetSettings().place_corrections,
        help="0: as results_grasp_tilt*.json were measured, before place corrections",
    )
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_grasp_tilt.json"))
    parser.add_argument("--figure", type=Path, help="per task, the first episode's grasp at each cost (PNG)")
    args = parser.parse_args()
    tasks = task_names(args)
    costs = [float(c) for c in args.tilt_costs.split(",")]
    base = RetargetSettings(place_corrections=args.place_corrections)
    result = {
        "machine": platform.processor() or platform.machine(),
        "tilt_costs": costs,
        "place_corrections": args.place_corrections,
        "tasks": {},
    }
    picture = []
    for name in tasks:
        episodes = trajectories(name, args.seeds, args.trajectories)
        planned = {
            f"{c:g}": plan_episodes(name, episodes, replace(base, tilt_cost=c), f"tilt_cost={c:g}")
            for c in costs
        }
        per_cost = {cost: rows for cost, (rows, _) in planned.items()}
        # the first episode planned at every cost
        first = next(i for i in range(len(episodes)) if all(plans[i] for _, plans in planned.values()))
        tiles = []
        for cost, (_, plans) in planned.items():
            label = f"{name}, tilt cost {cost}: grasp {plans[first].grasp}"
            tiles.append(grasp_tile(episodes[first], plans[first], label))
        picture.append(tiles)
        baseline = per_cost[f"{costs[0]:g}"]
        summary = {}
        for cost, rows in per_cost.items():
            planned = [r for r in rows if "grasp" in r]
            tilts = [r["tilt_rad"] for r in planned]
            summary[cost] = {
                "episodes": len(rows),
                "retargeted_success": round(100 * float(np.mean([r["success"] for r in rows])), 1),
                "holds": dict(Counter(f"{r['grasp']}{'f' if r['flipped'] else ''}" for r in planned)),
                "mean_tilt_rad": round(float(np.mean(tilts)), 3) if tilts else None,
                "hold_changed": sum(
                    a.get("grasp") != b.get("grasp") or a.get("flipped") != b.get("flipped")
                    for a, b in zip(rows, baseline, strict=True)
                ),
                "failures": dict(Counter(r["reason"] for r in rows if not r["success"])),
            }
            print(f"{name} tilt_cost={cost}: {summary[cost]}")
        result["tasks"][name] = {"summary": summary, "episodes": per_cost}
    write_file(args.output, lambda p: p.write_text(json.dumps(result, indent=2)))
    if args.figure:
        grid = np.concatenate([np.concatenate(row, axis=1) for row in picture], axis=0)
        write_file(args.figure, lambda p: Image.fromarray(grid).save(p, format="png"))


if __name__ == "__main__":
    main()
