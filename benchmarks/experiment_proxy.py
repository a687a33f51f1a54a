"""Table I analog: "Ours (Proxy)" (proxy-agent PPO success) and "Ours" (the same skill retargeted to the FR3)
per task, camera, reward encoder and seed. Each cell is one real ``ag2manip-train-proxy`` run (at most
``--total_steps`` env steps, or ``--learning_factor`` times that for a cell still learning there, by default
the budget of ``ag2manip-learn``'s proxy stage; stopped earlier only once the deterministic evaluation
confirms the skill), then, with ``--retarget_episodes N``, one ``ag2manip-retarget`` run that rolls the
trained policy out from N fresh seeds and checks every successful rollout on the FR3 (proxy and FR3 success
on the same rollouts, so their difference is the retargeting loss).

    MUJOCO_GL=egl python benchmarks/experiment_proxy.py --runs_dir=outputs/table1 \\
      --encoders=ours=default,r3m=outputs/table2/encoders/r3m/encoder,random=random \\
      --variants=ours:shaped,r3m:shaped,random:shaped,oracle --cameras=left --seeds=0,1,2

A variant is ``encoder:reward`` (an ``--encoders`` name and a ``--reward`` of ``ag2manip-train-proxy``), or
``oracle`` (the state-based reward: the ceiling, no encoder). Each cell keeps its entry in
``<runs_dir>/<variant>/<task>-<camera>-<seed>/cell.json`` and is skipped once that exists; an interrupted
cell resumes from its PPO checkpoint. Several runs of the script may share a runs dir (other variants,
cameras or seeds, or the same ones to go faster): a cell is claimed (a lock on ``<cell>.lock``) while it runs
and left to its claimant, and the kernel drops a killed run's lock, so the next run takes that cell up.
``--cell_flags`` passes more flags to every cell's ``ag2manip-train-proxy`` (a fix under test: give it a runs
dir of its own; a cell made with other flags is refused). The output (JSON, markdown, figure) tabulates every
finished cell of the runs dir, whichever run made it; ``--collect_only`` does only that. ``--baseline`` (the
results JSONs of the cells without the fix) adds each cell minus the same variant's cell there, paired by
seed; with ``--baseline_variants``, minus those variants' cells instead (a new floor against the table's).
``--carry_converged`` (earlier results JSONs) grows a table's budget without rerunning what converged: an
earlier cell that stopped on a confirmed success within this runs dir's budget, with the same flags otherwise,
stands in for a cell not run here (see ``carry_converged``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
import time
from pathlib import Path

from lerobot_ag2manip.encoder.modeling_encoder import parse_encoders
from lerobot_ag2manip.fileio import advisory_lock, write_file
from lerobot_ag2manip.learn.config import ProxyStageSettings
from lerobot_ag2manip.learn.lerobot_jobs import run_command

TASKS = ("PushDrawer", "CloseCabinet", "PickBag", "MoveBasket")
BIN = Path(sys.executable).parent
FLOOR = "random:shaped"
# What a cell keeps of the proxy's summary.json.
SUMMARY_KEYS = (
    "task", "camera", "seed", "eval_success_rate", "steps", "stopped_by", "wall_s", "steps_per_s",
    "frames_encoded", "first_training_success", "grasp_taken",
)  # fmt: skip
# The flags of a cell's budget: a cell that stopped on a confirmed success within two budgets ran the same.
BUDGET_FLAGS = ("--total_steps=", "--learning_factor=", "--max_minutes=")
RETARGET_KEYS = (
    "attempts_total",
    "proxy_success_rate",
    "retargeted_success_rate",
    "loss_points",
    "failure_reasons",
)


def variant_dir(runs_dir: Path, variant: str) -> Path:
    return runs_dir / variant.replace(":", "-")


def cell_dir(runs_dir: Path, variant: str, task: str, camera: str, seed: int) -> Path:
    return variant_dir(runs_dir, variant) / f"{task}-{camera}-{seed}"


def proxy_flags(variant: str, encoders: dict[str, str], args) -> list[str]:
    """The ``ag2manip-train-proxy`` flags of ``variant`` (the reward and its encoder) and the budget."""
    if variant == "oracle":
        reward = ["--reward=oracle"]
    else:
        encoder, _, name = variant.partition(":")
        if encoder not in encoders or not name:
            raise ValueError(f"--variants: {variant!r}: expected ENCODER:REWARD with ENCODER in --encoders")
        reward = [f"--reward={name}", f"--encoder.path={encoders[encoder]}"]
    return [
        *reward, f"--total_steps={args.total_steps}", f"--learning_factor={args.learning_factor}",
        f"--max_minutes={args.max_minutes}", f"--eval_episodes={args.eval_episodes}",
        *shlex.split(args.cell_flags),
    ]  # fmt: skip


def run(cmd: list[str], log: Path) -> float:
    """``run_command`` (output in ``log``, a failure raises with its tail), timed: its wall seconds."""
    start = time.perf_counter()
    run_command(cmd, log)
    return time.perf_counter() - start


def run_cell(out: Path, variant: str, task: str, camera: str, seed: int, flags: list[str], args) -> dict:
    """Train the cell's proxy (resuming its checkpoint), retarget it, and write ``cell.json``."""
    out.mkdir(parents=True, exist_ok=True)
    train_s = retarget_s = 0.0
    if not (out / "summary.json").is_file():
        cmd = [
            str(BIN / "ag2manip-train-proxy"), f"--task={task}", f"--camera={camera}", f"--seed={seed}",
            f"--output_dir={out}", "--resume=true", *flags,
        ]  # fmt: skip
        train_s = run(cmd, out / "train.log")
    summary = json.loads((out / "summary.json").read_text())
    retarget = None
    if args.retarget_episodes:
        retarget, retarget_s = retarget_cell(out, args.retarget_episodes)
    entry = {
        "variant": variant,
        "flags": flags,
        **{k: summary[k] for k in SUMMARY_KEYS},
        "retarget": retarget,
        "cell_s": {"train": round(train_s, 1), "retarget": round(retarget_s, 1)},
    }
    write_file(out / "cell.json", lambda tmp: tmp.write_text(json.dumps(entry, indent=1)))
    return entry


def retarget_cell(cell: Path, episodes: int) -> tuple[dict, float]:
    """The cell's policy retargeted to the FR3 on ``episodes`` fresh rollouts (a small dataset: the front
    camera at 64 px, no masks, no video: only the success counts are wanted here), and its wall seconds. A
    policy with no successful rollout has nothing to retarget: its entry says so."""
    out = cell / "retarget"
    cmd = [
        str(BIN / "ag2manip-retarget"), f"--input={cell}", f"--output_dir={out}", f"--episodes={episodes}",
        "--cameras=front", "--image_height=64", "--image_width=64", "--masks=false", "--video=false",
        "--overwrite=true",
    ]  # fmt: skip
    try:
        seconds = run(cmd, cell / "retarget.log")
    except RuntimeError:
        lines = (cell / "retarget.log").read_text().strip().splitlines()
        return {"attempts_total": episodes, "error": (lines[-1] if lines else "")[-300:]}, 0.0
    summary = json.loads((out / "summary.json").read_text())
    return {k: summary[k] for k in RETARGET_KEYS}, seconds


def _key(row: dict) -> tuple:
    return row["variant"], row["task"], row["camera"], row["seed"]


def _run_flags(row: dict) -> list[str]:
    """The cell's flags less its budget."""
    return [f for f in row["flags"] if not f.startswith(BUDGET_FLAGS)]


def _budget(row: dict) -> int:
    return int(next(f for f in row["flags"] if f.startswith("--total_steps=")).partition("=")[2])


def carry_converged(rows: list[dict], earlier: list[dict]) -> tuple[list[dict], dict]:
    """The cells of ``earlier`` (other results JSONs' rows) that this runs dir lacks, of a variant and camera
    it has, and that stopped on a confirmed success within its budget, with its variant's flags otherwise
    (a camera not run here is left out, not half carried): a larger budget runs such a cell
    the same way (PPO, the envs and the evaluation are seeded; threads and precision are fixed), so it stops
    at the same step with the same policy. Checked on the cells both have: each must have reproduced (the
    same stop, steps and evaluation), and with none to compare or one that differs nothing is carried. The
    flags name an encoder by its path: one retrained there in between is caught only by that check.

    Returns the carried rows (marked ``carried``) and the check: compared, reproduced, the cells that
    differ, carried."""
    flags = {r["variant"]: _run_flags(r) for r in rows}
    budget = {r["variant"]: _budget(r) for r in rows}
    here = {_key(r): r for r in rows}
    groups = {(r["variant"], r["camera"]) for r in rows}

    def converged(old: dict) -> bool:
        variant = old["variant"]
        return (
            (variant, old["camera"]) in groups
            and _run_flags(old) == flags[variant]
            and old["stopped_by"] == "success"
            and old["steps"] <= budget[variant]
        )

    candidates = [old for old in earlier if converged(old)]
    compared = [(old, here[_key(old)]) for old in candidates if _key(old) in here]
    outcome = ("stopped_by", "steps", "eval_success_rate")
    differ = [
        "/".join(map(str, _key(old))) for old, new in compared if any(old[k] != new[k] for k in outcome)
    ]
    check = {"compared": len(compared), "reproduced": len(compared) - len(differ), "differ": differ}
    carried = []
    if compared and not differ:
        carried = [{**old, "carried": True} for old in candidates if _key(old) not in here]
    return carried, {**check, "carried": len(carried)}


def _rate(row: dict, metric: str) -> float | None:
    if metric == "proxy":
        return row["eval_success_rate"]
    retargeted = row.get("retarget")
    if not retargeted:
        return None
    return retargeted.get("retargeted_success_rate", 0.0)  # an error means no rollout could be retargeted


def _groups(rows: list[dict], variants: list[str]) -> list[tuple[str, str]]:
    """(variant, camera) pairs that have cells, in ``variants`` order."""
    return [(v, c) for v in variants for c in sorted({r["camera"] for r in rows if r["variant"] == v})]


def _runs(rows: list[dict], variant: str, camera: str, task: str, metric: str) -> list[float]:
    picked = [
        _rate(r, metric) for r in rows if (r["variant"], r["camera"], r["task"]) == (variant, camera, task)
    ]
    return [100 * x for x in picked if x is not None]


def _spread(values: list[float]) -> str:
    return f" ± {statistics.stdev(values):.0f}" if len(values) > 1 else ""


def _mean_std(runs: list[float]) -> str:
    return f"{statistics.mean(runs):.0f}{_spread(runs)} % ({len(runs)})" if runs else "—"


def table(rows: list[dict], variants: list[str], metric: str = "proxy") -> str:
    """Success per variant and camera (mean ± std over seeds, number of runs), ``metric`` = ``proxy`` (the
    proxy's evaluation) or ``fr3`` (retargeted)."""
    lines = [
        "| variant | camera | " + " | ".join(TASKS) + " | mean over tasks |",
        "|---|---|" + "---|" * (len(TASKS) + 1),
    ]
    for variant, camera in _groups(rows, variants):
        runs = [_runs(rows, variant, camera, task, metric) for task in TASKS]
        mean = f"**{statistics.mean(statistics.mean(r) for r in runs):.1f} %**" if all(runs) else "—"
        lines.append(f"| {variant} | {camera} | " + " | ".join(_mean_std(r) for r in runs) + f" | {mean} |")
    return "\n".join(lines)


def paired_table(
    rows: list[dict], against: list[dict], variants: list[str], against_variant: str | None, metric: str
) -> str:
    """Each variant of ``rows`` minus ``against_variant``'s cells in ``against`` (None: the same variant's),
    paired by camera, task and seed (the same scene, PPO seed and evaluation seeds): mean ± std of the
    per-seed differences in points, number of pairs."""
    base = {_key(r): _rate(r, metric) for r in against}
    label = f"variant − {against_variant}" if against_variant else "variant − itself there"
    lines = [f"| {label} | camera | " + " | ".join(TASKS) + " |", "|---|---|" + "---|" * len(TASKS)]
    for variant, camera in _groups(rows, variants):
        cells = []
        for task in TASKS:
            diffs = []
            for r in rows:
                if (r["variant"], r["camera"], r["task"]) != (variant, camera, task):
                    continue
                other = base.get((against_variant or variant, task, camera, r["seed"]))
                if other is not None and _rate(r, metric) is not None:
                    diffs.append(100 * (_rate(r, metric) - other))
            cells.append(
                f"{round(statistics.mean(diffs)):+d}{_spread(diffs)} ({len(diffs)})" if diffs else "—"
            )
        lines.append(f"| {variant} | {camera} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cells_table(rows: list[dict]) -> str:
    """Every finished cell: proxy evaluation, training, steps to the first successful training episode, and
    its retargeting (proxy and FR3 success on the same fresh rollouts, the loss, failure reasons)."""
    lines = [
        "| variant | task | camera | seed | proxy eval | steps (stopped by) | wall s | env steps/s "
        "| frames encoded | first success (steps) | rollouts: proxy / FR3 | loss | FR3 failures |",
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
            f"{cell}| {100 * r['eval_success_rate']:.0f} % | {r['steps']:,} ({r['stopped_by']}"
            f"{', carried' if r.get('carried') else ''}) "
            f"| {r['wall_s']:.0f} | {r['steps_per_s']:.0f} | {100 * r['frames_encoded'] / r['steps']:.0f} % "
            f"| {first} | {rollouts} | {loss} | {fails} |"
        )
    return "\n".join(lines)


def figure(rows: list[dict], variants: list[str], path: Path) -> None:
    """Success per task, variant and camera (mean over seeds, std as error bars): the proxy, and retargeted
    to the FR3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = _groups(rows, variants)
    fig, axes = plt.subplots(1, 2, figsize=(14, 3.6), sharey=True)
    width = 0.8 / max(len(groups), 1)
    for ax, metric, title in zip(
        axes, ("proxy", "fr3"), ("Ours (Proxy): proxy agent", "Ours: retargeted to the FR3"), strict=True
    ):
        for k, (variant, camera) in enumerate(groups):
            runs = [_runs(rows, variant, camera, task, metric) for task in TASKS]
            means = [statistics.mean(r) if r else np.nan for r in runs]
            stds = [statistics.stdev(r) if len(r) > 1 else 0.0 for r in runs]
            seeds = max(len(r) for r in runs)
            ax.bar(
                np.arange(len(TASKS)) + k * width, means, width, yerr=stds, capsize=2,
                label=f"{variant}, {camera} ({seeds} seed{'s' if seeds > 1 else ''})",
            )  # fmt: skip
        ax.set_xticks(np.arange(len(TASKS)) + width * (len(groups) - 1) / 2, TASKS, fontsize=8)
        ax.set_ylim(0, 110)
        ax.set_title(f"Table I analog, {title}", fontsize=9)
    axes[0].set_ylabel("success (%)")
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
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
        # Finished cells only: a cell still training writes its rollout at every evaluation check.
        finished = sorted(variant_dir(runs_dir, variant).glob(f"{task}-*/cell.json"))
        runs = [p.with_name("rollout.mp4") for p in finished if p.with_name("rollout.mp4").is_file()]
        if not runs:
            continue
        best = max(runs, key=lambda p: json.loads(p.with_name("cell.json").read_text())["eval_success_rate"])
        with av.open(str(best)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        picks = np.linspace(0, len(frames) - 1, frames_per_run).round().astype(int)
        rows.append(np.concatenate([frames[i] for i in picks], axis=1))
    if rows:
        Image.fromarray(np.concatenate(rows, axis=0)).save(path)


def _seed_major(row: dict) -> tuple:
    return row["seed"], row["camera"], row["variant"], TASKS.index(row["task"])


def collect(runs_dir: Path, variants: list[str]) -> tuple[list[dict], list[str]]:
    """Every finished cell of ``runs_dir`` (seed-major), and the variants: ``variants`` first, then others
    found there."""
    rows = [json.loads(p.read_text()) for p in runs_dir.glob("*/*/cell.json")]
    rows.sort(key=_seed_major)
    found = sorted({r["variant"] for r in rows} - set(variants))
    return rows, [v for v in variants if any(r["variant"] == v for r in rows)] + found


def report(rows: list[dict], variants: list[str], baseline: list[dict], baseline_variants: list[str]) -> dict:
    """The tables; with ``baseline`` rows (another results JSON's), each variant against them too: against
    the same variant (``baseline_variants`` empty: what this run's ``--cell_flags`` change), or against each
    of ``baseline_variants``."""
    compute_s = sum(r["cell_s"]["train"] + r["cell_s"]["retarget"] for r in rows if not r.get("carried"))
    others = [v for v in variants if v != FLOOR]
    tables = {
        "table": table(rows, variants),
        "table_fr3": table(rows, variants, "fr3"),
        "table_floor": paired_table(rows, rows, others, FLOOR, "proxy"),
        "table_floor_fr3": paired_table(rows, rows, others, FLOOR, "fr3"),
    }
    for against in (baseline_variants or [None]) if baseline else []:
        key = "table_vs_baseline" + (f"_{against}" if against else "")
        tables[key] = paired_table(rows, baseline, variants, against, "proxy")
        tables[key + "_fr3"] = paired_table(rows, baseline, variants, against, "fr3")
    return {"rows": rows, "compute_hours": round(compute_s / 3600, 2), **tables, "cells": cells_table(rows)}


def _read_rows(paths: str) -> list[dict]:
    """The rows of comma-separated results JSONs."""
    return [row for path in paths.split(",") if path for row in json.loads(Path(path).read_text())["rows"]]


def write_outputs(runs_dir: Path, variants: list[str], args) -> dict:
    rows, variants = collect(runs_dir, variants)
    carried, check = carry_converged(rows, _read_rows(args.carry_converged))
    rows = sorted(rows + carried, key=_seed_major)
    against = [v for v in args.baseline_variants.split(",") if v]
    result = {
        "args": {k: str(v) for k, v in vars(args).items()},
        **report(rows, variants, _read_rows(args.baseline), against),
    }
    if args.carry_converged:
        result["carry_check"] = check
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(result, indent=1)))
    titles = {
        "table": '"Ours (Proxy)", proxy evaluation success',
        "table_fr3": '"Ours", retargeted to the FR3 (fresh rollouts; no successful rollout counts 0 %)',
        "table_floor": "Each variant minus the untrained floor, proxy evaluation (points, paired by seed)",
        "table_floor_fr3": "Each variant minus the untrained floor, on the FR3 (points, paired by seed)",
    }
    for key in result:
        if key.startswith("table_vs_baseline"):
            on = "on the FR3" if key.endswith("_fr3") else "proxy evaluation"
            titles[key] = f"Against the cells of {args.baseline}, {on} (points, paired by seed)"
    titles["cells"] = "Every cell"
    markdown = "\n\n".join(f"{title}:\n\n{result[key]}" for key, title in titles.items())
    markdown += f"\n\nCompute: {result['compute_hours']} hours of cells (train + retarget wall time"
    markdown += ", the carried cells not counted).\n" if carried else ").\n"
    if args.carry_converged:
        markdown += (
            f"\nCarried from {args.carry_converged}: {check['carried']} cells that converged within this "
            f"budget; of the {check['compared']} run here too, {check['reproduced']} reproduced"
            + (f" (differ: {', '.join(check['differ'])}; nothing carried)" if check["differ"] else "")
            + ".\n"
        )
    write_file(args.output.with_suffix(".md"), lambda tmp: tmp.write_text(markdown))
    if rows:
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        figure(rows, variants, args.figure)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs_dir", type=Path, required=True)
    parser.add_argument(
        "--encoders", default="ours=default", help="name=DIR[,name=DIR...] (DIR: default, random)"
    )
    parser.add_argument(
        "--variants", default="ours:shaped", help="encoder:reward or oracle[,...], in run order"
    )
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--cameras", default="left")
    parser.add_argument("--seeds", default="0,1,2")
    budget = ProxyStageSettings()  # ag2manip-learn's: the table measures the product's proxy stage
    parser.add_argument("--total_steps", type=int, default=budget.total_steps, help="each cell's step budget")
    parser.add_argument(
        "--learning_factor",
        type=float,
        default=budget.learning_factor,
        help="the budget of a cell still learning at --total_steps, as a multiple of it (1: none)",
    )
    parser.add_argument("--max_minutes", type=float, default=60.0, help="a backstop: steps are the budget")
    parser.add_argument("--eval_episodes", type=int, default=10)
    parser.add_argument("--retarget_episodes", type=int, default=10, help="FR3 rollouts per cell (0: none)")
    parser.add_argument("--cell_flags", default="", help="more ag2manip-train-proxy flags for every cell")
    parser.add_argument("--collect_only", action="store_true", help="tabulate the finished cells, run none")
    parser.add_argument(
        "--baseline", default="", help="other results JSONs (comma-separated): each cell against theirs too"
    )
    parser.add_argument(
        "--baseline_variants", default="", help="variants of --baseline to pair with (default: the same)"
    )
    parser.add_argument(
        "--carry_converged",
        default="",
        help="earlier results JSONs: their cells that converged within the budget stand in for cells not run",
    )
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_table1.json"))
    parser.add_argument("--figure", type=Path, default=Path("docs/table1.png"))
    parser.add_argument("--rollouts", type=Path, default=Path("docs/proxy_rollouts.png"))
    args = parser.parse_args()
    encoders = parse_encoders(args.encoders)
    variants = args.variants.split(",")
    # Bad variants fail here, before any cell; tabulating needs no encoder.
    flags = (
        {} if args.collect_only else {variant: proxy_flags(variant, encoders, args) for variant in variants}
    )
    for seed in [] if args.collect_only else [int(s) for s in args.seeds.split(",")]:
        for camera in args.cameras.split(","):
            for variant in variants:
                for task in args.tasks.split(","):
                    out = cell_dir(args.runs_dir, variant, task, camera, seed)
                    name = out.relative_to(args.runs_dir)
                    with advisory_lock(out.with_suffix(".lock")) as holder:
                        if holder is not None:
                            print(f"[skip] {name}: claimed by another run (pid {holder})", flush=True)
                            continue
                        if (out / "cell.json").is_file():
                            made = json.loads((out / "cell.json").read_text())["flags"]
                            if made != flags[variant]:
                                raise ValueError(f"{name} was made with {made}, not {flags[variant]}")
                            print(f"[skip] {name}", flush=True)
                            continue
                        print(f"[run ] {name}", flush=True)
                        entry = run_cell(out, variant, task, camera, seed, flags[variant], args)
                    s = entry["eval_success_rate"]
                    print(f"       {name}: proxy {100 * s:.0f} % ({sum(entry['cell_s'].values()):.0f} s)")
                    write_outputs(args.runs_dir, variants, args)
    result = write_outputs(args.runs_dir, variants, args)
    for key in ("table", "table_fr3", "table_floor", "cells"):
        print(result[key], end="\n\n")
    rollout_strip(args.runs_dir, variants[0], args.rollouts)


if __name__ == "__main__":
    main()
