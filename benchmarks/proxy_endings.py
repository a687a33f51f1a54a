"""Where a trained proxy leaves the objects: deterministic rollouts of ``ag2manip-learn`` proxy stages.

For each run directory (``<output_dir>/proxy``, a finished ``ag2manip-train-proxy`` output), ``--episodes``
deterministic episodes from the evaluation's seeds: whether the sphere reached the object, whether the task
succeeded at the end (as the evaluation counts it) and the first step its predicate held, how far the objects'
task-space state is from the solved state at the start and at the end (m for free bodies, rad or m for
joints), the step the proxy let go (with a release action), the fastest moving body's speed at the end, and
whether every moving body's centre is inside the reward camera's image at the end (the reward cannot judge
what it does not see).

    MUJOCO_GL=egl .venv/bin/python benchmarks/proxy_endings.py --task_file=examples/tasks/push_block.yaml \\
      --runs=outputs/novel/push_block/seed0/proxy,outputs/novel/push_block/seed1/proxy \\
      --output=benchmarks/results_proxy_endings.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.proxy.env import EXPLORATION, RELEASED
from lerobot_ag2manip.proxy.run import ProxyRun
from lerobot_ag2manip.proxy.train import EVAL_SEED_OFFSET
from lerobot_ag2manip.sim.tasks import register_task_file


def endings(run_dir: Path, episodes: int) -> list[dict]:
    run = ProxyRun(run_dir)
    env = run.make_env()
    rows = []
    try:
        for k in range(episodes):
            seed = EVAL_SEED_OFFSET + 1000 * run.seed + k  # the training run's evaluation seeds
            obs, _ = env.reset(seed=seed)
            truncated, first_success, released = False, None, None
            while not truncated:
                obs, _, _, truncated, info = env.step(run.act(obs))
                if info["is_success"] and first_success is None:
                    first_success = env.t
                if env.phase == RELEASED and released is None:
                    released = env.t
            gap = {
                when: float(np.linalg.norm(info[f"{when}_state"] - info["solved_state"]))
                for when in ("start", "object")
            }
            rows.append(
                {
                    "seed": seed,
                    "reached": env.phase != EXPLORATION,
                    "success": bool(info["is_success"]),  # at the end, as the evaluation counts it
                    "first_success_step": first_success,  # the predicate may have held earlier and stopped
                    "release_step": released,  # with a release action: the step the proxy let go
                    "distance_to_solved_start": round(gap["start"], 3),
                    "distance_to_solved_end": round(gap["object"], 3),
                    "in_view_at_end": env.objects_in_view(),
                    # the fastest moving body's linear speed at the end (m/s): a task judged at rest fails
                    # on an object still pushed about, wherever it is
                    "speed_at_end": round(
                        float(np.linalg.norm(env.data.cvel[env.moving_bodies, 3:], axis=1).max()), 3
                    ),
                }
            )
    finally:
        env.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--task_file", type=Path, default=None, help="for a task of examples/tasks or your own"
    )
    parser.add_argument("--runs", required=True, help="proxy run directories, comma-separated")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_proxy_endings.json"))
    args = parser.parse_args()
    if args.task_file is not None:
        register_task_file(args.task_file)
    results = json.loads(args.output.read_text()) if args.output.is_file() else {"runs": {}}
    for run_dir in args.runs.split(","):
        rows = endings(Path(run_dir), args.episodes)
        results["runs"][run_dir] = rows
        ends = [r["distance_to_solved_end"] for r in rows]
        start = np.median([r["distance_to_solved_start"] for r in rows])
        counts = {key: sum(r[key] for r in rows) for key in ("reached", "success", "in_view_at_end")}
        undone = sum(not r["success"] and r["first_success_step"] is not None for r in rows)
        moving = sum(r["speed_at_end"] > 0.05 for r in rows)
        released = sum(r["release_step"] is not None for r in rows)
        print(
            f"{run_dir}: reached {counts['reached']}/{len(rows)}, success {counts['success']} "
            f"(held earlier, then not: {undone}), distance to solved {start:.3f} at the start -> "
            f"{np.median(ends):.3f} at the end (median; {min(ends):.3f}-{max(ends):.3f}), "
            f"moving (> 5 cm/s) at the end {moving}, in view at the end {counts['in_view_at_end']}, "
            f"let go {released}",
            flush=True,
        )
    results["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform()}
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))


if __name__ == "__main__":
    main()
