"""The Table II analog: task-progress consistency of encoders pre-trained on human-hand videos, evaluated on
Franka videos (an embodiment none of them saw).

1. record the human hand on all four tasks (``ag2manip-record --embodiment=hand``);
2. mask and inpaint it (``ag2manip-mask``: the agent-agnostic copy);
3. pre-train ours (TCN on the agent-agnostic copy), R3M-style (the same TCN on the raw hand videos) and VIP
   (on the raw hand videos, like the paper's VIP);
4. record FR3 expert episodes of all four tasks and measure progress consistency from all three cameras
   with ``ag2manip-progress`` (plus a randomly initialised network as the floor), on the raw FR3 videos and
   on their agent-agnostic copy (how ours is used: the reward never sees the agent).

Every stage skips work whose output exists, so an interrupted run continues.

    MUJOCO_GL=egl python benchmarks/experiment_progress.py --work_dir=outputs/table2
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from lerobot_ag2manip.datasets.agent_agnostic import make_agent_agnostic  # noqa: E402
from lerobot_ag2manip.datasets.recorder import record  # noqa: E402
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig  # noqa: E402
from lerobot_ag2manip.encoder.train import PretrainConfig, pretrain  # noqa: E402
from lerobot_ag2manip.scripts.progress import ProgressConfig  # noqa: E402
from lerobot_ag2manip.scripts.progress import run as run_progress  # noqa: E402
from lerobot_ag2manip.sim.tasks import task_names  # noqa: E402


def stage(name: str, done: bool, fn) -> float:
    if done:
        print(f"[skip] {name}")
        return 0.0
    print(f"[run ] {name}", flush=True)
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/table2"))
    parser.add_argument("--hand_episodes", type=int, default=8)
    parser.add_argument("--fr3_episodes", type=int, default=5)
    parser.add_argument("--px", type=int, default=96, help="recorded image size")
    parser.add_argument("--image_size", type=int, default=64, help="encoder input size")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--batch_size", type=int, default=16)
    parser.add_argument("--objectives", default="tcn,r3m,vip")
    parser.add_argument(
        "--train_objectives", help="train (or continue to --steps) only these; default: all of --objectives"
    )
    parser.add_argument("--results", type=Path, default=Path(__file__).with_name("results_table2.json"))
    parser.add_argument(
        "--figures", type=Path, default=Path(__file__).parent.parent / "docs", help="progress and TCN curves"
    )
    args = parser.parse_args()
    work = args.work_dir
    tasks = task_names()
    cams = "front,left,right"
    timings = {}

    # (embodiment, episodes, seed): each recorded into <embodiment>/, then masked into <embodiment>_agnostic/
    recordings = (("hand", args.hand_episodes, 1000), ("fr3", args.fr3_episodes, 5000))
    for task in tasks:
        for embodiment, episodes, seed in recordings:
            raw, agnostic = work / embodiment / task, work / f"{embodiment}_agnostic" / task
            timings[f"record {embodiment} {task}"] = stage(
                f"record {embodiment} {task}",
                (raw / "summary.json").is_file(),
                lambda raw=raw, task=task, embodiment=embodiment, episodes=episodes, seed=seed: record(
                    task,
                    episodes,
                    raw,
                    cameras=cams,
                    image_height=args.px,
                    image_width=args.px,
                    embodiment=embodiment,
                    seed=seed,
                    overwrite=True,
                ),
            )
            timings[f"mask {embodiment} {task}"] = stage(
                f"mask {embodiment} {task}",
                (agnostic / "summary.json").is_file(),
                lambda raw=raw, agnostic=agnostic: make_agent_agnostic(
                    raw,
                    agnostic,
                    repo_id=json.loads((raw / "summary.json").read_text())["repo_id"],
                    resume=True,
                ),
            )

    encoder = EncoderConfig(image_size=args.image_size)
    data = {
        "tcn": ",".join(str(work / "hand_agnostic" / t) for t in tasks),
        "r3m": ",".join(str(work / "hand" / t) for t in tasks),
        "vip": ",".join(str(work / "hand" / t) for t in tasks),
    }
    summaries = {}
    to_train = (args.train_objectives or args.objectives).split(",")
    for objective in args.objectives.split(","):
        out = work / "encoders" / objective
        trained = (out / "summary.json").is_file()
        steps_done = json.loads((out / "summary.json").read_text())["steps"] if trained else 0

        def train(objective=objective, out=out):
            has_checkpoint = (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir())
            summaries[objective] = pretrain(
                PretrainConfig(
                    datasets=data[objective],
                    output_dir=out,
                    objective=objective,
                    encoder=encoder,
                    steps=args.steps,
                    batch_size=args.batch_size,
                    checkpoint_every=250,
                    augment=True,
                    resume=has_checkpoint,
                )
            )

        timings[f"pretrain {objective}"] = stage(
            f"pretrain {objective}",
            trained and (steps_done >= args.steps or objective not in to_train),
            train,
        )
        summaries[objective] = json.loads((out / "summary.json").read_text())

    names = {
        "tcn": "Ag2Manip (ours: agent-agnostic TCN)",
        "r3m": "R3M-style (TCN on agent-visible)",
        "vip": "VIP",
    }
    encoders = ",".join(f"{names[o]}={work / 'encoders' / o / 'encoder'}" for o in args.objectives.split(","))
    results = {
        variant: run_progress(
            ProgressConfig(
                datasets=",".join(str(work / variant / t) for t in tasks),
                encoders=f"{encoders},random (untrained)=random:0",
                camera="all",
                output_dir=work / f"progress_{variant}",
            )
        )
        for variant in ("fr3", "fr3_agnostic")
    }
    report = {
        "args": {k: str(v) for k, v in vars(args).items()},
        "summary": {variant: r["summary"] for variant, r in results.items()},
        "pretraining": {
            o: {k: s[k] for k in ("clips", "steps", "wall_s", "steps_per_s", "final_loss", "final_alignment")}
            for o, s in summaries.items()
        },
        "timings_s": timings,
    }
    args.results.write_text(json.dumps(report, indent=2))
    args.figures.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(work / "progress_fr3_agnostic" / "curves.png", args.figures / "progress_curves.png")
    if (work / "encoders" / "tcn" / "training.png").is_file():
        shutil.copyfile(work / "encoders" / "tcn" / "training.png", args.figures / "pretrain_tcn.png")
    print(json.dumps(report["pretraining"], indent=2))


if __name__ == "__main__":
    main()
