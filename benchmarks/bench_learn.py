"""``ag2manip-learn`` per task at its defaults: wall time per stage, goal image -> retargeted dataset and ->
evaluated policy, and the proxy / retargeted / policy success side by side.

Each task is one ``ag2manip-learn`` process run as a user runs it (the shipped encoder, the rendered goal
image, defaults for everything), one after another on an otherwise idle machine; a task whose output
directory already has a finished summary is read, not rerun (``--rerun`` repeats it). "Orchestration" is the
command's wall time minus the sum of its stages: what one command costs over the six run by hand.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_learn.py --work_dir=outputs/bench_learn \
        [--tasks=PushDrawer,CloseCabinet,PickBag,MoveBasket] [--flags="--camera=front"]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

BIN = Path(sys.executable).parent
from lerobot_ag2manip.learn.config import STAGES  # noqa: E402

TASKS = "PushDrawer,CloseCabinet,PickBag,MoveBasket"


def run_task(task: str, out: Path, flags: list[str], log: Path) -> dict:
    """One ``ag2manip-learn`` process; ``task`` is a built-in name or a task file's path (``.yaml``)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    chosen = f"--task_file={task}" if task.endswith((".yaml", ".yml")) else f"--task={task}"
    start = time.perf_counter()
    with open(log, "w") as sink:
        proc = subprocess.run(
            [str(BIN / "ag2manip-learn"), chosen, f"--output_dir={out}", *flags],
            stdout=sink,
            stderr=subprocess.STDOUT,
            env=env,
        )
    wall = time.perf_counter() - start
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else {}
    return {"returncode": proc.returncode, "command_wall_s": round(wall, 1), "summary": summary}


def row(task: str, run: dict) -> dict:
    s = run["summary"]
    stages = s.get("stages", {})
    wall = {name: stages.get(name, {}).get("wall_s") for name in STAGES}
    done = [v for v in wall.values() if v is not None]
    to_dataset = sum(wall[n] or 0.0 for n in ("goal", "proxy", "retarget"))
    return {
        "task": task,
        "camera": s.get("camera"),
        "completed": s.get("completed", False),
        "failure": s.get("failure"),
        "wall_s": wall,
        "goal_to_dataset_s": round(to_dataset, 1),
        "goal_to_policy_s": round(sum(done), 1),
        "command_wall_s": run["command_wall_s"],
        "orchestration_s": round(run["command_wall_s"] - sum(done), 1),
        "proxy_success": s.get("success", {}).get("proxy"),
        "proxy_rollout_success": stages.get("retarget", {}).get("proxy_success_rate"),
        "retargeted_success": s.get("success", {}).get("retargeted"),
        "policy_success": s.get("success", {}).get("policy"),
        "policy_episodes": stages.get("eval", {}).get("n_episodes"),
        "proxy_steps": stages.get("proxy", {}).get("steps"),
        "dataset_episodes": stages.get("retarget", {}).get("episodes"),
        "dataset_frames": stages.get("retarget", {}).get("frames"),
        "retarget_attempts": stages.get("retarget", {}).get("attempts_total"),
        "retarget_stage_s": stages.get("retarget", {}).get("retarget_wall_s"),
        "train_steps": stages.get("train", {}).get("steps"),
    }


def plot(rows: list[dict], path: Path) -> None:
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.6))
    bottom = [0.0] * len(rows)
    names = [r["task"] for r in rows]
    for stage in STAGES:
        values = [(r["wall_s"][stage] or 0.0) / 60 for r in rows]
        left.bar(names, values, bottom=bottom, label=stage)
        bottom = [b + v for b, v in zip(bottom, values, strict=True)]
    left.set_ylabel("minutes on 2 CPU cores")
    left.set_title("ag2manip-learn: wall time per stage")
    left.legend(fontsize=8, ncol=3)
    width = 0.25
    for k, (key, label) in enumerate(
        (
            ("proxy_success", "proxy (eval)"),
            ("retargeted_success", "FR3 retargeted"),
            ("policy_success", "policy"),
        )
    ):
        values = [100 * (r[key] or 0.0) for r in rows]
        right.bar([i + (k - 1) * width for i in range(len(rows))], values, width, label=label)
    right.set_xticks(range(len(rows)), names)
    right.set_ylim(0, 105)
    right.set_ylabel("success (%)")
    right.set_title("success per stage")
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(rows: list[dict]) -> str:
    head = (
        "| task | camera | goal | proxy | retarget | mask | train | eval | goal -> dataset | goal -> policy "
        "| orchestration | proxy eval | FR3 retargeted | policy (lerobot-eval) |\n|" + "---|" * 14
    )

    def fmt(value, pc=False):
        if value is None:
            return "—"
        return f"{100 * value:.0f} %" if pc else f"{value:.0f}"

    lines = [head]
    for r in rows:
        w = r["wall_s"]
        lines.append(
            f"| {r['task']} | {r['camera']} | "
            + " | ".join(fmt(w[s]) for s in STAGES)
            + f" | {r['goal_to_dataset_s'] / 60:.1f} min | {r['goal_to_policy_s'] / 60:.1f} min | "
            f"{r['orchestration_s']:.0f} s | {fmt(r['proxy_success'], True)} | "
            f"{fmt(r['retargeted_success'], True)} | {fmt(r['policy_success'], True)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/bench_learn"))
    parser.add_argument("--tasks", default=TASKS)
    parser.add_argument("--flags", default="", help="more ag2manip-learn flags, space-separated")
    parser.add_argument("--rerun", action="store_true", help="run tasks that already have a summary again")
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_learn.json"))
    parser.add_argument("--figure", type=Path, default=Path(__file__).parent.parent / "docs" / "learn.png")
    args = parser.parse_args()
    args.work_dir.mkdir(parents=True, exist_ok=True)
    results = json.loads(args.output.read_text()) if args.output.is_file() else {"runs": {}}
    for task in args.tasks.split(","):
        out = args.work_dir / task
        if args.rerun and out.exists():
            shutil.rmtree(out)
        if task in results["runs"] and (out / "summary.json").is_file() and not args.rerun:
            print(f"[skip] {task}", flush=True)
            continue
        print(f"[run ] {task}", flush=True)
        run = run_task(task, out, args.flags.split(), args.work_dir / f"{task}.log")
        results["runs"][task] = row(task, run)
        results["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform()}
        results["flags"] = args.flags
        args.output.write_text(json.dumps(results, indent=2))
        r = results["runs"][task]
        print(
            f"       {task}: {r['goal_to_policy_s'] / 60:.1f} min, proxy {r['proxy_success']}, "
            f"FR3 {r['retargeted_success']}, policy {r['policy_success']} ({r['failure'] or 'completed'})",
            flush=True,
        )
    rows = [results["runs"][t] for t in TASKS.split(",") if t in results["runs"]]
    print(table(rows))
    plot(rows, args.figure)


if __name__ == "__main__":
    main()
