"""Table I analog: "Ours (Proxy)" (proxy-agent PPO success) and "Ours" (the same skill retargeted to the FR3)
per task, camera and seed, for several reward / encoder variants. Each cell is one real
``ag2manip-train-proxy`` run (deterministic evaluation episodes), then, with ``--retarget_episodes N``, one
``ag2manip-retarget`` run that rolls the trained policy out from N fresh seeds and checks every successful
rollout on the FR3 (proxy and FR3 success on the same rollouts, so their difference is the retargeting loss).

    python benchmarks/experiment_proxy.py --runs_dir /work/table1 \
      --encoders ours=/work/table2/encoders/tcn/encoder,r3m=/work/table2/encoders/r3m/encoder,random=random \
      --variants ours:shaped,random:shaped,ours:similarity,r3m:shaped --cameras front,left,right \
      --seeds 0,1,2 --retarget_episodes 10

A cell whose ``summary.json`` exists is read, not rerun, so the script resumes after an interruption (cell by
cell); ``--collect_only`` tabulates the finished cells and runs none.
Writes the JSON of every cell, markdown tables and a figure (success per task and variant).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

TASKS = ("PushDrawer", "CloseCabinet", "PickBag", "MoveBasket")
BIN = Path(sys.executable).parent


def run_cell(runs_dir: Path, encoder: str, path: str, reward: str, task: str, camera: str, seed: int, args):
    out = runs_dir / f"{encoder}-{reward}" / f"{task}-{camera}-{seed}"
    summary = out / "summary.json"
    if not summary.is_file() and args.collect_only:
        return None
    if not summary.is_file():
        cmd = [
            str(BIN / "ag2manip-train-proxy"), f"--task={task}", f"--camera={camera}", f"--seed={seed}",
            f"--encoder.path={path}", f"--reward={reward}", f"--output_dir={out}",
            f"--max_minutes={args.max_minutes}", f"--total_steps={args.total_steps}",
            f"--eval_episodes={args.eval_episodes}",
        ]  # fmt: skip
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
        start = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"FAILED {out}:\n{proc.stderr[-2000:]}", file=sys.stderr)
            return None
        print(f"{out.relative_to(runs_dir)}: {time.perf_counter() - start:.0f} s", flush=True)
    result = json.loads(summary.read_text())
    if args.retarget_episodes:
        result["retarget"] = retarget_cell(out, args)
    return result


def retarget_cell(cell: Path, args) -> dict | None:
    """The cell's policy retargeted to the FR3 on ``--retarget_episodes`` fresh rollouts (a small dataset:
    the front camera at 64 px, no masks, no video: only the success counts are wanted here)."""
    out = cell / "retarget"
    summary = out / "summary.json"
    if not summary.is_file() and not args.collect_only:
        cmd = [
            str(BIN / "ag2manip-retarget"), f"--input={cell}", f"--output_dir={out}",
            f"--episodes={args.retarget_episodes}", "--cameras=front", "--image_height=64",
            "--image_width=64", "--masks=false", "--video=false", "--overwrite=true",
        ]  # fmt: skip
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:  # no successful rollout at all: nothing to retarget
            last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
            failed = {"attempts_total": args.retarget_episodes, "error": last[-300:]}
            (cell / "retarget_failed.json").write_text(json.dumps(failed))
    if not summary.is_file():
        failed = cell / "retarget_failed.json"
        return json.loads(failed.read_text()) if failed.is_file() else None
    s = json.loads(summary.read_text())
    keys = (
        "attempts_total",
        "proxy_success_rate",
        "retargeted_success_rate",
        "loss_points",
        "failure_reasons",
    )
    return {k: s[k] for k in keys}


def _rate(row: dict, metric: str) -> float | None:
    if metric == "proxy":
        return row["eval_success_rate"]
    retargeted = row.get("retarget")
    if not retargeted:
        return None
    return retargeted.get("retargeted_success_rate", 0.0)  # an error means no rollout could be retargeted


def table(rows: list[dict], variants: list[str], metric: str = "proxy") -> str:
    """Success per variant and camera (mean +- std over seeds, number of runs), ``metric`` = ``proxy`` (the
    proxy's evaluation) or ``fr3`` (retargeted)."""
    lines = [
        "| variant | camera | " + " | ".join(TASKS) + " | mean over tasks |",
        "|---|---|" + "---|" * (len(TASKS) + 1),
    ]
    for variant in variants:
        cameras = sorted({r["camera"] for r in rows if r["variant"] == variant})
        for camera in [*cameras, "all"] if len(cameras) > 1 else cameras:
            cells, means = [], []
            for task in TASKS:
                runs = [
                    _rate(r, metric)
                    for r in rows
                    if r["variant"] == variant and r["task"] == task and camera in ("all", r["camera"])
                ]
                runs = [100 * x for x in runs if x is not None]
                if not runs:
                    cells.append("—")
                    continue
                means.append(statistics.mean(runs))
                spread = f" ± {statistics.stdev(runs):.0f}" if len(runs) > 1 else ""
                cells.append(f"{means[-1]:.0f}{spread} % ({len(runs)})")
            mean = f"**{statistics.mean(means):.1f} %**" if len(means) == len(TASKS) else "—"
            lines.append(f"| {variant} | {camera} | " + " | ".join(cells) + f" | {mean} |")
    return "\n".join(lines)


def cells_table(rows: list[dict]) -> str:
    """Every finished cell: proxy evaluation, training, steps to the first successful training episode, and
    its retargeting (proxy and FR3 success on the same fresh rollouts, the loss, failure reasons)."""
    lines = [
        "| variant | task | camera | seed | proxy eval | steps | wall s | env steps/s | frames encoded "
        "| first success (steps) | rollouts: proxy / FR3 | loss | FR3 failures |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        first = r["first_training_success"]
        first = f"{first['wall_s']:.0f} s ({first['steps']:,})" if first else "—"
        rt = r.get("retarget") or {}
        if "retargeted_success_rate" in rt:
            fails = ", ".join(f"{k} {v}" for k, v in rt["failure_reasons"].items() if v) or "—"
            rollouts = f"{100 * rt['proxy_success_rate']:.0f} / {100 * rt['retargeted_success_rate']:.0f} %"
            loss = f"{rt['loss_points']:.0f}"
        else:
            rollouts, loss, fails = ("0 / 0 %", "—", "no successful rollout") if rt else ("—", "—", "—")
        cell = f"| {r['variant']} | {r['task']} | {r['camera']} | {r['seed']} "
        lines.append(
            f"{cell}| {100 * r['eval_success_rate']:.0f} % | {r['steps']:,} | {r['wall_s']:.0f} "
            f"| {r['steps_per_s']:.0f} | {100 * r['frames_encoded'] / r['steps']:.0f} % | {first} "
            f"| {rollouts} | {loss} | {fails} |"
        )
    return "\n".join(lines)


def figure(rows: list[dict], variants: list[str], path: Path) -> None:
    """Success per task and variant (mean over the finished cells): the proxy, and retargeted to the FR3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4), sharey=True)
    width = 0.8 / max(len(variants), 1)
    for ax, metric, title in zip(
        axes, ("proxy", "fr3"), ("Ours (Proxy): proxy agent", "Ours: retargeted to the FR3"), strict=True
    ):
        for k, variant in enumerate(variants):
            rates = []
            for task in TASKS:
                runs = [_rate(r, metric) for r in rows if r["variant"] == variant and r["task"] == task]
                runs = [x for x in runs if x is not None]
                rates.append(100 * statistics.mean(runs) if runs else np.nan)
            cameras = sorted({r["camera"] for r in rows if r["variant"] == variant})
            label = f"{variant} (mean over {', '.join(cameras)})"
            ax.bar(np.arange(len(TASKS)) + k * width, rates, width, label=label)
        ax.set_xticks(np.arange(len(TASKS)) + width * (len(variants) - 1) / 2, TASKS, fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_title(f"Table I analog, {title}", fontsize=9)
    axes[0].set_ylabel("success (%)")
    axes[1].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def rollout_strip(runs_dir: Path, variant: str, path: Path, frames_per_run: int = 6) -> None:
    """Frames of the best successful rollout per task (the sphere visible), one row per task."""
    import av
    import numpy as np
    from PIL import Image

    rows = []
    for task in TASKS:
        runs = sorted((runs_dir / variant.replace(":", "-")).glob(f"{task}-*/rollout.mp4"))
        if not runs:
            continue
        best = max(
            runs, key=lambda p: json.loads((p.parent / "summary.json").read_text())["eval_success_rate"]
        )
        with av.open(str(best)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        picks = np.linspace(0, len(frames) - 1, frames_per_run).round().astype(int)
        rows.append(np.concatenate([frames[i] for i in picks], axis=1))
    if rows:
        Image.fromarray(np.concatenate(rows, axis=0)).save(path)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs_dir", type=Path, required=True)
    parser.add_argument("--encoders", required=True, help="name=DIR[,name=DIR...]")
    parser.add_argument("--variants", default="ours:shaped", help="encoder:reward[,...], in run order")
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--cameras", default="front,left,right")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--max_minutes", type=float, default=10.0)
    parser.add_argument("--total_steps", type=int, default=150_000)
    parser.add_argument("--eval_episodes", type=int, default=10)
    parser.add_argument("--retarget_episodes", type=int, default=0, help="FR3 rollouts per cell (0: none)")
    parser.add_argument("--collect_only", action="store_true", help="tabulate the finished cells, run none")
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_table1.json"))
    parser.add_argument("--figure", type=Path, default=Path("docs/table1.png"))
    parser.add_argument("--rollouts", type=Path, default=Path("docs/proxy_rollouts.png"))
    args = parser.parse_args()
    encoders = dict(item.split("=", 1) for item in args.encoders.split(","))
    variants = args.variants.split(",")
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        for camera in args.cameras.split(","):
            for variant in variants:
                encoder, reward = variant.split(":")
                for task in args.tasks.split(","):
                    s = run_cell(args.runs_dir, encoder, encoders[encoder], reward, task, camera, seed, args)
                    if s is None:
                        continue
                    rows.append({"variant": variant, "retarget": s.get("retarget"), **{k: s[k] for k in (
                        "task", "camera", "seed", "eval_success_rate", "steps", "wall_s", "steps_per_s",
                        "frames_encoded", "first_training_success", "grasp_taken")}})  # fmt: skip
                    result = {"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows,
                              "table": table(rows, variants),
                              "table_fr3": table(rows, variants, "fr3"),
                              "cells": cells_table(rows)}  # fmt: skip
                    args.output.write_text(json.dumps(result, indent=1))
    print(table(rows, variants))
    print(table(rows, variants, "fr3"))
    print(cells_table(rows))
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    figure(rows, variants, args.figure)
    rollout_strip(args.runs_dir, variants[0], args.rollouts)


if __name__ == "__main__":
    main()
