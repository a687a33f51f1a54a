"""What the policy needs: ``ag2manip-learn``'s policy stage under levers (demonstrations, what it sees, how it
acts, the weighting), each cell trained by ``lerobot-train`` and evaluated by ``lerobot-eval`` with every
failed episode's cause, at one or more training seeds.

Data per task: ``ag2manip-learn --task=<Task> --episodes=<max> --stop_after=mask`` (the product's own
command: proxy skill from the rendered goal image, retargeted FR3 episodes, their agent-agnostic copy). A
cell with N demonstrations trains on the first N episodes (a copy made once with LeRobot's
``delete_episodes``), which are the episodes ``ag2manip-learn --episodes=N`` keeps: retargeting attempt i
always uses the same reset seed.

A lever is a name in ``LEVERS`` (``PolicyStageSettings`` fields, ``--policy.*`` flags and the number of
demonstrations on top of ``ag2manip-learn``'s defaults); ``a+b`` combines levers (later ones win). Every cell
(task / lever / training seed) writes ``runs/<task>/<lever>/<seed>/cell.json`` and is skipped when that
exists; a cell is claimed (a lock on ``<cell>.lock``) while it runs, so several runs may share a work
directory (the kernel drops a killed run's lock: the next run takes its cell up). ``--results`` is merged and
rewritten after every cell, with the markdown tables and the picture of success against the number of
demonstrations.

    MUJOCO_GL=egl .venv/bin/python benchmarks/experiment_policy.py --work_dir=outputs/levers \\
        --tasks=PushDrawer,PickBag --levers=default,demos50,demos100,demos200 --seeds=1000
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

from lerobot_ag2manip.datasets.edit import without_environment_state
from lerobot_ag2manip.fileio import advisory_lock, write_file
from lerobot_ag2manip.learn.commands import (
    EPISODES_DIR,
    policy_eval_args,
    policy_torch_threads,
    policy_train_args,
)
from lerobot_ag2manip.learn.config import EvalStageSettings, LearnConfig, PolicyStageSettings
from lerobot_ag2manip.learn.lerobot_jobs import (
    EVAL_MODULE,
    TRAIN_MODULE,
    child_env,
    run_command,
    run_module,
)
from lerobot_ag2manip.learn.pipeline import failure_causes
from lerobot_ag2manip.sim.diagnosis import CAUSES, describe_counts

BIN = Path(sys.executable).parent
DEFAULT_EPISODES = LearnConfig.episodes  # ag2manip-learn's --episodes (40 since 2026-12-24)
# the levers of the demonstrations picture
DEMO_LEVERS = ("default", "demos20", "demos40", "demos50", "demos100", "demos200")
# name -> {"episodes": N, "policy": PolicyStageSettings fields, "flags": --policy.* flags}
LEVERS = {
    "default": {},
    "demos20": {"episodes": 20},  # the default before 2026-12-24 (the "default" cells until then)
    "demos40": {"episodes": 40},
    "demos50": {"episodes": 50},
    "demos100": {"episodes": 100},
    "demos200": {"episodes": 200},
    "steps1500": {"policy": {"steps": 1500}},
    "steps6000": {"policy": {"steps": 6000}},
    "steps10000": {"policy": {"steps": 10000}},
    "uniform": {"policy": {"weighting": "uniform"}},  # ag2manip-learn's default since 2026-12-24
    "awr": {"policy": {"weighting": "awr"}},  # the progress weights: the default before
    "runmax": {"policy": {"weighting": "awr", "advantage_progress": "running_max"}},
    "spatial_softmax": {"flags": {"image_pooling": "spatial_softmax"}},
    "flatten": {"flags": {"image_pooling": "flatten"}},
    "flatten96": {"flags": {"image_pooling": "flatten", "encoder_image_size": 96}},
    "shift4": {"flags": {"random_shift": 4}},
    "finetune": {"flags": {"freeze_backbone": "false"}},
    "scratch": {"flags": {"vision_backbone": "resnet18", "freeze_backbone": "false"}},
    "encoder96": {"flags": {"encoder_image_size": 96}},
    "absolute": {"flags": {"relative_actions": "false"}},
    "absgrip": {"policy": {"absolute_action_dims": [-1]}},  # the gripper absolute: the default since 12-24
    "relgrip": {"policy": {"absolute_action_dims": []}},  # every dimension relative, the default before
    "statenoise": {"flags": {"state_noise": 0.2}},  # ag2manip-learn's default since 2026-12-17
    "nonoise": {"flags": {"state_noise": 0.0}},  # the default before (the "default" cells of earlier rounds)
    "statenoise5": {"flags": {"state_noise": 0.5}},
    "cosine": {"policy": {"lr_schedule": "cosine"}},  # ag2manip-learn's default since 2026-12-20
    "constant": {"policy": {"lr_schedule": "constant"}},  # the default before (earlier "default" cells)
    # The ceiling: the objects' true state beside the images (perfect perception on the same data)
    "object_state": {"flags": {"use_object_state": "true"}},
    "chunk20": {"policy": {"chunk_size": 20, "n_action_steps": 10}},
    "act_steps2": {"policy": {"n_action_steps": 2}},
    "act_steps10": {"policy": {"n_action_steps": 10}},  # ag2manip-learn's default since 2026-12-21
    "act_steps5": {"policy": {"n_action_steps": 5}},  # the default before (the "cosine" cells until then)
    # LeRobot's own policies on the same demonstrations (batch 8: they train their ResNet-18)
    "peer_act": {"peer": "act", "policy": {"batch_size": 8}},
    "peer_diffusion": {"peer": "diffusion", "policy": {"batch_size": 8}},
}
# The package each peer's lerobot-train needs beyond ours, and where it comes from.
PEER_PACKAGES = {"diffusion": ("diffusers", "pip install -e '.[peers]'")}


def lever(name: str) -> dict:
    """The combined settings of ``a+b+...``."""
    out: dict = {"episodes": DEFAULT_EPISODES, "policy": {}, "flags": {}, "peer": None}
    for part in name.split("+"):
        if part not in LEVERS:
            raise SystemExit(
                f"--levers: unknown lever {part!r}: expected one of {list(LEVERS)} (joined by +)"
            )
        spec = LEVERS[part]
        out["episodes"] = spec.get("episodes", out["episodes"])
        out["policy"] = {**out["policy"], **spec.get("policy", {})}
        out["flags"] = {**out["flags"], **spec.get("flags", {})}
        out["peer"] = spec.get("peer", out["peer"])
    package, install = PEER_PACKAGES.get(out["peer"], (None, None))
    if package and importlib.util.find_spec(package) is None:
        raise SystemExit(
            f"--levers: {name!r} trains LeRobot's {out['peer']} policy, which needs {package}: {install}"
        )
    return out


def run(module: str, args: list[str], log: Path, threads: int | None = None) -> float:
    start = time.perf_counter()
    env = child_env(None if threads is None else {"OMP_NUM_THREADS": str(threads)})
    run_module(module, args, log, env=env)
    return time.perf_counter() - start


def prepare(work: Path, task: str, episodes: int, logs: Path, flags: list[str]) -> Path:
    """The task's retargeted dataset and agent-agnostic copy, by ``ag2manip-learn --stop_after=mask``."""
    out = work / f"learn_{task}"
    state = out / "state" / "mask.json"
    done = state.is_file() and json.loads(state.read_text())["status"] == "done"
    if not (done and (out / "summary.json").is_file()):  # a rerun of finished stages only writes the summary
        print(f"[run ] ag2manip-learn {task} --episodes={episodes} --stop_after=mask", flush=True)
        command = [
            str(BIN / "ag2manip-learn"), f"--task={task}", f"--episodes={episodes}",
            f"--max_attempts={2 * episodes}", "--stop_after=mask", f"--output_dir={out}", *flags,
        ]  # fmt: skip
        run_command(command, logs / f"learn_{task}.log")
    return out


def subset(learn: Path, work: Path, task: str, episodes: int) -> tuple[Path, Path, str]:
    """(dataset, agnostic copy, repo id) holding the first ``episodes`` episodes."""
    from lerobot_ag2manip.datasets.edit import first_episodes

    total = json.loads((learn / "dataset" / "meta" / "info.json").read_text())["total_episodes"]
    repo_id = json.loads((learn / "state" / "retarget.json").read_text())["result"]["repo_id"]
    if episodes > total:
        raise SystemExit(f"{task}: {episodes} demonstrations asked for, the dataset has {total}")
    if episodes == total:
        return learn / "dataset", learn / "dataset_agnostic", repo_id
    out = work / "subsets" / task / str(episodes)
    # LeRobot's dataset tools draw a bar per file; this log has a line per cell.
    os.environ["TQDM_DISABLE"] = "1"
    try:
        for name in ("dataset", "dataset_agnostic"):
            first_episodes(learn / name, out / name, episodes, repo_id)
    finally:
        del os.environ["TQDM_DISABLE"]
    return out / "dataset", out / "dataset_agnostic", repo_id


def peer_train_args(
    peer: str, dataset: Path, repo_id: str, policy: PolicyStageSettings, out: Path
) -> list[str]:
    """``lerobot-train`` of LeRobot's own ACT or Diffusion Policy on the same demonstrations (a copy without
    the simulator's object state), from scratch (no network for ImageNet weights), sized for 2 CPU cores."""
    shapes = {
        "act": [
            "--policy.type=act", "--policy.dim_model=128", "--policy.n_heads=4",
            "--policy.dim_feedforward=512", "--policy.n_encoder_layers=2", "--policy.n_decoder_layers=1",
            "--policy.optimizer_lr=1e-4", "--policy.optimizer_lr_backbone=1e-4",
            f"--policy.chunk_size={policy.chunk_size}", f"--policy.n_action_steps={policy.n_action_steps}",
        ],
        "diffusion": [
            "--policy.type=diffusion", "--policy.down_dims=[64,128,256]", "--policy.horizon=16",
            "--policy.n_action_steps=8", "--policy.n_obs_steps=2", "--policy.noise_scheduler_type=DDIM",
            "--policy.num_inference_steps=10", "--policy.use_group_norm=true", "--policy.crop_shape=[84,84]",
        ],
    }  # fmt: skip
    return [
        f"--dataset.repo_id={repo_id}", f"--dataset.root={dataset}", *shapes[peer],
        "--policy.pretrained_backbone_weights=null", "--policy.push_to_hub=false", "--policy.device=cpu",
        f"--steps={policy.steps}", f"--batch_size={policy.batch_size}", f"--save_freq={policy.steps}",
        "--log_freq=100", f"--num_workers={policy.num_workers}", f"--seed={policy.seed}",
        "--wandb.enable=false", f"--output_dir={out}",
    ]  # fmt: skip


def _awr_train_args(policy, dataset, agnostic, camera, repo_id, encoder, learn, work, out, name):
    args = policy_train_args(
        policy,
        dataset=dataset,
        repo_id=repo_id,
        encoder=encoder,
        progress_root=agnostic,
        progress_camera=camera,
        goal_image=learn / "goal" / "policy.png",
        device="cpu",
        output_dir=out / "train",
        job_name=f"levers_{name}",
        log_freq=100,
    )
    # Progress tables are computed once per dataset and shared by the cells (seeds, levers) that use it.
    args.append(f"--policy.progress_cache_dir={work / 'progress_cache'}")
    return args, policy_torch_threads(policy)


def run_cell(
    work: Path, learn: Path, task: str, name: str, seed: int, ev: EvalStageSettings, logs: Path
) -> dict:
    settings = lever(name)
    dataset, agnostic, repo_id = subset(learn, work, task, settings["episodes"])
    out = work / "runs" / task / name / str(seed)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    policy = replace(PolicyStageSettings(), seed=seed, **settings["policy"])
    flags = " ".join(f"--policy.{k}={v}" for k, v in settings["flags"].items())
    policy = replace(
        policy, extra_args=" ".join(filter(None, [policy.extra_args, flags])), save_freq=policy.steps
    )
    summary = json.loads((learn / "summary.json").read_text())  # the data run's encoder, camera and size
    encoder = Path(summary["encoder"]["path"])
    if settings["peer"]:
        plain = without_environment_state(dataset, dataset.parent / f"{dataset.name}_no_env_state", repo_id)
        train_args, threads = peer_train_args(settings["peer"], plain, repo_id, policy, out / "train"), None
    else:
        train_args, threads = _awr_train_args(
            policy, dataset, agnostic, summary["camera"], repo_id, encoder, learn, work, out, name
        )
    tag = f"{task}_{name}_{seed}"
    print(f"[run ] train {task}/{name}/{seed}", flush=True)
    train_s = run(TRAIN_MODULE, train_args, logs / f"train_{tag}.log", threads)
    eval_args = policy_eval_args(
        out / "train" / "checkpoints" / "last" / "pretrained_model",
        task=task,
        task_file=None,
        cameras=summary.get("policy_cameras", [summary["camera"]]),  # older runs: the one camera
        image_size=summary["config"]["image_size"],
        ev=ev,
        device="cpu",
        output_dir=out / "eval",
        job_name=f"levers_{task}_{name}",
    )
    print(f"[run ] eval {task}/{name}/{seed}", flush=True)
    eval_s = run(EVAL_MODULE, eval_args, logs / f"eval_{tag}.log")
    eval_info = json.loads((out / "eval" / "eval_info.json").read_text())
    entry = {
        "task": task,
        "lever": name,
        "train_seed": seed,
        "episodes": settings["episodes"],
        "policy": {k: v for k, v in vars(policy).items() if k != "save_freq"},
        "success": eval_info["overall"]["pc_success"],
        "n_episodes": eval_info["overall"]["n_episodes"],
        "eval_seed": ev.seed,
        "failures": failure_causes(out / "eval" / EPISODES_DIR, eval_info, ev.seed),
        "train_s": round(train_s, 1),
        "eval_s": round(eval_s, 1),
    }
    write_file(out / "cell.json", lambda tmp: tmp.write_text(json.dumps(entry, indent=2)))
    return entry


def summarize(runs: dict) -> dict:
    """task / lever -> mean, std and the seeds' successes, the failure causes summed over seeds."""
    groups: dict[tuple, list] = {}
    for entry in runs.values():
        groups.setdefault((entry["task"], entry["lever"]), []).append(entry)
    out = {}
    for (task, name), members in sorted(groups.items()):
        success = [m["success"] for m in members]
        drops = sum((Counter(m["failures"].get("dropped_by", {})) for m in members), start=Counter())
        out[f"{task}/{name}"] = {
            "task": task,
            "lever": name,
            "episodes": members[0]["episodes"],
            "mean": float(np.mean(success)),
            "std": float(np.std(success)),
            "seeds": [m["train_seed"] for m in members],
            "success": success,
            "causes": {c: sum(m["failures"]["causes"][c] for m in members) for c in CAUSES},
            "dropped_by": dict(drops),
            "eval_episodes": sum(m["n_episodes"] for m in members),
            "wall_s": float(np.mean([m["train_s"] + m["eval_s"] for m in members])),
        }
    return out


def format_table(summary: dict) -> str:
    lines = [
        "| task | lever | demos | success % (mean ± std) | seeds | per seed | failed episodes by cause "
        "(all seeds) | wall s per cell |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in summary.values():
        how = s.get("dropped_by")
        causes = (
            ", ".join(
                f"{c.replace('_', ' ')} {n}"
                + (f" ({describe_counts(how)})" if c == "dropped" and how else "")
                for c, n in s["causes"].items()
                if n
            )
            or "none"
        )
        per_seed = " / ".join(f"{v:.0f}" for v in s["success"])
        lines.append(
            f"| {s['task']} | {s['lever']} | {s['episodes']} | {s['mean']:.1f} ± {s['std']:.1f} | "
            f"{len(s['seeds'])} | {per_seed} | {causes} | {s['wall_s']:.0f} |"
        )
    return "\n".join(lines)


def plot_demos(summary: dict, path: Path) -> None:
    """Success against the number of demonstrations (the levers that change only that)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    tasks = sorted({s["task"] for s in summary.values()})
    for task in tasks:
        points = sorted(
            (s["episodes"], s["mean"], s["std"])
            for s in summary.values()
            if s["task"] == task and s["lever"] in DEMO_LEVERS
        )
        if points:
            x, y, e = zip(*points, strict=True)
            ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=task)
    ax.set_xscale("log")
    ax.minorticks_off()
    ax.set_xticks([20, 50, 100, 200], ["20", "50", "100", "200"])
    ax.set_xlabel("retargeted demonstrations")
    ax.set_ylabel("lerobot-eval success % (50 episodes)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    seeds = max(len(s["seeds"]) for s in summary.values())
    ax.set_title(f"ag2manip_awr at ag2manip-learn's defaults ({seeds} training seed(s) at most)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def save(results: dict, path: Path) -> None:
    """Merged with what another run wrote meanwhile, then written atomically with its tables."""
    if path.is_file():
        results["runs"] = {**json.loads(path.read_text()).get("runs", {}), **results["runs"]}
    results["summary"] = summarize(results["runs"])
    write_file(path, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))
    path.with_suffix(".md").write_text(format_table(results["summary"]) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/levers"))
    parser.add_argument("--tasks", default="PushDrawer,PickBag")
    parser.add_argument(
        "--levers", default="default", help=f"comma-separated, of {list(LEVERS)} (a+b combines)"
    )
    parser.add_argument("--seeds", default="1000", help="lerobot-train seeds")
    parser.add_argument("--max_episodes", type=int, default=200, help="retargeted episodes per task")
    parser.add_argument("--learn_flags", default="", help="more ag2manip-learn flags for the data")
    parser.add_argument("--eval_episodes", type=int, default=50)
    parser.add_argument("--eval_batch", type=int, default=10)
    parser.add_argument(
        "--eval_seed", type=int, default=300_000, help="ag2manip-learn's: no stage uses these"
    )
    parser.add_argument("--results", type=Path, default=Path(__file__).with_name("results_policy.json"))
    parser.add_argument(
        "--figure", type=Path, default=Path(__file__).parent.parent / "docs" / "policy_demos.png"
    )
    args = parser.parse_args()
    names = args.levers.split(",")
    for name in names:
        lever(name)  # unknown names fail before any work
    logs = args.work_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    ev = EvalStageSettings(episodes=args.eval_episodes, batch_size=args.eval_batch, seed=args.eval_seed)
    results = json.loads(args.results.read_text()) if args.results.is_file() else {"runs": {}}
    for finished in sorted((args.work_dir / "runs").glob("**/cell.json")):
        entry = json.loads(finished.read_text())
        results["runs"][f"{entry['task']}/{entry['lever']}/{entry['train_seed']}"] = entry
    results["settings"] = {k: str(v) for k, v in vars(args).items()}
    for task in args.tasks.split(","):
        learn = prepare(args.work_dir, task, args.max_episodes, logs, args.learn_flags.split())
        for seed in (int(s) for s in args.seeds.split(",")):  # seed-major: a partial run has every lever
            for name in names:
                key = f"{task}/{name}/{seed}"
                if key in results["runs"]:
                    print(f"[skip] {key}")
                    continue
                with advisory_lock(args.work_dir / "runs" / task / name / f"{seed}.lock") as holder:
                    if holder is not None:
                        print(f"[skip] {key}: claimed by another run (pid {holder})")
                        continue
                    finished = args.work_dir / "runs" / task / name / str(seed) / "cell.json"
                    if finished.is_file():  # another run finished it since this one started
                        results["runs"][key] = json.loads(finished.read_text())
                        continue
                    entry = run_cell(args.work_dir, learn, task, name, seed, ev, logs)
                results["runs"][key] = entry
                causes = {c: n for c, n in entry["failures"]["causes"].items() if n}
                seconds = f"{entry['train_s']:.0f} + {entry['eval_s']:.0f} s"
                print(f"       {key}: {entry['success']:.0f} % {causes} ({seconds})", flush=True)
                save(results, args.results)
    save(results, args.results)
    demo_counts = {s["episodes"] for s in results["summary"].values() if s["lever"] in DEMO_LEVERS}
    if len(demo_counts) > 1:  # a curve needs two numbers of demonstrations
        plot_demos(results["summary"], args.figure)
    print(format_table(results["summary"]))


if __name__ == "__main__":
    main()
