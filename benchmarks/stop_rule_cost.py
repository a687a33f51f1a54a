"""What the proxy's stop rule costs: from ``ag2manip-learn`` runs past their proxy stage, where PPO stopped
under the rule (a training success at ``stop_success_rate`` triggers the deterministic evaluation, and only
one at ``confirm_success_rate`` stops it), against where one lucky iteration would have stopped it (the old
rule: the first iteration at ``stop_success_rate``), with the training, evaluation and rollout success side
by side. Reads each run's ``proxy/history.json``; trains nothing.

    .venv/bin/python benchmarks/stop_rule_cost.py --runs=outputs/levers_tasks/learn_CloseCabinet,... \
        --output=benchmarks/results_stop_rule.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def cost(run: Path) -> dict:
    history = json.loads((run / "proxy" / "history.json").read_text())
    state = json.loads((run / "state" / "proxy.json").read_text())
    settings, result = state["settings"], state["result"]
    retarget = run / "state" / "retarget.json"  # its result is there once the stage is done
    retargeted = json.loads(retarget.read_text()).get("result", {}) if retarget.is_file() else {}
    lucky = next((r for r in history if r["success_rate"] >= settings["stop_success_rate"]), None)
    final, checks = history[-1], [r for r in history if "eval_success_rate" in r]
    return {
        "run": str(run),
        "task": json.loads((run / "proxy" / "summary.json").read_text())["task"],
        "stopped_by": result["stopped_by"],
        "steps": final["steps"],
        "train_wall_s": final["wall_s"],
        "old_rule_steps": None if lucky is None else lucky["steps"],
        "old_rule_wall_s": None if lucky is None else lucky["wall_s"],
        "extra_steps": None if lucky is None else final["steps"] - lucky["steps"],
        "checks": [
            {"iteration": r["iteration"], "training": r["success_rate"], "eval": r["eval_success_rate"]}
            for r in checks
        ],  # fmt: skip
        "training_success_at_stop": final["success_rate"],
        "eval_success": result["eval_success_rate"],
        "rollout_success": retargeted.get("proxy_success_rate"),
    }


def table(rows: list[dict]) -> str:
    def pc(value):
        return "—" if value is None else f"{100 * value:.0f} %"

    lines = [
        "| task | stopped by | steps (train s) | one lucky iteration would stop at | extra steps | checks "
        "(iteration: training / eval) | eval | rollouts |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        checks = (
            "; ".join(f"{c['iteration']}: {pc(c['training'])} / {pc(c['eval'])}" for c in r["checks"]) or "—"
        )
        old = (
            "never"
            if r["old_rule_steps"] is None
            else f"{r['old_rule_steps']:,} ({r['old_rule_wall_s']:.0f} s)"
        )
        extra = "—" if r["extra_steps"] is None else f"{r['extra_steps']:,}"
        lines.append(
            f"| {r['task']} | {r['stopped_by']} | {r['steps']:,} ({r['train_wall_s']:.0f} s) | {old} | "
            f"{extra} | {checks} | {pc(r['eval_success'])} | {pc(r['rollout_success'])} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", required=True, help="comma-separated ag2manip-learn output directories")
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_stop_rule.json"))
    args = parser.parse_args()
    rows = [cost(Path(run)) for run in args.runs.split(",")]
    args.output.write_text(json.dumps({"runs": rows}, indent=2))
    args.output.with_suffix(".md").write_text(table(rows) + "\n")
    print(table(rows))


if __name__ == "__main__":
    main()
