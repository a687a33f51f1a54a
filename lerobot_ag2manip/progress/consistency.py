"""Task-progress consistency (paper Table II): per episode, the Spearman rank correlation between the frame
index and the similarity of each frame to the episode's goal (its last frame, or a given goal image).
+1 means every frame is more goal-like than the one before.

Where the recording holds the objects' state (``observation.environment_state``), each clip also gets the
ground truth it can be judged by. Ground-truth progress is the normalised distance of the object to the
goal frame's object state, p_t = 1 - d(s_t, s_T) / d(s_0, s_T) (positions in m and joint values; for a
successful episode s_T is a solved state), rounded to ``TIE_RESOLUTION`` so that a resting object ties:

- ``rho_oracle``: the same rho computed from p (the ceiling: during the reach nothing but the agent moves, so
  no encoder can rank those frames; with n_s exact ties among n frames and the rest monotone it is
  sqrt(1 - (n_s^3 - n_s) / (n^3 - n)), about 0.81 for a 70 % reach);
- ``rho_moving`` / ``rho_moving_oracle``: rho over the frames from the object's first move on (p more than
  ``MOVED`` from its start), where there is progress to rank;
- ``pearson``: the linear correlation of the similarity with p (scale-free, so the similarity needs no
  normalisation): does the similarity say how far along the object is, not only in which order.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from lerobot_ag2manip.datasets.frames import Clip
from lerobot_ag2manip.encoder.modeling_encoder import AgentAgnosticEncoder
from lerobot_ag2manip.encoder.objectives import similarity
from lerobot_ag2manip.images import resize_frames

TIE_RESOLUTION = 1e-3  # ground-truth progress steps below 0.1 % of the way are a resting object
MOVED = 0.02  # the object has moved once its progress differs from the start by 2 % of the way
GROUND_TRUTH_METRICS = ("rho_oracle", "rho_moving", "rho_moving_oracle", "pearson")


def time_correlation(values: np.ndarray) -> float:
    """Spearman rho between time and ``values`` (ties ranked by their mean); 0.0 for a constant sequence."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 3 or np.ptp(values) == 0:
        return 0.0
    return float(spearmanr(np.arange(len(values)), values).statistic)


def progress_correlation(embeddings: torch.Tensor, goal: torch.Tensor, kind: str = "l2") -> float:
    """Spearman rho between time and S(z_t, z_goal); embeddings (T, K), goal (K,). 0.0 for a constant
    similarity (no ranking to correlate)."""
    return time_correlation(similarity(embeddings, goal[None], kind).numpy())


def object_progress(states: np.ndarray) -> np.ndarray | None:
    """(T, D) task-space object states -> (T,) ground-truth progress toward the last frame's state (1 there,
    0 at the start, negative where the object was moved away first); None if the object ends where it
    started (no progress to measure)."""
    distance = np.linalg.norm(states - states[-1], axis=1)
    if distance[0] <= 0:
        return None
    return np.round((1.0 - distance / distance[0]) / TIE_RESOLUTION) * TIE_RESOLUTION


def ground_truth_metrics(values: np.ndarray, progress: np.ndarray) -> dict:
    """The ground-truth columns of one clip; ``values`` (T-1,) similarities of every frame but the goal
    frame, ``progress`` (T,) from ``object_progress``."""
    p = progress[:-1]
    moving = np.flatnonzero(np.abs(p - p[0]) > MOVED)
    part = slice(moving[0], None) if moving.size else slice(len(p), None)
    linear = 0.0 if np.ptp(values) == 0 or np.ptp(p) == 0 else float(np.corrcoef(values, p)[0, 1])
    return {
        "rho_oracle": time_correlation(p),
        "rho_moving": time_correlation(values[part]),
        "rho_moving_oracle": time_correlation(p[part]),
        "pearson": linear,
        "moving_frames": int(len(p[part])),
    }


def evaluate_progress(
    encoders: dict[str, AgentAgnosticEncoder],
    clips: list[Clip],
    goal_images: dict[str, np.ndarray] | None = None,
) -> list[dict]:
    """One row per (encoder, clip): rho and the similarity-to-goal curve.

    ``goal_images`` maps a camera key (or ``*``) to a goal image (H, W, 3) uint8 used instead of the clip's
    last frame. The ground-truth columns (``GROUND_TRUTH_METRICS``) are None where the clip has no object
    state, the object ends where it started, or the goal is a given image (whose object state is unknown).
    """
    rows = []
    for name, encoder in encoders.items():
        for clip in clips:
            z = encoder.embed(clip.frames)
            goal_image = None if goal_images is None else goal_images.get(clip.camera, goal_images.get("*"))
            if goal_image is None:
                z_goal = z[-1]
                judged = slice(0, -1)  # the goal frame itself would always rank last: leave it out
            else:
                size = encoder.config.image_size
                z_goal = encoder.embed(resize_frames(goal_image[None], size))[0]
                judged = slice(None)
            curve = similarity(z, z_goal[None], encoder.config.similarity).numpy()
            row = {
                "encoder": name,
                "task": clip.task,
                "source": clip.source,
                "episode": clip.episode,
                "camera": clip.camera,
                "rho": time_correlation(curve[judged]),
                "curve": curve.tolist(),
                **dict.fromkeys(GROUND_TRUTH_METRICS),
            }
            progress = None if clip.object_state is None else object_progress(clip.object_state)
            if goal_image is None and progress is not None:
                row.update(ground_truth_metrics(curve[judged], progress), progress=progress.tolist())
            rows.append(row)
    return rows


def summarize(rows: list[dict]) -> list[dict]:
    """Per encoder and task, plus an ``overall`` row per encoder: mean and std of rho over the clips
    (``mean``, ``std``, ``clips``) and of each ground-truth metric over the clips that have it
    (``<metric>_mean``, ``<metric>_std``, ``ground_truth_clips``)."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for row in rows:
        groups[(row["encoder"], row["task"])].append(row)
        groups[(row["encoder"], "overall")].append(row)
    out = []
    for (enc, task), group in groups.items():
        rho = [r["rho"] for r in group]
        entry = {"encoder": enc, "task": task, "mean": float(np.mean(rho)), "std": float(np.std(rho))}
        entry["clips"] = len(rho)
        judged = [r for r in group if r["rho_oracle"] is not None]
        entry["ground_truth_clips"] = len(judged)
        for metric in GROUND_TRUTH_METRICS:
            values = [r[metric] for r in judged]
            entry[f"{metric}_mean"] = float(np.mean(values)) if values else None
            entry[f"{metric}_std"] = float(np.std(values)) if values else None
        out.append(entry)
    return out


METRIC_TITLES = {
    "rho": "rho, whole episode (the paper's Table II metric)",
    "rho_oracle": "oracle ceiling: rho of ground-truth object progress on the same clips",
    "rho_moving": "rho over the frames where the object has moved",
    "rho_moving_oracle": "oracle over the frames where the object has moved",
    "pearson": "Pearson correlation of the similarity with ground-truth progress",
}


def format_table(summary: list[dict], metric: str = "rho") -> str:
    """One markdown table (encoders x tasks, mean ± std over clips) of ``rho`` or a ground-truth metric."""
    mean, std = ("mean", "std") if metric == "rho" else (f"{metric}_mean", f"{metric}_std")
    encoders = list(dict.fromkeys(r["encoder"] for r in summary))
    tasks = [t for t in dict.fromkeys(r["task"] for r in summary) if t != "overall"] + ["overall"]
    cell = {
        (r["encoder"], r["task"]): f"{r[mean]:.3f} ± {r[std]:.3f}" for r in summary if r[mean] is not None
    }
    lines = ["| encoder | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    for enc in encoders:
        lines.append(f"| {enc} | " + " | ".join(cell.get((enc, t), "–") for t in tasks) + " |")
    return "\n".join(lines)


def format_report(summary: list[dict]) -> str:
    """Every metric's table under its title; a note in place of the ground-truth ones if no clip has them."""
    parts = [f"### {METRIC_TITLES['rho']}\n\n{format_table(summary)}"]
    if not any(r["ground_truth_clips"] for r in summary):
        parts.append(
            "No ground-truth columns: no clip has a recorded object state (observation.environment_state) "
            "that moved, or the goal was a given image."
        )
        return "\n\n".join(parts)
    for metric in GROUND_TRUTH_METRICS:
        parts.append(f"### {METRIC_TITLES[metric]}\n\n{format_table(summary, metric)}")
    return "\n\n".join(parts)


def plot_curves(rows: list[dict], path: Path, per_task: int = 3) -> None:
    """Similarity to the goal over normalised time, a few clips per task, one panel per task, with one clip's
    ground-truth object progress where the recording has it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in rows))
    encoders = list(dict.fromkeys(r["encoder"] for r in rows))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.6 * len(tasks), 3.0), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for e, enc in enumerate(encoders):
            chosen = [r for r in rows if r["task"] == task and r["encoder"] == enc][:per_task]
            for i, row in enumerate(chosen):
                curve = np.asarray(row["curve"])
                span = np.ptp(curve) or 1.0
                t = np.linspace(0, 1, len(curve))
                ax.plot(
                    t,
                    (curve - curve.min()) / span,
                    color=colors[e % len(colors)],
                    alpha=0.7,
                    label=enc if i == 0 else None,
                )
        judged = [r for r in rows if r["task"] == task and r.get("progress") is not None][:1]
        for row in judged:  # one clip's ground truth: the object's progress, which the curves should follow
            progress = np.clip(np.asarray(row["progress"]), 0.0, None)
            t = np.linspace(0, 1, len(progress))
            ax.plot(t, progress, color="black", linestyle="--", linewidth=1.5, label="object (ground truth)")
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("episode time")
    axes[0][0].set_ylabel("similarity to goal (normalised)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
