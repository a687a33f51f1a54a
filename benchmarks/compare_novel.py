"""Policy success of ``experiment_novel`` results side by side: per task, each variant's mean ± std over the
seeds, its per-seed cells and its paired gain over the first variant; then the mean over the tasks. A seed
that has no policy in a variant's results (stopped at a gate, or not run there) counts 0 %, shown as "—";
``--task_seeds`` gives a task the seeds it has run so far, so that a seed still to run is left out.

    .venv/bin/python benchmarks/compare_novel.py --seeds=0,1,2 \\
        --variants=relative=benchmarks/results_novel_demos40.json,\\
absolute=benchmarks/results_novel_absgrip.json \\
        --output=benchmarks/results_novel_gripper.json --figure=docs/novel_gripper.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lerobot_ag2manip.fileio import write_file  # noqa: E402


def policy_cells(results: dict, seeds: dict[str, list[int]]) -> dict[str, list[float | None]]:
    """task -> the policy success % per seed of the task's ``seeds`` (None: no evaluated policy), for the
    tasks of ``seeds``."""
    tasks = sorted({run["task"] for run in results["runs"].values()} & set(seeds))
    out = {}
    for task in tasks:
        row = []
        for seed in seeds[task]:
            run = results["runs"].get(f"{task}/{seed}")
            success = None if run is None else run.get("policy_success")
            row.append(None if success is None else round(100 * success, 1))
        out[task] = row
    return out


def compare(
    variants: dict[str, dict],
    seeds: list[int],
    task_seeds: dict[str, list[int]] | None = None,
    only: list[str] | None = None,
) -> dict:
    """``task_seeds`` names the seeds of the tasks that ran others than ``seeds`` (a seed not yet run);
    ``only``, the tasks compared (default: every task of any variant)."""
    tasks = sorted({run["task"] for results in variants.values() for run in results["runs"].values()})
    tasks = [t for t in tasks if only is None or t in only]
    seeds_of = {task: (task_seeds or {}).get(task, seeds) for task in tasks}
    cells = {name: policy_cells(results, seeds_of) for name, results in variants.items()}
    first = next(iter(cells))
    rows = {}
    for task in tasks:
        rows[task] = {}
        n = len(seeds_of[task])
        base = np.array([x or 0.0 for x in cells[first].get(task, [None] * n)])
        for name, table in cells.items():
            per_seed = table.get(task, [None] * n)
            values = np.array([x or 0.0 for x in per_seed])
            rows[task][name] = {
                "seeds": seeds_of[task],
                "per_seed": per_seed,
                "mean": round(float(values.mean()), 1),
                "std": round(float(values.std()), 1),
                "paired_gain": [round(float(g), 1) for g in values - base],
            }
    means = {name: round(float(np.mean([rows[t][name]["mean"] for t in tasks])), 1) for name in cells}
    return {"seeds": seeds, "variants": list(cells), "tasks": rows, "mean_over_tasks": means}


def format_table(summary: dict) -> str:
    names = summary["variants"]
    variants = " | ".join(f"{n} (per seed)" for n in names)
    header = f"| task | {variants} | paired gain, {names[-1]} |"
    lines = [header, "|" + "---|" * (len(names) + 2)]
    for task, row in summary["tasks"].items():
        cells = [
            f"{row[n]['mean']} ± {row[n]['std']} ("
            + " / ".join("—" if x is None else f"{x:g}" for x in row[n]["per_seed"])
            + ")"
            for n in names
        ]
        gain = " / ".join(f"{g:+g}" for g in row[names[-1]]["paired_gain"])
        lines.append(f"| {task} | " + " | ".join(cells) + f" | {gain} |")
    means = " | ".join(f"**{summary['mean_over_tasks'][n]}**" for n in names)
    lines.append(f"| **mean over the tasks** | {means} | |")
    return "\n".join(lines)


def plot(summary: dict, path: Path) -> None:
    """Bars of each variant's mean per task (and over the tasks), its seeds as dots."""
    names, tasks = summary["variants"], list(summary["tasks"])
    width = 0.8 / len(names)
    fig, ax = plt.subplots(figsize=(1.6 * (len(tasks) + 1) + 1, 3.2))
    for i, name in enumerate(names):
        x = np.arange(len(tasks) + 1) + (i - (len(names) - 1) / 2) * width
        means = [summary["tasks"][t][name]["mean"] for t in tasks] + [summary["mean_over_tasks"][name]]
        ax.bar(x, means, width, label=name)
        for xi, task in zip(x, tasks, strict=False):
            seeds = [v or 0.0 for v in summary["tasks"][task][name]["per_seed"]]
            ax.plot([xi] * len(seeds), seeds, "k.", markersize=4)
    ax.set_xticks(np.arange(len(tasks) + 1), [*tasks, "mean"])
    save_success_bars(fig, ax, path, dpi=110)


def save_success_bars(fig, ax, path: Path, dpi: int) -> None:
    """A bar chart of policy success (0-100 %) with its legend, written to ``path`` (PNG) and closed."""
    ax.set_ylabel("policy success %")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    fig.tight_layout()
    write_file(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    plt.close(fig)


def named_paths(text: str, exists, expected: str, flag: str = "--variants") -> dict[str, Path]:
    """``flag``'s ``name=path,...`` as name -> path, each path passing ``exists`` (else one line)."""
    out = {}
    for item in text.split(","):
        name, _, path = item.partition("=")
        if not path or not exists(Path(path)):
            raise SystemExit(f"{flag}: {item!r} is not name=<{expected}>")
        out[name] = Path(path)
    return out


def merged_results(paths: list[str]) -> dict:
    """The runs of several results files, a later file's (task, seed) replacing an earlier one's."""
    runs = {}
    for path in paths:
        runs |= json.loads(Path(path).read_text())["runs"]
    return {"runs": runs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--variants",
        required=True,
        help="name=results.json (or a.json+b.json: b's runs replace a's), comma-separated, baseline first",
    )
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument(
        "--task_seeds", default="", help="task=seeds joined by + (e.g. pull_tray=0+1), comma-separated"
    )
    parser.add_argument("--tasks", help="the tasks compared, a,b (default: every task of any variant)")
    parser.add_argument("--output", type=Path, required=True)
    parser.add_argument("--figure", type=Path, help="a bar chart of the table (PNG)")
    args = parser.parse_args()
    paths = named_paths(
        args.variants,
        lambda p: all(Path(part).is_file() for part in str(p).split("+")),
        "an existing experiment_novel results JSON, or several joined by +",
    )
    variants = {name: merged_results(str(path).split("+")) for name, path in paths.items()}
    task_seeds = {
        task: [int(s) for s in seeds.split("+")]
        for task, seeds in (item.split("=", 1) for item in args.task_seeds.split(",") if item)
    }
    only = args.tasks.split(",") if args.tasks else None
    summary = compare(variants, [int(s) for s in args.seeds.split(",")], task_seeds, only)
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(summary, indent=2)))
    table = format_table(summary)
    args.output.with_suffix(".md").write_text(table + "\n")
    if args.figure:
        plot(summary, args.figure)
    print(table)


if __name__ == "__main__":
    main()
