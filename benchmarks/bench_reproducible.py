"""Is a seeded run reproducible, and what changes its course? The proxy's PPO (the stage whose result
differed between machines) trained from the same seed: twice at the defaults (one torch thread; the encoder
in fp32 where the CPU has no native bf16), once with two torch threads, once with the encoder in bf16
autocast. Each run's per-iteration mean returns and evaluation returns are compared with the first run's,
digit for digit. A run whose ``summary.json`` exists in ``--work_dir`` is read, not rerun.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_reproducible.py --work_dir=outputs/repro
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent
# name -> (extra flags, extra environment)
VARIANTS = {
    "a": ([], {}),
    "b": ([], {}),
    "c_threads2": (["--torch_threads=2"], {}),
    "d_bf16": (["--reward_precision=bf16"], {}),
}


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/repro"))
    parser.add_argument("--task", default="PushDrawer")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_reproducible.json"))
    args = parser.parse_args()
    args.work_dir.mkdir(parents=True, exist_ok=True)
    runs = {}
    for name, (flags, env) in VARIANTS.items():
        out = args.work_dir / name
        if not (out / "summary.json").is_file():
            command = [
                str(BIN / "ag2manip-train-proxy"), f"--task={args.task}", "--camera=left",
                f"--total_steps={args.steps}", "--max_minutes=100", "--eval_episodes=4",
                "--stop_success_rate=1.01", f"--output_dir={out}", "--resume=false", *flags,
            ]  # fmt: skip
            env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", **env}
            with open(args.work_dir / f"{name}.log", "w") as log:
                subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, env=env, check=True)
        summary = json.loads((out / "summary.json").read_text())
        history = json.loads((out / "history.json").read_text())
        runs[name] = {
            "flags": flags,
            "env": env,
            "reward_precision": summary.get("reward_precision"),
            "iteration_mean_returns": [row["mean_return"] for row in history],
            "eval_returns": summary["eval_returns"],
            "eval_success_rate": summary["eval_success_rate"],
        }
    first = runs["a"]
    for run in runs.values():
        run["identical_to_a"] = (
            run["iteration_mean_returns"] == first["iteration_mean_returns"]
            and run["eval_returns"] == first["eval_returns"]
        )
        run["max_abs_return_difference_to_a"] = max(
            abs(x - y)
            for x, y in zip(run["iteration_mean_returns"], first["iteration_mean_returns"], strict=True)
        )
    result = {"cpu": cpu_name(), "task": args.task, "steps": args.steps, "runs": runs}
    args.output.write_text(json.dumps(result, indent=2))
    for name, run in runs.items():
        print(name, run["identical_to_a"], run["max_abs_return_difference_to_a"], run["eval_returns"])


if __name__ == "__main__":
    main()
