"""``ag2manip-learn`` at its defaults on the novel tasks of ``examples/tasks`` (scenes the defaults were never
tuned on), several seeds each: proxy evaluation, rollouts, retargeted and policy success, where a run stopped
and why, the policy's failure causes, and the wall time per stage.

Each (task, seed) is one ``ag2manip-learn --task_file=<yaml> --seed=<seed>`` process, run as a user runs it;
a cell whose output already has a finished summary is read, not rerun, so the script resumes cell by cell.

    MUJOCO_GL=egl .venv/bin/python benchmarks/experiment_novel.py --work_dir=outputs/novel --seeds=0,1,2
    MUJOCO_GL=egl .venv/bin/python benchmarks/experiment_novel.py --pictures_only   # docs/novel_tasks.png
    MUJOCO_GL=egl .venv/bin/python benchmarks/experiment_novel.py --tables_only     # from the cells so far
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_learn import row, run_task  # noqa: E402

from lerobot_ag2manip.fileio import write_file  # noqa: E402
from lerobot_ag2manip.sim.diagnosis import describe_counts  # noqa: E402

ROOT = Path(__file__).parent.parent
TASKS = ROOT / "examples" / "tasks"


def scene_pictures(task_files: list[Path], path: Path, size: int = 160) -> None:
    """Per task: the default camera at the start of seed 0 (agent shown), beside its rendered goal image."""
    from lerobot_ag2manip.learn.config import LearnConfig
    from lerobot_ag2manip.sim.env import Ag2ManipEnv
    from lerobot_ag2manip.sim.tasks import register_task_file

    camera = LearnConfig().camera
    fig, axes = plt.subplots(2, len(task_files), figsize=(2.6 * len(task_files), 5.2), squeeze=False)
    for k, task_file in enumerate(task_files):
        spec = register_task_file(task_file)
        env = Ag2ManipEnv(spec.name, (camera,), size, size, obs_type="pixels_agent_pos")
        try:
            env.reset(seed=0)
            start = env.images()[camera]
            env.set_solved_state()
            goal = env.images(hide_agent=True)[camera]
        finally:
            env.close()
        for ax, image, label in ((axes[0, k], start, "start"), (axes[1, k], goal, "goal image")):
            ax.imshow(image)
            ax.set_title(f"{spec.name}: {label}", fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def stopped_at(summary: dict) -> str:
    """The stage a run stopped in (or ``completed``): an unfinished stage, or the gate after a finished one
    (its failure line starts with the stage's name)."""
    if summary.get("completed"):
        return "completed"
    stages = summary.get("stages", {})
    unfinished = [name for name, stage in stages.items() if stage.get("status") != "done"]
    if unfinished:
        return unfinished[0]
    if summary.get("failure") is None and summary.get("config", {}).get("stop_after"):
        return f"{summary['config']['stop_after']} (--stop_after)"
    return (summary.get("failure") or "unknown").split(":")[0] + " (gate)"


def cell(task: str, seed: int, run: dict) -> dict:
    summary = run["summary"]
    entry = row(task, run) | {"seed": seed, "stopped_at": stopped_at(summary)}
    entry["failure_causes"] = summary.get("failure_causes")
    entry["collided_with"] = (
        summary.get("stages", {}).get("eval", {}).get("failures", {}).get("collided_with")
    )
    entry["proxy_stopped_by"] = summary.get("stages", {}).get("proxy", {}).get("stopped_by")
    return entry


def read_cell(path: Path) -> dict:
    """A ``cell.json``, with where it stopped read again from the run's summary (the rule may be newer)."""
    entry = json.loads(path.read_text())
    summary = path.with_name("summary.json")
    if summary.is_file():
        entry["stopped_at"] = stopped_at(json.loads(summary.read_text()))
    return entry


def mean_std(values: list[float]) -> str:
    if not values:
        return "—"
    pc = [100 * v for v in values]
    return f"{statistics.mean(pc):.1f} ± {statistics.pstdev(pc):.1f}" if len(pc) > 1 else f"{pc[0]:.0f}"


def table(cells: list[dict]) -> str:
    head = (
        "| task | seed | proxy steps (stopped by) | proxy eval | proxy rollouts | FR3 episodes | policy "
        "(lerobot-eval) | stopped at | failed episodes by cause | goal -> policy |\n|" + "---|" * 10
    )
    lines = [head]
    for c in cells:
        pc = {k: "—" if c[k] is None else f"{100 * c[k]:.0f} %" for k in
              ("proxy_success", "proxy_rollout_success", "policy_success")}  # fmt: skip
        pressed = c.get("collided_with")
        causes = (
            ", ".join(
                f"{k} {n}" + (f" ({describe_counts(pressed)})" if k == "collided" and pressed else "")
                for k, n in sorted((c["failure_causes"] or {}).items())
                if n
            )
            or "—"
        )
        steps = "—" if c["proxy_steps"] is None else f"{c['proxy_steps']:,} ({c['proxy_stopped_by']})"
        episodes = (
            "—" if c["dataset_episodes"] is None else f"{c['dataset_episodes']} / {c['retarget_attempts']}"
        )
        lines.append(
            f"| {c['task']} | {c['seed']} | {steps} | {pc['proxy_success']} | "
            f"{pc['proxy_rollout_success']} | {episodes} | {pc['policy_success']} | {c['stopped_at']} | "
            f"{causes} | {c['goal_to_policy_s'] / 60:.1f} min |"
        )
    return "\n".join(lines)


def summary_table(cells: list[dict]) -> str:
    lines = [
        "| task | seeds | proxy eval % | FR3 retargeted % | policy % | completed |",
        "|---|---|---|---|---|---|",
    ]
    tasks = sorted({c["task"] for c in cells})
    for task in tasks:
        mine = [c for c in cells if c["task"] == task]
        pick = {
            k: [c[k] or 0.0 for c in mine] for k in ("proxy_success", "retargeted_success", "policy_success")
        }
        done = sum(c["completed"] for c in mine)
        lines.append(
            f"| {task} | {len(mine)} | {mean_std(pick['proxy_success'])} | "
            f"{mean_std(pick['retargeted_success'])} | {mean_std(pick['policy_success'])} | "
            f"{done} of {len(mine)} |"
        )
    policy = [c["policy_success"] or 0.0 for c in cells]
    lines.append(f"| all novel tasks | {len(cells)} runs | | | {100 * float(np.mean(policy)):.1f} | |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/novel"))
    parser.add_argument("--task_files", default=",".join(str(p) for p in sorted(TASKS.glob("*.yaml"))))
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--flags", default="", help="more ag2manip-learn flags, space-separated")
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_novel.json"))
    parser.add_argument("--figure", type=Path, default=ROOT / "docs" / "novel_tasks.png")
    parser.add_argument(
        "--pictures_only", action="store_true", help="draw the scenes and goals, learn nothing"
    )
    parser.add_argument(
        "--tables_only", action="store_true", help="the results and tables of the cells on disk, run nothing"
    )
    args = parser.parse_args()
    task_files = [Path(p) for p in args.task_files.split(",")]
    args.work_dir.mkdir(parents=True, exist_ok=True)
    if not args.tables_only:
        scene_pictures(task_files, args.figure)
    if args.pictures_only:
        return
    seeds = [] if args.tables_only else [int(s) for s in args.seeds.split(",")]
    for seed in seeds:  # seed-major: a partial run has every task
        for task_file in task_files:
            name = task_file.stem
            key, out = f"{name}/{seed}", args.work_dir / name / f"seed{seed}"
            if (out / "cell.json").is_file():  # whatever the outcome: a rerun must not buy more budget
                print(f"[skip] {key}", flush=True)
                continue
            print(f"[run ] {key}", flush=True)
            log = args.work_dir / f"{name}_seed{seed}.log"
            run = run_task(str(task_file), out, [f"--seed={seed}", *args.flags.split()], log)
            if run["returncode"] < 0 or not run["summary"]:  # killed: the next start resumes it
                raise SystemExit(f"{key}: ag2manip-learn ended by signal or without a summary, see {log}")
            entry = cell(name, seed, run) | {"flags": args.flags}
            write_file(out / "cell.json", lambda tmp, e=entry: tmp.write_text(json.dumps(e, indent=2)))
            print(f"       {key}: {entry['stopped_at']}, policy {entry['policy_success']}", flush=True)
    # Rebuilt from every cell on disk, so streams running other tasks into the same work_dir add up.
    cells = [read_cell(p) for p in sorted(args.work_dir.glob("*/seed*/cell.json"))]
    results = {
        "runs": {f"{c['task']}/{c['seed']}": c for c in cells},
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))
    cells = sorted(results["runs"].values(), key=lambda c: (c["task"], c["seed"]))
    text = summary_table(cells) + "\n\n" + table(cells)
    args.output.with_suffix(".md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
