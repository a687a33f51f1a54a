"""The Table III analog: few-shot imitation from 20 demonstrations of mixed quality per task, trained with
``lerobot-train`` and evaluated with ``lerobot-eval`` (LeRobot's own commands, as subprocesses), at several
training seeds per cell.

Data sets per task (``ag2manip-record``, front camera, 96 px, episode i seeded with demo_seed + i):
  failing     10 clean, 5 degraded that still succeed (detour + pause + failed grasp + noise) and 5 that fail
              (one of stop_short / let_go / undo, drawn per episode), as a teleoperating person gives them
  successful  10 clean and 10 degraded that still succeed (the same first 10 episodes)

Variants (``VARIANTS``); every ag2manip_awr variant has the same network (our encoder as frozen backbone),
only the weights differ:
  a  ag2manip_awr, weights from our agent-agnostic encoder on the agent-agnostic copy, agent-free goal image
  b  the same network, uniform weights (plain BC)
  c  weights from the R3M-style encoder (TCN on raw hand videos), raw demonstrations, goal with the robot
  d  weights from the VIP encoder (raw hand videos), raw demonstrations, goal with the robot
  e  weights from an untrained encoder (same architecture, seed 0), agent-agnostic copy: the floor
  f  LeRobot's ACT (small, from scratch), on the demonstrations without the simulator's object state
  g  ACT with our progress through LeRobot's RA-BC weighting (``ag2manip_act``)
Weighting settings (``SETTINGS``, for a, c, d, e) vary k, tau, the normalisation, the hard mask and w_max.

Every stage and every cell (data set / task / variant / setting / training seed) skips work whose output
exists, so an interrupted run continues; each cell keeps its entry in ``runs/<cell>/cell.json`` and
``--results`` is rewritten (merged) after each. Several runs of the script may share a work directory: a
cell is claimed (a lock on ``runs/<cell>.lock``) while it runs, and a claimed cell is left to its claimant
(the kernel drops a killed run's lock: the next run takes its cell up). ``--diagnostics``
also tabulates, without training, what each weighting does to the data (effective sample size, the share of
the weight on failing demonstrations).

    MUJOCO_GL=egl python benchmarks/experiment_awr.py --work_dir=outputs/table3 \\
        --encoders_dir=outputs/table2/encoders --data=failing --variants=a,b --train_seeds=1000,2000,3000
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_ag2manip.fileio import advisory_lock, write_file
from lerobot_ag2manip.learn.lerobot_jobs import child_env, run_command

BIN = Path(sys.executable).parent
VARIANTS = {
    "a": "ag2manip_awr, our agent-agnostic weights",
    "b": "plain BC (same network, uniform weights)",
    "c": "ag2manip_awr, R3M-style weights",
    "d": "ag2manip_awr, VIP weights",
    "e": "ag2manip_awr, untrained-encoder weights (floor)",
    "f": "LeRobot ACT (small)",
    "g": "ACT + RA-BC with our progress",
}
WEIGHTED = "acde"
WEIGHTS_FROM = {"a": "tcn", "c": "r3m", "d": "vip", "e": "untrained"}  # the encoder behind the weights
# name -> Ag2ManipAWRConfig fields on top of the defaults (k = chunk = 10, tau = 30, per-episode progress, no
# mask, w_max = 20)
SETTINGS = {
    "default": {},
    "k1": {"advantage_horizon": 1},
    "tau10": {"awr_temperature": 10.0},
    "tau100": {"awr_temperature": 100.0},
    "mask": {"awr_mask_regressing": True},
    "wmax5": {"awr_max_weight": 5.0},
    "dataset_norm": {"advantage_normalization": "dataset"},
}
DATA = {
    # name -> the recording passes (episodes in total after each, ag2manip-record flags)
    "failing": [
        (10, []),
        (15, ["--suboptimal=all"]),
        (20, ["--suboptimal=failing", "--suboptimal_choice=one"]),
    ],
    "successful": [(10, []), (20, ["--suboptimal=all"])],
}


def run(cmd: list[str], log: Path, threads: int | None = None) -> float:
    """A console script (``cmd[0]``) of this environment, logged; ``threads`` sets torch's intra-op threads
    (LeRobot's data workers share the cores)."""
    start = time.perf_counter()
    run_command(
        [str(BIN / cmd[0]), *cmd[1:]],
        log,
        env=child_env(None if threads is None else {"OMP_NUM_THREADS": str(threads)}),
    )
    return time.perf_counter() - start


def logged_effective_sample_size(log: Path) -> float | None:
    """The share of frames the AWR weights leave, as ag2manip_awr logs it at start-up (None if unweighted)."""
    found = re.findall(r"effective sample size (\d+) %", log.read_text()) if log.is_file() else []
    return int(found[-1]) / 100 if found else None


class Layout:
    """Where each input of a cell lives in the work directory."""

    def __init__(self, work: Path, encoders: Path):
        self.work, self.encoders = work, encoders

    def demos(self, data: str, task: str) -> Path:
        return self.work / "demos" / data / task

    def agnostic(self, data: str, task: str) -> Path:
        return self.work / "agnostic" / data / task

    def no_env_state(self, data: str, task: str) -> Path:
        return self.work / "demos_no_env_state" / data / task

    def rabc(self, data: str, task: str) -> Path:
        return self.work / "rabc" / data / task / "sarm_progress.parquet"

    def encoder(self, name: str) -> Path:
        return (
            self.work / "encoders" / "untrained" if name == "untrained" else self.encoders / name / "encoder"
        )

    def weight_source(self, variant: str, data: str, task: str) -> tuple[Path, Path, Path]:
        """(encoder, dataset the progress is computed on, goal image) of a weighted variant."""
        demos, goals = self.demos(data, task), self.demos(data, task) / "goal_images"
        agnostic = (self.agnostic(data, task), goals / "front_agent_hidden.png")
        raw = (demos, goals / "front_agent.png")
        root, goal = agnostic if variant in "ae" else raw
        return self.encoder(WEIGHTS_FROM[variant]), root, goal


@dataclass(frozen=True)
class CellSettings:
    """What every cell trains and evaluates with (this script's flags of the same names)."""

    px: int  # demonstrations, policy input and evaluation render size
    steps: int
    batch_size: int  # ag2manip_awr's
    act_batch_size: int  # ACT's (it trains its ResNet-18)
    chunk: int
    n_action_steps: int
    lr: float  # ag2manip_awr's learning rate
    eval_episodes: int
    eval_batch: int
    eval_seed: int
    demo_seed: int
    torch_threads: int  # ag2manip_awr cells' OMP_NUM_THREADS

    @classmethod
    def from_flags(cls, args: argparse.Namespace) -> CellSettings:
        return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)})


def prepare(layout: Layout, data: str, task: str, cell: CellSettings, logs: Path) -> None:
    """Record, mask, and the inputs of ACT and RA-BC, each once."""
    demos = layout.demos(data, task)
    done = (
        json.loads((demos / "summary.json").read_text())["episodes"]
        if (demos / "summary.json").is_file()
        else 0
    )
    for total, flags in DATA[data]:
        if done >= total:
            continue
        print(f"[run ] record {data}/{task} to {total} episodes", flush=True)
        run(
            [
                "ag2manip-record", f"--task={task}", f"--episodes={total}", f"--output_dir={demos}",
                "--cameras=front", f"--image_height={cell.px}", f"--image_width={cell.px}",
                f"--seed={cell.demo_seed}", f"--resume={'true' if done else 'false'}", *flags,
            ],
            logs / f"record_{data}_{task}_{total}.log",
        )  # fmt: skip
        done = total
    if not (layout.agnostic(data, task) / "meta" / "info.json").is_file():
        print(f"[run ] mask {data}/{task}", flush=True)
        run(
            ["ag2manip-mask", f"--input_root={demos}", f"--output_dir={layout.agnostic(data, task)}"],
            logs / f"mask_{data}_{task}.log",
        )
    untrained = layout.encoder("untrained")
    if not (untrained / "config.json").is_file():
        from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
        from lerobot_ag2manip.encoder.modeling_encoder import random_encoder

        config = EncoderConfig.from_dict(json.loads((layout.encoder("tcn") / "config.json").read_text()))
        random_encoder(config, seed=0).save_pretrained(untrained)


def prepare_act(layout: Layout, data: str, task: str, logs: Path) -> None:
    """ACT takes ``observation.environment_state`` as an input when a dataset has it, and the real arm has
    no such sensor: its copy of the demonstrations drops it (LeRobot's ``remove_feature``)."""
    from lerobot_ag2manip.datasets.edit import without_environment_state

    without_environment_state(layout.demos(data, task), layout.no_env_state(data, task), f"local/{task}")
    if not layout.rabc(data, task).is_file():
        run(
            [
                "ag2manip-annotate", f"--dataset_root={layout.agnostic(data, task)}",
                f"--encoder_path={layout.encoder('tcn')}", "--camera=front",
                f"--goal_image={layout.demos(data, task) / 'goal_images' / 'front_agent_hidden.png'}",
                f"--output={layout.rabc(data, task)}",
            ],
            logs / f"annotate_{data}_{task}.log",
        )  # fmt: skip


def policy_flags(
    variant: str, setting: str, data: str, task: str, layout: Layout, cell: CellSettings
) -> list[str]:
    awr = [
        "--policy.type=ag2manip_awr",
        f"--policy.backbone_path={layout.encoder('tcn')}",
        f"--policy.chunk_size={cell.chunk}",
        f"--policy.n_action_steps={cell.n_action_steps}",
        f"--policy.progress_cache_dir={layout.work / 'progress_cache'}",
        f"--policy.optimizer_lr={cell.lr}",
    ]
    act = [
        "--policy.pretrained_backbone_weights=null",
        "--policy.dim_model=128",
        "--policy.n_heads=4",
        "--policy.dim_feedforward=512",
        "--policy.n_encoder_layers=2",
        "--policy.n_decoder_layers=1",
        f"--policy.chunk_size={cell.chunk}",
        f"--policy.n_action_steps={cell.n_action_steps}",
        "--policy.optimizer_lr=1e-4",
        "--policy.optimizer_lr_backbone=1e-4",
    ]
    if variant in WEIGHTED:
        encoder, root, goal = layout.weight_source(variant, data, task)
        return [
            *awr,
            f"--policy.encoder_path={encoder}",
            f"--policy.progress_root={root}",
            f"--policy.goal_image={goal}",
            *(f"--policy.{k}={str(v).lower()}" for k, v in SETTINGS[setting].items()),
        ]
    if variant == "b":
        return [*awr, f"--policy.encoder_path={layout.encoder('tcn')}", "--policy.weighting=uniform"]
    if variant == "f":
        return ["--policy.type=act", *act]
    if variant == "g":
        return [
            "--policy.type=ag2manip_act",
            *act,
            "--sample_weighting.type=rabc",
            f"--sample_weighting.progress_path={layout.rabc(data, task)}",
        ]
    raise ValueError(f"unknown variant {variant!r}: expected one of {sorted(VARIANTS)}")


def run_cell(
    layout: Layout,
    data: str,
    task: str,
    variant: str,
    setting: str,
    seed: int,
    cell: CellSettings,
    logs: Path,
) -> tuple[str, dict]:
    name = f"{data}/{task}/{variant}/{setting}/{seed}"
    out = layout.work / "runs" / name
    tag = name.replace("/", "_")
    act = variant in "fg"
    dataset = layout.no_env_state(data, task) if act else layout.demos(data, task)
    print(f"[run ] train {name}", flush=True)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    batch_size = cell.act_batch_size if act else cell.batch_size
    train_s = run(
        [
            "lerobot-train", f"--dataset.repo_id=local/{task}", f"--dataset.root={dataset}",
            *policy_flags(variant, setting, data, task, layout, cell), "--policy.push_to_hub=false",
            "--policy.device=cpu", f"--steps={cell.steps}", f"--batch_size={batch_size}",
            f"--save_freq={cell.steps}", "--log_freq=100", "--num_workers=2", f"--seed={seed}",
            "--wandb.enable=false", f"--output_dir={out / 'train'}",
        ],
        logs / f"train_{tag}.log",
        None if act else cell.torch_threads,  # ACT trains its ResNet: faster on every core
    )  # fmt: skip
    print(f"[run ] eval {name}", flush=True)
    eval_s = run(
        [
            "lerobot-eval", f"--policy.path={out / 'train' / 'checkpoints' / 'last' / 'pretrained_model'}",
            "--env.type=ag2manip", f"--env.task={task}", "--env.camera=front",
            f"--env.observation_height={cell.px}", f"--env.observation_width={cell.px}",
            f"--eval.n_episodes={cell.eval_episodes}", f"--eval.batch_size={cell.eval_batch}",
            f"--seed={cell.eval_seed}", "--policy.device=cpu", f"--output_dir={out / 'eval'}",
        ],
        logs / f"eval_{tag}.log",
        None if act else cell.torch_threads,
    )  # fmt: skip
    info = json.loads((out / "eval" / "eval_info.json").read_text())["overall"]
    entry = {
        "data": data,
        "task": task,
        "variant": variant,
        "setting": setting,
        "train_seed": seed,
        "demo_seed": cell.demo_seed,
        "label": VARIANTS[variant],
        "weights_from": WEIGHTS_FROM.get(variant, "tcn (RA-BC)" if variant == "g" else "uniform"),
        "backbone": "ACT ResNet-18 (trained)" if act else str(layout.encoder("tcn")),
        "success": info["pc_success"],
        "n_episodes": info["n_episodes"],
        "effective_sample_size": logged_effective_sample_size(logs / f"train_{tag}.log"),
        "steps": cell.steps,
        "batch_size": batch_size,
        "train_s": round(train_s, 1),
        "eval_s": round(eval_s, 1),
        "torch_threads": None if act else cell.torch_threads,
    }
    write_file(out / "cell.json", lambda tmp: tmp.write_text(json.dumps(entry, indent=2)))
    return name, entry


def save(results: dict, path: Path) -> None:
    """Merged with what another run of this script wrote meanwhile (cells of one work directory may run in
    parallel), then written atomically."""
    if path.is_file():
        on_disk = json.loads(path.read_text())
        results["runs"] = {**on_disk.get("runs", {}), **results["runs"]}
        results["diagnostics"] = {**on_disk.get("diagnostics", {}), **results["diagnostics"]}
    results["summary"] = summarize(results["runs"])
    write_file(path, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))


def weight_diagnostics(layout: Layout, data: str, task: str, variants: str, cell: CellSettings) -> dict:
    """Per weighted variant and setting, without training: the effective sample size, the weight on the
    failing demonstrations relative to their share of the frames (1: no filtering; 0: all filtered), and the
    mean progress at the last frame of the successful and of the failing demonstrations (how well the
    progress tells them apart)."""
    from lerobot_ag2manip.policies.ag2manip_awr import Ag2ManipAWRConfig
    from lerobot_ag2manip.progress.annotation import cached_progress
    from lerobot_ag2manip.progress.weights import advantage_table, awr_weights, effective_sample_size

    summary = json.loads((layout.demos(data, task) / "summary.json").read_text())
    failed = [r["episode"] for r in summary["episode_records"] if not r["success"]]
    rows = {}
    for variant in (v for v in variants if v in WEIGHTED):
        encoder, root, goal = layout.weight_source(variant, data, task)
        table, _ = cached_progress(root, encoder, "front", goal, layout.work / "progress_cache")
        for setting, fields in SETTINGS.items():
            config = Ag2ManipAWRConfig(
                encoder_path=str(encoder), chunk_size=cell.chunk, n_action_steps=cell.n_action_steps, **fields
            )  # the policy's own defaults, as lerobot-train applies these flags
            advantage = advantage_table(table, config.horizon, config.advantage_normalization)
            weights = awr_weights(
                advantage["advantage"].to_numpy(),
                config.awr_temperature,
                config.awr_max_weight,
                config.awr_mask_regressing,
            )
            on_failed = advantage["episode_index"].isin(failed).to_numpy()
            ratio = (weights[on_failed].sum() / weights.sum()) / on_failed.mean() if on_failed.any() else None
            final = advantage.groupby("episode_index")["progress"].last()
            failing_final = final[final.index.isin(failed)]
            rows[f"{data}/{task}/{variant}/{setting}"] = {
                "effective_sample_size": round(effective_sample_size(weights), 3),
                "failing_weight_ratio": None if ratio is None else round(float(ratio), 3),
                "failing_frame_share": round(float(on_failed.mean()), 3),
                "final_progress_successful": round(float(final[~final.index.isin(failed)].mean()), 3),
                "final_progress_failing": round(float(failing_final.mean()), 3) if failed else None,
            }
    return rows


def summarize(runs: dict) -> dict:
    """(data, task, variant, setting) -> mean, std and the seeds' successes."""
    groups: dict[tuple, list] = {}
    for run_ in runs.values():
        key = (run_["data"], run_["task"], run_["variant"], run_["setting"])
        groups.setdefault(key, []).append(run_)
    out = {}
    for key, members in sorted(groups.items()):
        success = [m["success"] for m in members]
        ess = [m["effective_sample_size"] for m in members if m["effective_sample_size"] is not None]
        out["/".join(key)] = {
            "mean": float(np.mean(success)),
            "std": float(np.std(success)),
            "seeds": [m["train_seed"] for m in members],
            "success": success,
            "effective_sample_size": float(np.mean(ess)) if ess else None,
        }
    return out


def format_tables(summary: dict, diagnostics: dict) -> str:
    def cell(key: str) -> str:
        s = summary.get(key)
        if s is None:
            return "not run"
        ess = "" if s["effective_sample_size"] is None else f", ESS {100 * s['effective_sample_size']:.0f} %"
        return f"{s['mean']:.1f} ± {s['std']:.1f} (n={len(s['seeds'])}{ess})"

    lines = []
    keys = [k.split("/") for k in summary]
    for data in dict.fromkeys(k[0] for k in keys):
        tasks = list(dict.fromkeys(k[1] for k in keys if k[0] == data))
        lines += [f"### {data} demonstrations, setting 'default'", ""]
        lines += ["| variant | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
        for v in VARIANTS:
            setting = "default" if v in WEIGHTED else "-"
            if any(f"{data}/{t}/{v}/{setting}" in summary for t in tasks):
                cells = " | ".join(cell(f"{data}/{t}/{v}/{setting}") for t in tasks)
                lines.append(f"| ({v}) {VARIANTS[v]} | {cells} |")
        lines.append("")
        for task in tasks:
            studied = [k for k in keys if k[0] == data and k[1] == task and k[3] not in ("default", "-")]
            if not studied:
                continue
            lines += [f"### Weighting settings, {data} / {task}", ""]
            lines += [
                "| variant | setting | success % | ESS (trained) | ESS (table) "
                "| weight on failing demos / their frame share |",
                "|---|---|---|---|---|---|",
            ]
            for v in (v for v in VARIANTS if v in WEIGHTED):
                for setting in SETTINGS:
                    key = f"{data}/{task}/{v}/{setting}"
                    d = diagnostics.get(key, {})
                    if key not in summary:
                        continue
                    ess = summary[key]["effective_sample_size"]
                    lines.append(
                        f"| ({v}) | {setting} | {cell(key)} | {'—' if ess is None else f'{100 * ess:.0f} %'} "
                        f"| {100 * d.get('effective_sample_size', float('nan')):.0f} % "
                        f"| {d.get('failing_weight_ratio')} |"
                    )
            lines.append("")
    if diagnostics:
        lines += ["### What each weighting does to the data (no training)", ""]
        lines += [
            "| data / task / variant / setting | ESS | weight on failing demos / their frame share "
            "| final progress: successful / failing demos |",
            "|---|---|---|---|",
        ]
        for key, d in diagnostics.items():
            final = f"{d.get('final_progress_successful')} / {d.get('final_progress_failing')}"
            share = d["failing_weight_ratio"]
            lines.append(f"| {key} | {100 * d['effective_sample_size']:.0f} % | {share} | {final} |")
    return "\n".join(lines)


def plot_success(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k.split("/") for k in summary]
    panels = list(dict.fromkeys((k[0], k[1]) for k in keys))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, (data, task) in zip(axes[0], panels, strict=True):
        labels, means, stds = [], [], []
        for k in keys:
            if (k[0], k[1]) == (data, task):
                s = summary["/".join(k)]
                labels.append(f"({k[2]})" + ("" if k[3] in ("default", "-") else f"\n{k[3]}"))
                means.append(s["mean"])
                stds.append(s["std"])
        ax.bar(range(len(labels)), means, yerr=stds, capsize=3, color="tab:blue", alpha=0.8)
        ax.set_xticks(range(len(labels)), labels, fontsize=7)
        ax.set_ylim(0, 100)
        ax.set_title(f"{task}, {data} demos", fontsize=9)
        ax.set_ylabel("lerobot-eval success % (mean ± std over seeds)", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_weights(layout: Layout, data: str, task: str, cell: CellSettings, path: Path) -> None:
    """Progress and AWR weight (variant a, default setting) along a successful and a failing demonstration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lerobot_ag2manip.progress.annotation import cached_progress
    from lerobot_ag2manip.progress.weights import advantage_table, awr_weights

    summary = json.loads((layout.demos(data, task) / "summary.json").read_text())
    records = summary["episode_records"]
    picks = [next(r for r in records if r["success"] and not r["suboptimal"])]
    picks += [r for r in records if not r["success"]][:2]
    encoder, root, goal = layout.weight_source("a", data, task)
    table, _ = cached_progress(root, encoder, "front", goal, layout.work / "progress_cache")
    table = advantage_table(table, cell.chunk)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 4.8), sharex=True)
    for record, color in zip(picks, ["tab:blue", "tab:red", "tab:orange"], strict=False):
        frames = table[table.episode_index == record["episode"]]
        label = f"episode {record['episode']}: " + (
            "clean, success" if record["success"] else record["suboptimal"][0]
        )
        top.plot(frames.frame_index, frames.progress, color=color, label=label)
        bottom.plot(frames.frame_index, awr_weights(frames.advantage.to_numpy(), 30.0, 20.0), color=color)
    top.set_ylabel("progress p_t")
    top.legend(fontsize=7)
    top.set_title(f"{task}, {data} demonstrations: our encoder's progress and the AWR weights", fontsize=9)
    bottom.set_ylabel("AWR weight (tau=30, k=10)")
    bottom.set_yscale("log")
    bottom.set_xlabel("frame")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/table3"))
    parser.add_argument("--encoders_dir", type=Path, default=Path("outputs/table2/encoders"))
    parser.add_argument("--data", default="failing", help=f"comma-separated, of {list(DATA)}")
    parser.add_argument("--tasks", default="PushDrawer")
    parser.add_argument("--variants", default="a,b,c,d,e")
    parser.add_argument("--settings", default="default", help=f"for variants {WEIGHTED}: of {list(SETTINGS)}")
    parser.add_argument("--train_seeds", default="1000,2000,3000")
    parser.add_argument("--px", type=int, default=96)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--batch_size", type=int, default=32)
    parser.add_argument("--act_batch_size", type=int, default=8, help="ACT trains its ResNet-18")
    parser.add_argument("--chunk", type=int, default=10)
    parser.add_argument("--n_action_steps", type=int, default=5)
    parser.add_argument("--lr", type=float, default=1e-3, help="ag2manip_awr's learning rate")
    parser.add_argument("--eval_episodes", type=int, default=50)
    parser.add_argument("--eval_batch", type=int, default=10)
    parser.add_argument("--eval_seed", type=int, default=100_000, help="disjoint from the demos' seeds")
    parser.add_argument("--demo_seed", type=int, default=1000)
    parser.add_argument(
        "--torch_threads", type=int, default=1, help="ag2manip_awr cells' OMP_NUM_THREADS (BENCHMARKS.md)"
    )
    parser.add_argument("--diagnostics", action="store_true", help="tabulate every setting's weights")
    parser.add_argument("--results", type=Path, default=Path(__file__).with_name("results_table3.json"))
    parser.add_argument("--figures", type=Path, default=Path(__file__).parent.parent / "docs")
    args = parser.parse_args()
    layout = Layout(args.work_dir, args.encoders_dir)
    cell = CellSettings.from_flags(args)
    logs = args.work_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    results = json.loads(args.results.read_text()) if args.results.is_file() else {}
    results.setdefault("runs", {})
    results.setdefault("diagnostics", {})
    results["settings"] = {k: str(v) for k, v in vars(args).items()}
    for finished in sorted((layout.work / "runs").glob("**/cell.json")):  # every cell of the work dir
        entry = json.loads(finished.read_text())
        key = (entry["data"], entry["task"], entry["variant"], entry["setting"], entry["train_seed"])
        results["runs"]["/".join(map(str, key))] = entry
    seeds = [int(s) for s in args.train_seeds.split(",")]
    for data in args.data.split(","):
        for task in args.tasks.split(","):
            prepare(layout, data, task, cell, logs)
            if any(v in "fg" for v in args.variants.split(",")):
                prepare_act(layout, data, task, logs)
            if args.diagnostics:
                results["diagnostics"].update(weight_diagnostics(layout, data, task, WEIGHTED, cell))
                save(results, args.results)
            for seed in seeds:  # seed-major: a partial run has every variant at the first seeds
                for variant in args.variants.split(","):
                    settings = args.settings.split(",") if variant in WEIGHTED else ["-"]
                    for setting in settings:
                        name = f"{data}/{task}/{variant}/{setting}/{seed}"
                        finished = layout.work / "runs" / name / "cell.json"
                        if finished.is_file():
                            results["runs"][name] = json.loads(finished.read_text())
                        if name in results["runs"]:
                            print(f"[skip] {name}")
                            continue
                        with advisory_lock(layout.work / "runs" / f"{name}.lock") as holder:
                            if holder is not None:
                                print(f"[skip] {name}: claimed by another run (pid {holder})")
                                continue
                            if finished.is_file():  # another run finished it since this one looked
                                results["runs"][name] = json.loads(finished.read_text())
                                continue
                            name, entry = run_cell(layout, data, task, variant, setting, seed, cell, logs)
                        results["runs"][name] = entry
                        print(f"       {name}: {entry['success']:.0f} % ({entry['train_s']:.0f} s train)")
                        save(results, args.results)
    save(results, args.results)
    tables = format_tables(results["summary"], results["diagnostics"])
    (args.results.with_suffix(".md")).write_text(tables + "\n")
    print(tables)
    plot_success(results["summary"], args.figures / "table3.png")
    first = args.data.split(",")[0], args.tasks.split(",")[0]
    plot_weights(layout, *first, cell, args.figures / "awr_weights.png")


if __name__ == "__main__":
    main()
