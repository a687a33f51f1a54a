"""What the policy's gripper command does once it has closed, read from ``lerobot-eval``'s traced episodes of
``ag2manip-learn`` runs (``<work_dir>/<task>/seed<k>/eval/episodes/*.json``), per variant and task, over the
failed episodes:

- *let go*: after closing (the command first below ``CLOSED`` m), the command rose more than ``REOPEN`` m
  above its lowest value so far while the progress toward the goal was ``MOVED`` or more (a release of a
  part already on its way);
- *below the demonstrations*: the command went more than ``REOPEN`` m under the smallest width any
  demonstration of the run's dataset commands (fingers that closed on nothing and ran on).

    .venv/bin/python benchmarks/gripper_commands.py \\
        --variants=relative=outputs/novel_demos40,absolute=outputs/novel_absgrip \\
        --output=benchmarks/results_gripper_commands.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from compare_novel import named_paths

from lerobot_ag2manip.fileio import write_file

CLOSED = 0.07  # m: below the open hand's 0.08
REOPEN = 0.01  # m
MOVED = 0.2  # progress toward the goal image


def smallest_demo_command(dataset: Path) -> float:
    frames = pd.concat(pd.read_parquet(f) for f in sorted((dataset / "data").rglob("*.parquet")))
    return float(np.stack(frames["action"].to_numpy())[:, -1].min())


def episode_flags(trace: dict, floor: float) -> tuple[bool, bool]:
    """(let go, below the demonstrations) of one episode's trace."""
    command = np.asarray(trace["gripper_command"], dtype=float)
    progress = np.asarray(trace["progress"], dtype=float)
    closed = np.flatnonzero(command < CLOSED)
    if len(closed) == 0:
        return False, False
    held = command[closed[0] :]
    rises = np.flatnonzero(held - np.minimum.accumulate(held) > REOPEN)
    let_go = bool(len(rises) and progress[closed[0] + rises[0]] >= MOVED)
    return let_go, bool(held.min() < floor - REOPEN)


def variant_counts(work_dir: Path) -> dict:
    out: dict[str, dict] = {}
    for episodes in sorted(work_dir.glob("*/seed*/eval/episodes")):
        run = episodes.parent.parent
        floor = smallest_demo_command(run / "dataset")
        counts = out.setdefault(
            run.parent.name, {"runs": [], "episodes": 0, "failed": 0, "let_go": 0, "below_demos": 0}
        )
        counts["runs"].append(run.name)
        for path in sorted(episodes.glob("episode_seed*.json")):
            record = json.loads(path.read_text())
            counts["episodes"] += 1
            if record["success"]:
                continue
            let_go, below = episode_flags(record["trace"], floor)
            counts["failed"] += 1
            counts["let_go"] += let_go
            counts["below_demos"] += below
    return out


def format_table(results: dict) -> str:
    lines = [
        "| task | variant | runs | episodes | failed | failed, let go | failed, below the demonstrations |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in sorted({task for counts in results.values() for task in counts}):
        for name, counts in results.items():
            if (c := counts.get(task)) is not None:
                lines.append(
                    f"| {task} | {name} | {len(c['runs'])} | {c['episodes']} | {c['failed']} | "
                    f"{c['let_go']} | {c['below_demos']} |"
                )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variants", required=True, help="name=work_dir, comma-separated")
    parser.add_argument("--output", type=Path, required=True)
    args = parser.parse_args()
    paths = named_paths(args.variants, Path.is_dir, "an experiment_novel work directory")
    results = {name: variant_counts(path) for name, path in paths.items()}
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))
    table = format_table(results)
    args.output.with_suffix(".md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
