"""``ag2manip-learn`` runs' trained policies evaluated again under evaluation-time settings of the policy
(``--policy.*`` flags of ``lerobot-eval``: how it acts, not what it learned), on the reset seeds of the run's
own evaluation, with every failed episode's cause; the run's own evaluation is the ``as_trained`` row.

Each (run, variant) writes ``<run>/eval_variants/<variant>/cell.json`` and is read, not rerun, when that
exists, so the script resumes cell by cell.

    MUJOCO_GL=egl .venv/bin/python benchmarks/eval_variants.py --runs=outputs/novel/open_box/seed1 \\
        --variant ensemble "--policy.temporal_ensemble_coeff=0.01 --policy.n_action_steps=1" \\
        --output=benchmarks/results_eval_variants.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from compare_novel import save_success_bars  # noqa: E402

from lerobot_ag2manip.fileio import write_file  # noqa: E402
from lerobot_ag2manip.learn.commands import EPISODES_DIR, policy_eval_args  # noqa: E402
from lerobot_ag2manip.learn.config import EvalStageSettings  # noqa: E402
from lerobot_ag2manip.learn.lerobot_jobs import EVAL_MODULE, child_env, run_module  # noqa: E402
from lerobot_ag2manip.learn.pipeline import failure_causes  # noqa: E402

AS_TRAINED = "as_trained"


def evaluate(run_dir: Path, name: str, flags: str) -> dict:
    """One variant of one run: ``lerobot-eval`` on the run's checkpoint with its own evaluation settings and
    ``flags`` on top."""
    cell = run_dir / "eval_variants" / name / "cell.json"
    if cell.is_file():
        return json.loads(cell.read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    ev = EvalStageSettings(**summary["config"]["eval"])
    out = cell.parent / "eval"
    args = policy_eval_args(
        summary["checkpoint"],
        task=summary["task"],
        task_file=summary["task_file"],
        cameras=summary.get("policy_cameras", [summary["camera"]]),
        image_size=summary["config"]["image_size"],
        ev=ev,
        device="cpu",
        output_dir=out,
        job_name=f"eval_variants_{summary['task']}_{name}",
    )
    print(f"[run ] {run_dir} {name}: {flags}", flush=True)
    start = time.perf_counter()
    run_module(EVAL_MODULE, [*args, *shlex.split(flags)], cell.parent / "lerobot_eval.log", env=child_env())
    wall = time.perf_counter() - start
    eval_info = json.loads((out / "eval_info.json").read_text())
    # A variant may start from other reset seeds (lerobot-eval's last --seed wins), e.g. the demonstrations'.
    seeds = [int(f.split("=", 1)[1]) for f in shlex.split(flags) if f.startswith("--seed=")]
    seed = seeds[-1] if seeds else ev.seed
    failures = failure_causes(out / EPISODES_DIR, eval_info, seed)
    entry = {
        "run": str(run_dir),
        "task": summary["task"],
        "variant": name,
        "flags": flags,
        "success": eval_info["overall"]["pc_success"],
        "n_episodes": eval_info["overall"]["n_episodes"],
        "eval_seed": seed,
        "failures": failures["causes"],
        "collided_with": failures["collided_with"],
        "eval_s": round(wall, 1),
    }
    write_file(cell, lambda p: p.write_text(json.dumps(entry, indent=2)))
    return entry


def as_trained(run_dir: Path) -> dict:
    summary = json.loads((run_dir / "summary.json").read_text())
    return {
        "run": str(run_dir),
        "task": summary["task"],
        "variant": AS_TRAINED,
        "flags": "",
        "success": summary["policy_pc_success"],
        "n_episodes": summary["stages"]["eval"]["n_episodes"],
        "eval_seed": summary["config"]["eval"]["seed"],
        "failures": summary["failure_causes"],
        "collided_with": summary["stages"]["eval"]["failures"].get("collided_with"),
        "eval_s": summary["stages"]["eval"]["wall_s"],
    }


def table(cells: list[dict], variants: list[str]) -> dict:
    """Per variant: the mean success over the runs, and the paired gain over ``as_trained`` per run."""
    by_run: dict[str, dict[str, dict]] = {}
    for c in cells:
        by_run.setdefault(c["run"], {})[c["variant"]] = c
    rows = {}
    for name in variants:
        successes = [r[name]["success"] for r in by_run.values()]
        gains = [r[name]["success"] - r[AS_TRAINED]["success"] for r in by_run.values()]
        rows[name] = {
            "mean_success": round(statistics.fmean(successes), 1),
            "per_run": successes,
            "paired_gain": gains,
            "mean_gain": round(statistics.fmean(gains), 1),
        }
    return rows


def figure(cells: list[dict], variants: list[str], path: Path) -> None:
    """Bars per run (task / seed), one per variant."""
    runs = list(dict.fromkeys(c["run"] for c in cells))
    success = {(c["run"], c["variant"]): c["success"] for c in cells}
    labels = [f"{Path(r).parent.name}\n{Path(r).name}" for r in runs]
    width = 0.8 / len(variants)
    fig, ax = plt.subplots(figsize=(1.1 * len(runs) + 2, 3.2))
    for k, name in enumerate(variants):
        x = np.arange(len(runs)) + (k - (len(variants) - 1) / 2) * width
        ax.bar(x, [success[(r, name)] for r in runs], width, label=name)
    ax.set_xticks(np.arange(len(runs)), labels, fontsize=8)
    save_success_bars(fig, ax, path, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", required=True, help="ag2manip-learn output dirs, comma-separated")
    parser.add_argument(
        "--variant", nargs=2, action="append", metavar=("NAME", "FLAGS"), required=True,
        help="a name and its lerobot-eval flags (one string); repeat for more",
    )  # fmt: skip
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_eval_variants.json"))
    parser.add_argument("--figure", type=Path, help="a bar picture of every run's variants (PNG)")
    args = parser.parse_args()
    runs = [Path(p) for p in args.runs.split(",")]
    variants = dict(args.variant)
    if AS_TRAINED in variants:
        parser.error(f"--variant {AS_TRAINED}: the name of the run's own evaluation; choose another")
    cells = []
    for run_dir in runs:
        cells.append(as_trained(run_dir))
        cells.extend(evaluate(run_dir, name, flags) for name, flags in variants.items())
    result = {
        "variants": {AS_TRAINED: "", **variants},
        "table": table(cells, [AS_TRAINED, *variants]),
        "cells": cells,
    }
    write_file(args.output, lambda p: p.write_text(json.dumps(result, indent=2)))
    if args.figure:
        figure(cells, [AS_TRAINED, *variants], args.figure)
    for name, row in result["table"].items():
        gain = f"{row['mean_gain']:+.1f}"
        print(f"{name:>16}: {row['mean_success']:5.1f} % (per run {row['per_run']}, gain {gain})")


if __name__ == "__main__":
    main()
