"""The Table III analog: few-shot imitation from 20 mixed-quality demonstrations per task, trained with
``lerobot-train`` and evaluated with ``lerobot-eval`` (LeRobot's own commands, run as subprocesses).

Variants (same data, same seeds):
  a  ag2manip_awr, weights from our agent-agnostic encoder (TCN on masked+inpainted hand videos), progress
     on the agent-agnostic copy of the demonstrations, toward the task's agent-free goal image
  b  the same network with uniform weights (plain BC)
  c  ag2manip_awr, weights from the R3M-style encoder (the same TCN on raw hand videos), progress on the
     raw demonstrations toward the goal image with the robot in it
  d  LeRobot's ACT (small, from scratch), the peer a user would pick
  e  ACT with our agent-agnostic progress through LeRobot's RA-BC weighting (``ag2manip_act``: in-tree ACT
     with per-sample losses, which RA-BC needs)

Stages skip work whose output exists (record, mask, RA-BC export, each train and eval), so an interrupted
run continues. The encoders come from ``benchmarks/experiment_progress.py``.

    MUJOCO_GL=egl python benchmarks/experiment_awr.py --work_dir=outputs/table3 \
        --encoders_dir=outputs/table2/encoders --variants=a,b,c,d,e
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
BIN = Path(sys.executable).parent
VARIANTS = {
    "a": "ag2manip_awr (ours)",
    "b": "plain BC (same network)",
    "c": "ag2manip_awr, R3M-style weights",
    "d": "ACT",
    "e": "ACT + RA-BC (our progress)",
}


def run(cmd: list[str], log: Path) -> float:
    start = time.perf_counter()
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}
    with open(log, "w") as out:
        proc = subprocess.run([str(BIN / cmd[0]), *cmd[1:]], stdout=out, stderr=subprocess.STDOUT, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed (exit {proc.returncode}); see {log}")
    return time.perf_counter() - start


def logged_effective_sample_size(log: Path) -> float | None:
    """The share of frames the AWR weights leave, (sum w)^2 / (N sum w^2), as ag2manip_awr logs it at
    start-up (None for unweighted variants)."""
    found = re.findall(r"effective sample size (\d+) %", log.read_text()) if log.is_file() else []
    return int(found[-1]) / 100 if found else None


def policy_flags(variant: str, task: str, work: Path, encoders: Path, args) -> list[str]:
    demos, agnostic = work / "demos" / task, work / "agnostic" / task
    awr = [
        "--policy.type=ag2manip_awr",
        f"--policy.backbone_path={encoders / 'tcn' / 'encoder'}",
        f"--policy.chunk_size={args.chunk}",
        f"--policy.n_action_steps={args.n_action_steps}",
        f"--policy.progress_cache_dir={work / 'progress_cache'}",
        f"--policy.awr_temperature={args.tau}",
        f"--policy.optimizer_lr={args.lr}",
    ]
    act = [
        "--policy.pretrained_backbone_weights=null",
        "--policy.dim_model=128",
        "--policy.n_heads=4",
        "--policy.dim_feedforward=512",
        "--policy.n_encoder_layers=2",
        "--policy.n_decoder_layers=1",
        f"--policy.chunk_size={args.chunk}",
        f"--policy.n_action_steps={args.n_action_steps}",
        "--policy.optimizer_lr=1e-4",
        "--policy.optimizer_lr_backbone=1e-4",
    ]
    if variant == "a":
        return [
            *awr,
            f"--policy.encoder_path={encoders / 'tcn' / 'encoder'}",
            f"--policy.progress_root={agnostic}",
            f"--policy.goal_image={demos / 'goal_images' / 'front_agent_hidden.png'}",
        ]
    if variant == "b":
        return [*awr, "--policy.weighting=uniform"]
    if variant == "c":
        return [
            *awr,
            f"--policy.encoder_path={encoders / 'r3m' / 'encoder'}",
            f"--policy.goal_image={demos / 'goal_images' / 'front_agent.png'}",
        ]
    if variant == "d":
        return ["--policy.type=act", *act]
    if variant == "e":
        return [
            "--policy.type=ag2manip_act",
            *act,
            "--sample_weighting.type=rabc",
            f"--sample_weighting.progress_path={work / 'rabc' / task / 'sarm_progress.parquet'}",
        ]
    raise ValueError(f"unknown variant {variant!r}: expected one of {sorted(VARIANTS)}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/table3"))
    parser.add_argument("--encoders_dir", type=Path, default=Path("outputs/table2/encoders"))
    parser.add_argument("--tasks", default="PushDrawer,CloseCabinet,PickBag,MoveBasket")
    parser.add_argument("--variants", default="a,b,c,d,e")
    parser.add_argument("--episodes", type=int, default=20, help="demonstrations per task")
    parser.add_argument("--suboptimal_fraction", type=float, default=0.5)
    parser.add_argument("--px", type=int, default=96)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--batch_size", type=int, default=32)
    parser.add_argument(
        "--act_batch_size", type=int, default=8, help="ACT trains its ResNet-18: 4x fewer samples per step"
    )
    parser.add_argument("--chunk", type=int, default=10)
    parser.add_argument("--n_action_steps", type=int, default=5)
    parser.add_argument("--tau", type=float, default=30.0)
    parser.add_argument("--lr", type=float, default=1e-3, help="ag2manip_awr's learning rate")
    parser.add_argument("--eval_episodes", type=int, default=50)
    parser.add_argument("--eval_batch", type=int, default=10)
    parser.add_argument("--eval_seed", type=int, default=100_000, help="disjoint from the demos' seeds")
    parser.add_argument(
        "--demo_seed", type=int, default=1000, help="episode i of the recorded demonstrations uses seed + i"
    )
    parser.add_argument("--train_seed", type=int, default=1000, help="lerobot-train's --seed (not the data)")
    parser.add_argument("--tag", default="", help="suffix of the run names, for sweeps (e.g. _tau5)")
    parser.add_argument("--extra_flags", default="", help="more lerobot-train flags, space-separated")
    parser.add_argument("--results", type=Path, default=Path(__file__).with_name("results_table3.json"))
    parser.add_argument("--figures", type=Path, default=Path(__file__).parent.parent / "docs")
    args = parser.parse_args()
    work, encoders = args.work_dir, args.encoders_dir
    tasks, variants = args.tasks.split(","), args.variants.split(",")
    logs = work / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    results = json.loads(args.results.read_text()) if args.results.is_file() else {"runs": {}}
    results["settings"] = {k: str(v) for k, v in vars(args).items()}

    px = str(args.px)
    for task in tasks:
        demos = work / "demos" / task
        recorded_with = demos / "demo_seed.txt"
        if recorded_with.is_file() and recorded_with.read_text() != str(args.demo_seed):
            raise SystemExit(
                f"{demos} was recorded with --demo_seed={recorded_with.read_text()}, not {args.demo_seed}: "
                "use another --work_dir for other demonstrations"
            )
        if not (demos / "meta" / "info.json").is_file():
            print(f"[run ] record {task}", flush=True)
            run(
                [
                    "ag2manip-record", f"--task={task}", f"--episodes={args.episodes}",
                    f"--output_dir={demos}", "--cameras=front", f"--image_height={px}", f"--image_width={px}",
                    "--suboptimal=all",
                    f"--suboptimal_fraction={args.suboptimal_fraction}", f"--seed={args.demo_seed}",
                ],
                logs / f"record_{task}.log",
            )  # fmt: skip
            recorded_with.write_text(str(args.demo_seed))
        if not (work / "agnostic" / task / "meta" / "info.json").is_file():
            print(f"[run ] mask {task}", flush=True)
            run(
                ["ag2manip-mask", f"--input_root={demos}", f"--output_dir={work / 'agnostic' / task}"],
                logs / f"mask_{task}.log",
            )
        rabc = work / "rabc" / task / "sarm_progress.parquet"
        if "e" in variants and not rabc.is_file():
            print(f"[run ] RA-BC progress export {task}", flush=True)
            run(
                [
                    "ag2manip-annotate", f"--dataset_root={work / 'agnostic' / task}",
                    f"--encoder_path={encoders / 'tcn' / 'encoder'}", "--camera=front",
                    f"--goal_image={demos / 'goal_images' / 'front_agent_hidden.png'}", f"--output={rabc}",
                ],
                logs / f"annotate_{task}.log",
            )  # fmt: skip

        for variant in variants:
            name = f"{task}/{variant}{args.tag}"
            out = work / "runs" / task / f"{variant}{args.tag}"
            if name in results["runs"] and (out / "eval" / "eval_info.json").is_file():
                print(f"[skip] {name}")
                continue
            print(f"[run ] train {name}", flush=True)
            if (out / "train").exists():
                subprocess.run(["rm", "-rf", str(out / "train")], check=True)
            out.mkdir(parents=True, exist_ok=True)
            batch_size = args.act_batch_size if variant in "de" else args.batch_size
            train_s = run(
                [
                    "lerobot-train", f"--dataset.repo_id=local/{task}", f"--dataset.root={demos}",
                    *policy_flags(variant, task, work, encoders, args), *args.extra_flags.split(),
                    "--policy.push_to_hub=false",
                    "--policy.device=cpu", f"--steps={args.steps}", f"--batch_size={batch_size}",
                    f"--save_freq={args.steps}", "--log_freq=100", "--num_workers=2",
                    f"--seed={args.train_seed}", "--wandb.enable=false", f"--output_dir={out / 'train'}",
                ],
                logs / f"train_{task}_{variant}{args.tag}.log",
            )  # fmt: skip
            print(f"[run ] eval {name}", flush=True)
            checkpoint = out / "train" / "checkpoints" / "last" / "pretrained_model"
            eval_s = run(
                [
                    "lerobot-eval", f"--policy.path={checkpoint}",
                    "--env.type=ag2manip", f"--env.task={task}", "--env.camera=front",
                    f"--env.observation_height={px}", f"--env.observation_width={px}",
                    f"--eval.n_episodes={args.eval_episodes}", f"--eval.batch_size={args.eval_batch}",
                    f"--seed={args.eval_seed}", "--policy.device=cpu", f"--output_dir={out / 'eval'}",
                ],
                logs / f"eval_{task}_{variant}{args.tag}.log",
            )  # fmt: skip
            info = json.loads((out / "eval" / "eval_info.json").read_text())["overall"]
            results["runs"][name] = {
                "task": task,
                "variant": variant,
                "tag": args.tag,
                "tau": args.tau,
                "extra_flags": args.extra_flags,
                "label": VARIANTS[variant],
                "success": info["pc_success"],
                "n_episodes": info["n_episodes"],
                "train_s": round(train_s, 1),
                "steps": args.steps,
                "batch_size": batch_size,
                "demo_seed": args.demo_seed,
                "train_seed": args.train_seed,
                "effective_sample_size": logged_effective_sample_size(
                    logs / f"train_{task}_{variant}{args.tag}.log"
                ),
                "eval_s": round(eval_s, 1),
            }
            print(f"       {name}: {info['pc_success']:.0f} % success ({train_s:.0f} s train)", flush=True)
            args.results.write_text(json.dumps(results, indent=2))
    all_tasks = list(dict.fromkeys(r["task"] for r in results["runs"].values()))
    print(format_table(results, all_tasks))
    plot_results(results, all_tasks, args.figures / "table3.png")
    plot_weights(work, tasks[0], args.tau, args.chunk, args.figures / "awr_weights.png")


def plot_results(results: dict, tasks: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = results["runs"]
    names = list(dict.fromkeys(k.split("/", 1)[1] for k in runs))
    fig, ax = plt.subplots(figsize=(2 + 1.6 * len(tasks), 3.2))
    width = 0.8 / max(len(names), 1)
    for i, name in enumerate(names):
        values = [runs.get(f"{t}/{name}", {}).get("success", float("nan")) for t in tasks]
        label = VARIANTS.get(name[0], name) + (f" {name[1:]}" if len(name) > 1 else "")
        ax.bar([j + i * width for j in range(len(tasks))], values, width, label=f"({name[0]}) {label}")
    ax.set_xticks([j + 0.4 - width / 2 for j in range(len(tasks))], tasks)
    ax.set_ylabel("lerobot-eval success (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1, 1))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_weights(work: Path, task: str, tau: float, chunk: int, path: Path) -> None:
    """Progress and AWR weight along every demonstration of ``task`` (the cached table of variant a)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from lerobot_ag2manip.datasets.progress_annotation import progress_advantage
    from lerobot_ag2manip.policies.ag2manip_awr.modeling_ag2manip_awr import awr_weights

    tables = sorted((work / "progress_cache").glob(f"{task}-*.parquet"), key=lambda p: p.stat().st_mtime)
    summary = json.loads((work / "demos" / task / "summary.json").read_text())
    if not tables:
        return
    table = progress_advantage(pd.read_parquet(tables[0]), chunk)
    degraded = {r["episode"] for r in summary["episode_records"] if r["suboptimal"]}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    for episode, frames in table.groupby("episode_index"):
        color = "tab:red" if episode in degraded else "tab:blue"
        top.plot(frames.frame_index, frames.progress, color=color, alpha=0.5, lw=1)
        weights = awr_weights(frames.advantage.to_numpy(), tau, 20.0)
        bottom.plot(frames.frame_index, weights, color=color, alpha=0.4, lw=1)
    top.set_ylabel("progress p_t")
    top.set_title(f"{task}: expert (blue) and degraded (red) demonstrations")
    bottom.set_ylabel(f"AWR weight (tau={tau:g})")
    bottom.set_yscale("log")
    bottom.set_xlabel("frame")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def format_table(results: dict, tasks: list[str]) -> str:
    runs = results["runs"]
    present = [v for v in VARIANTS if any(f"{t}/{v}" in runs for t in tasks)]
    lines = ["| variant | " + " | ".join(tasks) + " | mean |", "|---" * (len(tasks) + 2) + "|"]
    for v in present:
        cells = [runs.get(f"{t}/{v}", {}).get("success") for t in tasks]
        done = [c for c in cells if c is not None]
        mean = f"{sum(done) / len(done):.0f} %" if done else "—"
        shown = " | ".join("—" if c is None else f"{c:.0f} %" for c in cells)
        lines.append(f"| ({v}) {VARIANTS[v]} | {shown} | {mean} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
