"""How a door's or drawer's grasp is chosen once the open hand must keep clear of the parts it does not hold
(``RetargetSettings.clearance``, ``clearance_cost``), the path must not pull out of the fingers
(``withdraw_cost``) and a grasp may be turned about its jaw axis (``turns_deg``): per ``ag2manip-learn``
run, its saved proxy rollouts planned and checked on the FR3 the way ``retarget`` plans a dataset (the
preferred hold is the most common one among the successful episodes so far), with no grasp turned and no
slip replanned (``before``, the planner up to the fourteenth session) and each of ``--variants``, side by
side: ``after`` (the defaults: turned where the best hold touches, kept with the full room; a hold that
slipped replanned, ``slip_replans``), ``replan`` (slips replanned, nothing turned) and ``room`` (room priced
at 2, withdrawal at 50, turned below 2 cm: the thirteenth session's trial, whose results file called it
``after``).

Per run and variant: the retargeted success, the holds, the chosen grasp's clearance (mm, up to the
setting's 20) and its path's share out of the fingers, how many episodes changed their hold, and the time
per plan and execution check. ``--figure``: per run, the FR3 at the end of its first episode's grasp, each
way.

    MUJOCO_GL=egl .venv/bin/python benchmarks/grasp_clearance.py \\
      --runs=pt2=outputs/novel_defaults/pull_tray/seed2,ob0=outputs/novel_defaults/open_box/seed0 \\
      --output=benchmarks/results_grasp_clearance.json --figure=docs/grasp_clearance.png
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
from compare_novel import named_paths
from grasp_tilt import grasp_tile, plan_episodes, trajectories
from PIL import Image

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.retarget.planner import RetargetSettings
from lerobot_ag2manip.sim.tasks import register_task_file

TRAJECTORIES = Path("dataset/proxy_trajectories")  # a learn run's retarget stage keeps every rollout there


def hold_name(row: dict) -> str:
    """``3``, ``3f`` (turned by pi about the approach), ``3f -30deg`` (and about the jaw axis)."""
    turn = f" {row['turn_deg']:+g}deg" if row["turn_deg"] else ""
    return f"{row['grasp']}{'f' if row['flipped'] else ''}{turn}"


def summarise(rows: list[dict], before: list[dict]) -> dict:
    planned = [r for r in rows if "grasp" in r]
    holds = Counter(hold_name(r) for r in planned if r["success"])
    clearance = [r["clearance_mm"] for r in planned if r["clearance_mm"] is not None]
    return {
        "episodes": len(rows),
        "retargeted_success": round(100 * float(np.mean([r["success"] for r in rows])), 1),
        "holds": dict(holds.most_common()),
        "usual_hold_share": round(holds.most_common(1)[0][1] / sum(holds.values()), 3) if holds else None,
        "clearance_mm": {
            "median": float(np.median(clearance)) if clearance else None,
            "min": float(np.min(clearance)) if clearance else None,
        },
        "withdraw_median": float(np.median([r["withdraw"] for r in planned])) if planned else None,
        "turned": sum(bool(r["turn_deg"]) for r in planned),
        "slip_replanned": sum(bool(r["slipped"]) for r in planned),
        "hold_changed": sum(
            "grasp" not in a or "grasp" not in b or hold_name(a) != hold_name(b)
            for a, b in zip(rows, before, strict=True)
        ),
        "plan_and_check_s_median": float(np.median([r["plan_and_check_s"] for r in planned]))
        if planned
        else None,
        "failures": dict(Counter(r["reason"] for r in rows if not r["success"])),
    }


def format_table(result: dict) -> str:
    """Per run, each variant's retargeted success, holds and room against ``before``'s, as markdown."""
    names = [n for n in next(iter(result["runs"].values()))["summary"] if n != "before"]
    header = "| run | before: FR3 % (holds; room, mm median / least) |"
    header += "".join(
        f" {n}: FR3 % (holds; room) | {n}: episodes planned otherwise | {n}: turned / slips replanned |"
        for n in names
    )
    lines = [header + " plan + check, s per episode (median, " + " / ".join(["before", *names]) + ") |"]
    lines.append("|" + "---|" * (3 * len(names) + 3))

    def cell(s: dict) -> str:
        holds = ", ".join(f"{k} x{v}" for k, v in s["holds"].items()) or "-"
        room = s["clearance_mm"]
        return f"{s['retargeted_success']:g} ({holds}; {room['median']:g} / {room['min']:g})"

    def plan(row: dict) -> tuple:
        return row.get("grasp"), row.get("flipped"), row.get("turn_deg"), row["success"]

    for label, run in result["runs"].items():
        summary, rows = run["summary"], run["episodes"]
        cells = [cell(summary["before"])]
        for n in names:
            changed = sum(plan(a) != plan(b) for a, b in zip(rows["before"], rows[n], strict=True))
            cells += [cell(summary[n]), f"{changed} of {len(rows[n])}"]
            cells.append(f"{summary[n]['turned']} / {summary[n]['slip_replanned']}")
        seconds = " / ".join(f"{summary[n]['plan_and_check_s_median']:.2f}" for n in ["before", *names])
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {seconds} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", required=True, help="label=run_dir,... (ag2manip-learn output directories)")
    parser.add_argument("--episodes", type=int, default=1000, help="most successful proxy rollouts per run")
    parser.add_argument(
        "--output", type=Path, default=Path(__file__).with_name("results_grasp_clearance.json")
    )
    parser.add_argument(
        "--variants",
        type=lambda v: v.split(","),
        default=["after"],
        help="compared with before (no grasp turned or replanned): room (2/50, turned below 2 cm), replan "
        "(slips replanned, none turned), after (the defaults)",
    )
    parser.add_argument("--figure", type=Path, help="per run, its first episode's grasp each way (PNG)")
    args = parser.parse_args()
    defaults = RetargetSettings()
    known = {
        "before": replace(defaults, turns_deg=(), slip_replans=0, slipped_hold_cost=0.0),
        "room": replace(
            defaults,
            clearance_cost=2.0,
            withdraw_cost=50.0,
            turn_below=0.02,
            slip_replans=0,
            slipped_hold_cost=0.0,
        ),
        "replan": replace(defaults, turns_deg=()),
        "after": defaults,
    }
    if unknown := set(args.variants) - set(known):
        parser.error(f"--variants {sorted(unknown)}: expected some of {sorted(known)}")
    variants = {"before": known["before"]} | {name: known[name] for name in args.variants}
    result = {"machine": {"cpus": len(os.sched_getaffinity(0)), "platform": platform.platform()}}
    result["runs"], picture = {}, []
    for label, run in named_paths(
        args.runs, lambda p: (p / "summary.json").is_file(), "run_dir", "--runs"
    ).items():
        summary = json.loads((run / "summary.json").read_text())
        task = register_task_file(summary["task_file"]).name if summary.get("task_file") else summary["task"]
        episodes = trajectories(task, args.episodes, run / TRAJECTORIES)
        planned = {
            name: plan_episodes(task, episodes, settings, f"{label} {name}")
            for name, settings in variants.items()
        }
        rows = {name: r for name, (r, _) in planned.items()}
        result["runs"][label] = {
            "run": str(run),
            "task": task,
            "summary": {name: summarise(r, rows["before"]) for name, r in rows.items()},
            "episodes": rows,
        }
        for name, s in result["runs"][label]["summary"].items():
            print(f"{label} {name}: {s}")
        first = next((i for i in range(len(episodes)) if all(p[i] for _, p in planned.values())), None)
        if first is not None:
            picture.append(
                [
                    grasp_tile(
                        episodes[first], plans[first], f"{label} {name}: {hold_name(rows[name][first])}"
                    )
                    for name, (_, plans) in planned.items()
                ]
            )
    write_file(args.output, lambda p: p.write_text(json.dumps(result, indent=2)))
    write_file(args.output.with_suffix(".md"), lambda p: p.write_text(format_table(result)))
    if args.figure and picture:
        grid = np.concatenate([np.concatenate(row, axis=1) for row in picture], axis=0)
        write_file(args.figure, lambda p: Image.fromarray(grid).save(p, format="png"))


if __name__ == "__main__":
    main()
