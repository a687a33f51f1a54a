"""The Table II analog: task-progress consistency of encoders pre-trained on human-hand videos, evaluated on
Franka videos (an embodiment none of them saw).

1. record the human hand on all four tasks (``ag2manip-record --embodiment=hand``);
2. mask and inpaint it (``ag2manip-mask``: the agent-agnostic copy);
3. pre-train ours (TCN on the agent-agnostic copy), R3M-style (the same TCN on the raw hand videos) and VIP
   (on the raw hand videos, like the paper's VIP);
4. record FR3 expert episodes of all four tasks and measure progress consistency from all three cameras
   with ``ag2manip-progress`` (plus a randomly initialised network as the floor), on the raw FR3 videos and
   on their agent-agnostic copy (how ours is used: the reward never sees the agent); and on two more sets:
   human-hand episodes of held-out seeds (agent-agnostic) and scripted proxy rollouts rendered as the reward
   sees them (the sphere hidden). Every evaluation recording holds the object state, so each cell has its
   oracle ceiling, the moving-part rho and the Pearson correlation with ground-truth object progress;
5. ``--levers``: pre-training recipes, one change at a time, each at ``--lever_seeds`` seeds for
   ``--lever_steps`` steps, measured on the FR3 sets (mean +- std over seeds of the overall cells).

Every stage skips work whose output exists, so an interrupted run continues.

    MUJOCO_GL=egl python benchmarks/experiment_progress.py --work_dir=outputs/table2
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from lerobot_ag2manip.datasets.agent_agnostic import make_agent_agnostic
from lerobot_ag2manip.datasets.recorder import (
    dataset_features,
    finalize_recording,
    open_recording,
    record,
)
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.train import PretrainConfig, pretrain
from lerobot_ag2manip.fileio import quiet_dataset_writes, save_episode, swap_into_place
from lerobot_ag2manip.progress.consistency import GROUND_TRUTH_METRICS, plot_curves
from lerobot_ag2manip.scripts.progress import ProgressConfig
from lerobot_ag2manip.scripts.progress import run as run_progress
from lerobot_ag2manip.sim.tasks import get_task, task_names

NAMES = {
    "tcn": "Ag2Manip (ours: agent-agnostic TCN)",
    "r3m": "R3M-style (TCN on agent-visible)",
    "vip": "VIP",
}
# One change to the shipped recipe (TCN on the agent-agnostic hand data, lambda2 = 1e-5, 3 negatives) each.
LEVERS = {
    "recipe": {},
    "scene-change sampling": {"sample_from": "scene_change"},
    "lambda2=1.0": {"lambda2": 1.0},
    "2x steps": {"steps_factor": 2},
    "negatives=0": {"negatives": 0},
    "2x hand data": {"more_data": True},
}
EVAL_SETS = ("fr3", "fr3_agnostic", "hand_heldout_agnostic", "proxy")


def stage(name: str, done: bool, fn) -> float:
    if done:
        print(f"[skip] {name}")
        return 0.0
    print(f"[run ] {name}", flush=True)
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def has_object_state(root: Path) -> bool:
    info = root / "meta" / "info.json"
    return info.is_file() and "observation.environment_state" in json.loads(info.read_text())["features"]


def record_proxy_rollouts(
    task: str, episodes: int, out: Path, cameras: list[str], px: int, seed: int
) -> None:
    """Scripted proxy episodes as one LeRobotDataset per camera (``out/<camera>``): the reward camera's
    images with the sphere hidden, the sphere's position as the state, the object state."""
    from lerobot_ag2manip.proxy.env import ProxyEnv
    from lerobot_ag2manip.proxy.scripted import ScriptedProxy

    quiet_dataset_writes()
    description = get_task(task).description
    for cam in cameras:
        env = ProxyEnv(task, camera=cam, image_size=px)
        work = out.parent / f".{out.name}-{cam}.partial"
        names = env.objects.names()
        features = dataset_features([cam], px, px, ("x", "y", "z"), ("vx", "vy", "vz"), names)
        dataset = open_recording(
            work, f"local/proxy_{task}_{cam}", env.settings.control_hz, features, "proxy"
        )
        policy = ScriptedProxy()
        for ep in range(episodes):
            env.reset(seed=seed + ep)
            for _ in range(env.settings.episode_steps):
                action = policy.act(env).astype(np.float32)
                dataset.add_frame(
                    {
                        f"observation.images.{cam}": env.reward_image(),
                        "observation.state": env.sphere_position().astype(np.float32),
                        "observation.environment_state": env.objects.environment_state(env.data),
                        "action": action,
                        "task": description,
                    }
                )
                _, _, _, truncated, _ = env.step(action)
                if truncated:
                    break
            save_episode(dataset)
        finalize_recording(dataset, work)
        env.close()
        out.mkdir(parents=True, exist_ok=True)
        swap_into_place(work, out / cam)


def record_and_mask(
    work: Path, name: str, task: str, episodes: int, seed: int, embodiment: str, px: int, evaluation: bool
):
    """``work/<name>/<task>`` recorded from all cameras, its agent-agnostic copy in ``<name>_agnostic``. An
    ``evaluation`` set recorded before the object state was is recorded again."""
    raw, agnostic = work / name / task, work / f"{name}_agnostic" / task

    def done(root: Path) -> bool:
        return (root / "summary.json").is_file() and (has_object_state(root) or not evaluation)

    def mask() -> None:
        if agnostic.exists() and (agnostic / "summary.json").is_file():
            shutil.rmtree(agnostic)  # a finished copy of an older recording
        make_agent_agnostic(
            raw, agnostic, repo_id=json.loads((raw / "summary.json").read_text())["repo_id"], resume=True
        )

    timings = {
        f"record {name} {task}": stage(
            f"record {name} {task}",
            done(raw),
            lambda: record(
                task,
                episodes,
                raw,
                cameras="front,left,right",
                image_height=px,
                image_width=px,
                embodiment=embodiment,
                seed=seed,
                overwrite=True,
            ),
        )
    }
    timings[f"mask {name} {task}"] = stage(f"mask {name} {task}", done(agnostic), mask)
    return timings


def train_encoder(out: Path, datasets: str, objective: str, encoder, steps: int, batch_size: int, **kw):
    """Pre-train (or continue to ``steps``) unless ``out`` already holds an encoder trained that far."""
    summary_file = out / "summary.json"
    if summary_file.is_file() and json.loads(summary_file.read_text())["steps"] >= steps:
        return json.loads(summary_file.read_text()), 0.0
    start = time.perf_counter()
    has_checkpoint = (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir())
    summary = pretrain(
        PretrainConfig(
            datasets=datasets,
            output_dir=out,
            objective=objective,
            encoder=encoder,
            steps=steps,
            batch_size=batch_size,
            checkpoint_every=250,
            augment=True,
            resume=has_checkpoint,
            **kw,
        )
    )
    return summary, time.perf_counter() - start


def evaluate(work: Path, encoders: str, sets: tuple[str, ...], out_dir: Path, tag: str) -> dict:
    """``ag2manip-progress`` on each evaluation set of ``work`` (all tasks), cached in
    ``out_dir/progress_<tag>_<set>``."""
    tasks = task_names()
    results = {}
    for variant in sets:
        out = out_dir / f"progress_{tag}_{variant}"
        if (out / "progress.json").is_file():
            cached = json.loads((out / "progress.json").read_text())
            plot_curves(cached["clips"], out / "curves.png")  # the picture from this code, not the cache's
            results[variant] = cached["summary"]
            continue
        if variant == "proxy":
            roots = [work / "proxy" / t / cam for t in tasks for cam in ("front", "left", "right")]
        else:
            roots = [work / variant / t for t in tasks]
        results[variant] = run_progress(
            ProgressConfig(
                datasets=",".join(map(str, roots)), encoders=encoders, camera="all", output_dir=out
            )
        )["summary"]
    return results


def overall(summary: list[dict], encoder: str) -> dict:
    row = next(r for r in summary if r["encoder"] == encoder and r["task"] == "overall")
    return {"rho": row["mean"], **{m: row[f"{m}_mean"] for m in GROUND_TRUTH_METRICS}}


SET_TITLES = {
    "fr3": "FR3 expert, raw",
    "fr3_agnostic": "FR3 expert, agent-agnostic",
    "hand_heldout_agnostic": "hand, held-out seeds, agent-agnostic",
    "proxy": "proxy rollouts, as the reward sees them",
}


def overview_table(results: dict) -> str:
    """Markdown: per evaluation set and encoder, the overall (all clips) mean of every column."""
    lines = [
        "| frames | encoder | rho (a) | oracle ceiling (b) | rho / ceiling | moving-part rho (c) "
        "| Pearson (d) |",
        "|---|---|---|---|---|---|---|",
    ]
    for variant, summary in results.items():
        for row in (r for r in summary if r["task"] == "overall"):
            ceiling = row["rho_oracle_mean"]
            lines.append(
                f"| {SET_TITLES[variant]} | {row['encoder']} | {row['mean']:.3f} | {ceiling:.3f} "
                f"| {row['mean'] / ceiling:.2f} | {row['rho_moving_mean']:.3f} | {row['pearson_mean']:.3f} |"
            )
    return "\n".join(lines)


def lever_table(lever_results: dict) -> str:
    """Markdown: one row per lever, mean +- std over seeds of the overall cells on agent-agnostic FR3 frames
    (and the whole-episode rho on raw frames)."""
    metrics = ("rho", "rho_oracle", "rho_moving", "pearson")
    lines = [
        "| lever | seeds | " + " | ".join(f"agnostic {m}" for m in metrics) + " | raw rho | raw rho_moving |",
        "|---" * (len(metrics) + 4) + "|",
    ]
    columns = [("fr3_agnostic", m) for m in metrics] + [("fr3", "rho"), ("fr3", "rho_moving")]
    for lever, runs in lever_results.items():
        cells = []
        for variant, metric in columns:
            values = [run[variant][metric] for run in runs]
            cells.append(f"{np.mean(values):.3f} ± {np.std(values):.3f}")
        lines.append(f"| {lever} | {len(runs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/table2"))
    parser.add_argument("--hand_episodes", type=int, default=8)
    parser.add_argument("--fr3_episodes", type=int, default=5)
    parser.add_argument("--heldout_episodes", type=int, default=3, help="hand and proxy evaluation episodes")
    parser.add_argument("--px", type=int, default=96, help="recorded image size")
    parser.add_argument("--image_size", type=int, default=64, help="encoder input size")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--batch_size", type=int, default=16)
    parser.add_argument("--objectives", default="tcn,r3m,vip")
    parser.add_argument(
        "--train_objectives", help="train (or continue to --steps) only these; default: all of --objectives"
    )
    parser.add_argument("--levers", default="", help=f"comma-separated, of {list(LEVERS)}; '' for none")
    parser.add_argument("--lever_seeds", default="0,1,2")
    parser.add_argument("--lever_steps", type=int, default=500)
    parser.add_argument("--results", type=Path, default=Path(__file__).with_name("results_table2.json"))
    parser.add_argument(
        "--figures", type=Path, default=Path(__file__).parent.parent / "docs", help="progress and TCN curves"
    )
    args = parser.parse_args()
    work = args.work_dir
    tasks = task_names()
    timings = {}

    levers = [lever for lever in args.levers.split(",") if lever]
    unknown = set(levers) - set(LEVERS)
    if unknown:
        raise ValueError(f"--levers: unknown {sorted(unknown)}: expected some of {list(LEVERS)}")
    for task in tasks:
        # Seeds: pre-training hand 1000+, FR3 evaluation 5000+, held-out hand 9000+, more hand data 2000+.
        timings.update(record_and_mask(work, "hand", task, args.hand_episodes, 1000, "hand", args.px, False))
        timings.update(record_and_mask(work, "fr3", task, args.fr3_episodes, 5000, "fr3", args.px, True))
        timings.update(
            record_and_mask(work, "hand_heldout", task, args.heldout_episodes, 9000, "hand", args.px, True)
        )
        if any(LEVERS[lever].get("more_data") for lever in levers):
            timings.update(
                record_and_mask(work, "hand_more", task, args.hand_episodes, 2000, "hand", args.px, False)
            )
        out = work / "proxy" / task
        timings[f"proxy rollouts {task}"] = stage(
            f"proxy rollouts {task}",
            all((out / cam / "meta" / "info.json").is_file() for cam in ("front", "left", "right")),
            lambda out=out, task=task: record_proxy_rollouts(
                task, args.heldout_episodes, out, ["front", "left", "right"], args.px, 9000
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
        steps = args.steps if objective in to_train else 1
        summaries[objective], timings[f"pretrain {objective}"] = train_encoder(
            out, data[objective], objective, encoder, steps, args.batch_size
        )

    encoders = ",".join(f"{NAMES[o]}={work / 'encoders' / o / 'encoder'}" for o in args.objectives.split(","))
    results = evaluate(work, f"{encoders},random (untrained)=random:0", EVAL_SETS, work, "table2")

    lever_results = {}
    for lever in levers:
        change = dict(LEVERS[lever])
        steps = args.lever_steps * change.pop("steps_factor", 1)
        datasets = data["tcn"]
        if change.pop("more_data", False):
            datasets += "," + ",".join(str(work / "hand_more_agnostic" / t) for t in tasks)
        runs = []
        for seed in map(int, args.lever_seeds.split(",")):
            out = work / "levers" / lever.replace("=", "_").replace(" ", "_") / f"seed{seed}"
            summary, timings[f"lever {lever} seed {seed}"] = train_encoder(
                out, datasets, "tcn", encoder, steps, args.batch_size, seed=seed, **change
            )
            name = f"{lever.replace('=', ' ')} seed {seed}"  # "=" separates name and path in --encoders
            scored = evaluate(work, f"{name}={out / 'encoder'}", ("fr3", "fr3_agnostic"), out, "lever")
            runs.append(
                {
                    "seed": seed,
                    "final_loss": summary["final_loss"],
                    "wall_s": summary["wall_s"],
                    **{variant: overall(scored[variant], name) for variant in scored},
                }
            )
        lever_results[lever] = runs

    report = {
        "args": {k: str(v) for k, v in vars(args).items()},
        "summary": results,
        "pretraining": {
            o: {k: s[k] for k in ("clips", "steps", "wall_s", "steps_per_s", "final_loss", "final_alignment")}
            for o, s in summaries.items()
        },
        "levers": lever_results,
        "timings_s": timings,
    }
    args.results.write_text(json.dumps(report, indent=2))
    (work / "table2.md").write_text(overview_table(results) + "\n")
    print(overview_table(results))
    if lever_results:
        (work / "levers.md").write_text(lever_table(lever_results) + "\n")
        print(lever_table(lever_results))
    args.figures.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(
        work / "progress_table2_fr3_agnostic" / "curves.png", args.figures / "progress_curves.png"
    )
    if (work / "encoders" / "tcn" / "training.png").is_file():
        shutil.copyfile(work / "encoders" / "tcn" / "training.png", args.figures / "pretrain_tcn.png")
    print(json.dumps(report["pretraining"], indent=2))


if __name__ == "__main__":
    main()
