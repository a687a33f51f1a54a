"""The retargeting rule against its control: ``lerobot-eval`` success of the default policy cell per task, for
each (rule, proxy) pair that ``benchmarks/experiment_policy.py`` measured, one dot per training seed and the
mean as a bar. Reads the experiment's results files; writes one picture and prints the table it draws.

    .venv/bin/python benchmarks/plot_hold_rule.py --output=docs/policy_hold_rule.png \\
        --results="old rule, proxy A=benchmarks/results_policy.json" \\
        --results="new rule, proxy A=benchmarks/results_policy_hold_probe.json" \\
        --results="old rule, proxy B=benchmarks/results_policy_oldrule.json" \\
        --results="new rule, proxy B=benchmarks/results_policy_hold.json"
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

TASKS = ("PushDrawer", "PickBag")


def default_cells(path: Path) -> dict[str, list[float]]:
    """Success % per training seed of each task's ``default`` lever (seed order)."""
    runs = json.loads(path.read_text())["runs"].values()
    cells = {
        task: sorted(
            (r["train_seed"], r["success"]) for r in runs if r["task"] == task and r["lever"] == "default"
        )
        for task in TASKS
    }
    return {task: [success for _, success in cells[task]] for task in TASKS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", action="append", required=True, help="'label=path', repeated")
    parser.add_argument("--output", type=Path, default=Path("docs/policy_hold_rule.png"))
    args = parser.parse_args()
    groups = {}
    for item in args.results:
        label, path = item.split("=", 1)
        groups[label] = default_cells(Path(path))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(TASKS), figsize=(9, 3.4), sharey=True)
    for ax, task in zip(axes, TASKS, strict=True):
        for i, (label, cells) in enumerate(groups.items()):
            values = cells[task]
            if not values:
                continue
            mean, std = float(np.mean(values)), float(np.std(values))
            ax.bar(i, mean, color="C0" if label.startswith("new") else "C7", alpha=0.5)
            ax.plot([i] * len(values), values, "ko", markersize=4)
            per_seed = " / ".join(f"{v:.0f}" for v in values)
            print(f"{task:11s} {label:20s} {mean:5.1f} +- {std:4.1f}  per seed {per_seed}")
        ax.set_xticks(range(len(groups)), [g.replace(", ", "\n") for g in groups], fontsize=8)
        ax.set_title(task, fontsize=10)
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("lerobot-eval success % (50 episodes)")
    fig.suptitle("ag2manip_awr at defaults, 20 demonstrations: dots are training seeds", fontsize=9)
    fig.tight_layout()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
