"""Task-progress consistency (paper Table II): per episode, the Spearman rank correlation between the frame
index and the similarity of each frame to the episode's goal (its last frame, or a given goal image).
+1 means every frame is more goal-like than the one before."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from lerobot_ag2manip.encoder.data import Clip, resize_frames
from lerobot_ag2manip.encoder.modeling_encoder import AgentAgnosticEncoder
from lerobot_ag2manip.encoder.objectives import similarity


def progress_correlation(embeddings: torch.Tensor, goal: torch.Tensor, kind: str = "l2") -> float:
    """Spearman rho between time and S(z_t, z_goal); embeddings (T, K), goal (K,). 0.0 for a constant
    similarity (no ranking to correlate)."""
    values = similarity(embeddings, goal[None], kind).numpy()
    if len(values) < 3 or np.ptp(values) == 0:
        return 0.0
    return float(spearmanr(np.arange(len(values)), values).statistic)


def evaluate_progress(
    encoders: dict[str, AgentAgnosticEncoder],
    clips: list[Clip],
    goal_images: dict[str, np.ndarray] | None = None,
) -> list[dict]:
    """One row per (encoder, clip): rho and the similarity-to-goal curve.

    ``goal_images`` maps a camera key (or ``*``) to a goal image (H, W, 3) uint8 used instead of the clip's
    last frame."""
    rows = []
    for name, encoder in encoders.items():
        for clip in clips:
            z = encoder.embed(clip.frames)
            goal_image = None if goal_images is None else goal_images.get(clip.camera, goal_images.get("*"))
            if goal_image is None:
                z_goal = z[-1]
                curve_z = z[:-1]  # the goal frame itself would always rank last: leave it out
            else:
                size = encoder.config.image_size
                z_goal = encoder.embed(resize_frames(goal_image[None], size))[0]
                curve_z = z
            rows.append(
                {
                    "encoder": name,
                    "task": clip.task,
                    "source": clip.source,
                    "episode": clip.episode,
                    "camera": clip.camera,
                    "rho": progress_correlation(curve_z, z_goal, encoder.config.similarity),
                    "curve": similarity(z, z_goal[None], encoder.config.similarity).tolist(),
                }
            )
    return rows


def summarize(rows: list[dict]) -> list[dict]:
    """Mean and std of rho per encoder and task, plus an ``overall`` row per encoder."""
    groups: dict[tuple[str, str], list[float]] = defaultdict(list)
    for row in rows:
        groups[(row["encoder"], row["task"])].append(row["rho"])
        groups[(row["encoder"], "overall")].append(row["rho"])
    return [
        {"encoder": enc, "task": task, "mean": float(np.mean(v)), "std": float(np.std(v)), "clips": len(v)}
        for (enc, task), v in groups.items()
    ]


def format_table(summary: list[dict]) -> str:
    encoders = list(dict.fromkeys(r["encoder"] for r in summary))
    tasks = [t for t in dict.fromkeys(r["task"] for r in summary) if t != "overall"] + ["overall"]
    cell = {(r["encoder"], r["task"]): f"{r['mean']:.3f} ± {r['std']:.3f}" for r in summary}
    lines = ["| encoder | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    for enc in encoders:
        lines.append(f"| {enc} | " + " | ".join(cell.get((enc, t), "–") for t in tasks) + " |")
    return "\n".join(lines)


def plot_curves(rows: list[dict], path: Path, per_task: int = 3) -> None:
    """Similarity to the goal over normalised time, a few clips per task, one panel per task."""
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
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("episode time")
    axes[0][0].set_ylabel("similarity to goal (normalised)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
