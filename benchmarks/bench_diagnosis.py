"""What tracing an episode for its failure cause costs (``--env.diagnosis_dir``): env steps/s of the scripted
expert's episodes with the tracer on and off, side by side in one run (interleaved repeats, medians), on
each task at the policy's camera and size (``left``, 96 px), and the time to write one episode's record.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_diagnosis.py --output benchmarks/results_diagnosis.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted.fr3 import ScriptedExpert
from lerobot_ag2manip.sim.tasks import task_names


def episode_rate(env: Ag2ManipEnv, seed: int) -> tuple[float, int]:
    """Env steps/s of one expert episode (the expert's IK is timed outside the steps)."""
    expert = ScriptedExpert(env)
    env.reset(seed=seed)
    expert.reset(seed)
    spent, steps = 0.0, 0
    for _ in range(env.task_spec.episode_steps):
        action = expert.act()
        start = time.perf_counter()
        _, _, terminated, _, _ = env.step(action)
        spent += time.perf_counter() - start
        steps += 1
        if terminated:
            break
    return steps / spent, steps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default=",".join(task_names()))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_diagnosis.json"))
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks.split(","):
            envs = {
                traced: Ag2ManipEnv(
                    task,
                    cameras="left",
                    image_height=args.size,
                    image_width=args.size,
                    diagnosis_dir=Path(tmp) / task if traced else None,
                )
                for traced in (False, True)
            }
            rates: dict[bool, list[float]] = {False: [], True: []}
            for repeat in range(args.repeats):
                for traced, env in envs.items():
                    rate, steps = episode_rate(env, seed=repeat)
                    rates[traced].append(rate)
            record = envs[True]
            start = time.perf_counter()
            record.reset(seed=10_000)  # writes the last traced episode
            write_s = time.perf_counter() - start
            for env in envs.values():
                env.close()
            off, on = statistics.median(rates[False]), statistics.median(rates[True])
            rows.append(
                {
                    "task": task,
                    "steps_per_episode": steps,
                    "env_steps_per_s_off": round(off, 1),
                    "env_steps_per_s_traced": round(on, 1),
                    "traced_vs_off": round(on / off, 3),
                    "reset_with_record_write_s": round(write_s, 4),
                }
            )
            print(rows[-1], flush=True)
    args.output.write_text(json.dumps({"size": args.size, "repeats": args.repeats, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
