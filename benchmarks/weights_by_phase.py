"""Where the AWR weights put a dataset, and how well a trained policy fits each phase of it.

For trained policies (each ``label=run_dir``: a finished ``ag2manip-learn`` run or an ``experiment_policy.py``
cell), the episodes of the policy's training dataset are split where the object first moves (its
``environment_state`` leaves the first frame's by more than 5 mm or 5 mrad): *approach* (up to 10 frames
before), *grasp* (10 frames before to 5 after) and *move* (the rest). Then, per phase:

- the weights of each advantage (``raw`` progress, its ``running_max``; the policy's tau, w_max and k), as
  the mean weight and the share of frames weighing under 0.1 (all but dropped from the loss);
- the policy's fit, teacher-forced: its chunk on every second recorded frame, the chunk's last joint target
  against the recorded one, as the FR3's TCP distance (cm) in the task's scene (median and p90).

Writes the JSON and a picture of one episode's progress and weights.

    MUJOCO_GL=egl .venv/bin/python benchmarks/weights_by_phase.py \\
      --runs=awr=outputs/pb/push_block/seed0,uniform=outputs/pb_uniform/push_block/seed0 \\
      --output=benchmarks/results_weights_by_phase.json --figure=docs/weights_by_phase.png
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch  # noqa: E402
from compare_novel import named_paths  # noqa: E402
from lerobot.configs.policies import PreTrainedConfig  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from lerobot.policies.factory import make_pre_post_processors  # noqa: E402

from lerobot_ag2manip.fileio import write_file  # noqa: E402
from lerobot_ag2manip.policies.ag2manip_awr.modeling_ag2manip_awr import Ag2ManipAWRPolicy  # noqa: E402
from lerobot_ag2manip.progress.annotation import cached_progress  # noqa: E402
from lerobot_ag2manip.progress.weights import (  # noqa: E402
    ADVANTAGE_PROGRESS,
    advantage_table,
    awr_weights,
    dropped_share,
)
from lerobot_ag2manip.sim.scene import compile_scene, robot_index  # noqa: E402
from lerobot_ag2manip.sim.tasks import get_task, register_task_file  # noqa: E402

PHASES = ("approach", "grasp", "move")
BEFORE, AFTER = 10, 5  # the grasp phase: frames before and after the object first moves
MOVED = 0.005  # m or rad: the object state's change that counts as moved


def phase_labels(dataset: LeRobotDataset) -> np.ndarray:
    """(frames,) index into PHASES, by global frame index."""
    table = dataset.hf_dataset.with_format("numpy")
    episodes = np.asarray(table["episode_index"])
    state = np.stack(table["observation.environment_state"])
    labels = np.empty(len(episodes), dtype=int)
    for episode in np.unique(episodes):
        rows = np.flatnonzero(episodes == episode)
        moved = np.abs(state[rows] - state[rows[0]]).max(axis=1) > MOVED
        first = int(np.argmax(moved)) if moved.any() else len(rows)
        frame = np.arange(len(rows))
        labels[rows] = np.where(frame < first - BEFORE, 0, np.where(frame <= first + AFTER, 1, 2))
    return labels


def run_weights(config, table: pd.DataFrame, total: int) -> dict[str, np.ndarray]:
    """Each advantage's weights (frames,) by global index, at the policy's tau, w_max and k."""
    out = {}
    for progress in ADVANTAGE_PROGRESS:
        advantage = advantage_table(table, config.horizon, config.advantage_normalization, progress)
        weights = np.full(total, np.nan)
        weights[advantage["index"].to_numpy()] = awr_weights(
            advantage["advantage"].to_numpy(), config.awr_temperature, config.awr_max_weight
        )
        out[progress] = weights
    return out


def tcp_positions(model: mujoco.MjModel, joints: np.ndarray) -> np.ndarray:
    """(N, 7) arm joint targets -> (N, 3) TCP positions in the scene."""
    index, data = robot_index(model), mujoco.MjData(model)
    out = np.empty((len(joints), 3))
    for i, q in enumerate(joints):
        data.qpos[index.arm_qpos] = q[:7]
        mujoco.mj_kinematics(model, data)
        out[i] = data.site_xpos[index.tcp_site]
    return out


@torch.no_grad()
def fit_errors(
    checkpoint: Path, dataset: LeRobotDataset, model: mujoco.MjModel
) -> tuple[np.ndarray, np.ndarray]:
    """(frames used, TCP error in cm) of the chunk's last target against the recorded one."""
    config = PreTrainedConfig.from_pretrained(checkpoint)
    policy = Ag2ManipAWRPolicy.from_pretrained(checkpoint, config=config).eval()
    pre, post = make_pre_post_processors(config, pretrained_path=str(checkpoint))
    table = dataset.hf_dataset.with_format("numpy")
    actions, episodes = np.stack(table["action"]), np.asarray(table["episode_index"])
    episode_end = pd.Series(np.arange(len(episodes))).groupby(episodes).transform("max").to_numpy()
    frames, predicted, recorded = [], [], []
    for i in range(0, len(episodes), 2):
        last = min(i + config.chunk_size - 1, episode_end[i])  # the chunk clamped to the episode's end
        item = dataset[i]
        batch = {k: v[None] for k, v in item.items() if k.startswith("observation.")}
        chunk = policy.predict_action_chunk(pre(batch))  # (1, chunk_size, action_dim), normalised
        predicted.append(post(chunk[:, last - i])[0].numpy())
        recorded.append(actions[last])
        frames.append(i)
    error = np.linalg.norm(
        tcp_positions(model, np.stack(predicted)) - tcp_positions(model, np.stack(recorded)), axis=1
    )
    return np.asarray(frames), 100 * error


def run_facts(run_dir: Path) -> tuple[str, float]:
    """(task, policy success 0-1) of an ``ag2manip-learn`` run (``summary.json``) or an
    ``experiment_policy.py`` cell (``cell.json``); a task file is registered."""
    if (run_dir / "summary.json").is_file():
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("task_file"):
            register_task_file(summary["task_file"])
        return summary["task"], summary["success"]["policy"]
    cell = json.loads((run_dir / "cell.json").read_text())
    return cell["task"], cell["success"] / 100


def measure(label: str, run_dir: Path) -> tuple[dict, dict]:
    task, success = run_facts(run_dir)
    checkpoint = run_dir / "train" / "checkpoints" / "last" / "pretrained_model"
    config = PreTrainedConfig.from_pretrained(checkpoint)
    root = json.loads((checkpoint / "train_config.json").read_text())["dataset"]["root"]
    dataset = LeRobotDataset(f"local/{label}", root=root)
    labels = phase_labels(dataset)
    table, _ = cached_progress(
        config.progress_root,
        config.encoder_path,
        config.progress_key,
        config.goal_image,
        config.progress_cache_dir,
    )
    weights = run_weights(config, table, len(labels))
    frames, error = fit_errors(checkpoint, dataset, compile_scene(get_task(task).scene))
    row = {
        "label": label,
        "run": str(run_dir),
        "task": task,
        "weighting": config.weighting,
        "advantage_progress": config.advantage_progress,
        "policy_success": success,
        "frames": {p: int((labels == k).sum()) for k, p in enumerate(PHASES)},
        "weights": {
            progress: {
                p: {
                    "mean": round(float(w[labels == k].mean()), 3),
                    "erased_share": round(dropped_share(w[labels == k]), 3),
                }
                for k, p in enumerate(PHASES)
            }
            for progress, w in weights.items()
        },
        "fit_tcp_cm": {
            p: {
                "median": round(float(np.median(error[labels[frames] == k])), 2),
                "p90": round(float(np.percentile(error[labels[frames] == k], 90)), 2),
            }
            for k, p in enumerate(PHASES)
        },
    }
    episode = table[table.episode_index == table.episode_index.min()].sort_values("index")
    picture = {
        "progress": episode["progress"].to_numpy(),
        "labels": labels[episode["index"].to_numpy()],
        "weights": {progress: w[episode["index"].to_numpy()] for progress, w in weights.items()},
    }
    return row, picture


def save_figure(path: Path, label: str, picture: dict) -> None:
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    frames = np.arange(len(picture["progress"]))
    grasp = np.flatnonzero(picture["labels"] == PHASES.index("grasp"))
    for ax in (top, bottom):
        if len(grasp):
            ax.axvspan(grasp[0], grasp[-1], color="0.85", label="grasp phase")
    top.plot(frames, picture["progress"], label="progress (raw)")
    top.plot(frames, np.maximum.accumulate(picture["progress"]), "--", label="running max")
    top.set_ylabel("progress to the goal")
    top.legend(fontsize=8)
    for progress, w in picture["weights"].items():
        bottom.semilogy(frames, np.maximum(w, 1e-3), label=f"weight ({progress})")
    bottom.set_ylabel("AWR weight")
    bottom.set_xlabel("frame")
    bottom.legend(fontsize=8)
    top.set_title(f"{label}: episode 0 of its dataset")
    fig.tight_layout()
    write_file(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", required=True, help="label=run_dir,...")
    parser.add_argument(
        "--output", type=Path, default=Path(__file__).with_name("results_weights_by_phase.json")
    )
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    rows, pictures = [], []
    for label, run in named_paths(args.runs, Path.is_dir, "a run folder", "--runs").items():
        row, picture = measure(label, run)
        rows.append(row)
        pictures.append((label, picture))
        fit = " ".join(f"{p} {v['median']:.2f}" for p, v in row["fit_tcp_cm"].items())
        raw = row["weights"]["raw"]
        print(
            f"{label}: policy {100 * row['policy_success']:.0f} %, fit (TCP cm, median) {fit}; raw weights "
            f"erase {100 * raw['grasp']['erased_share']:.0f} % of the grasp frames",
            flush=True,
        )
    result = {"machine": platform.processor() or platform.machine(), "runs": rows}
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(result, indent=1)))
    if args.figure is not None:
        save_figure(args.figure, *pictures[0])


if __name__ == "__main__":
    main()
