"""Sample weights from progress: AWR's w = min(exp(tau * A), w_max) on the advantage A = p_(t+k) - p_t, its
two normalisations of p, the progress it is taken on (as measured, or its running maximum), and how much of
the data the weights leave."""

from __future__ import annotations

import numpy as np
import pandas as pd


def progress_advantage(table: pd.DataFrame, horizon: int) -> pd.DataFrame:
    """Adds ``advantage`` = progress[t + horizon] - progress[t] within each episode (the future index is
    clamped to the episode's last frame, as LeRobot's RA-BC does). Refuses episodes shorter than
    ``horizon`` frames, whose every advantage would be truncated."""
    out = []
    for episode, frames in table.sort_values("index").groupby("episode_index", sort=True):
        if len(frames) < horizon:
            raise ValueError(
                f"episode {episode} has {len(frames)} frames: shorter than the advantage horizon "
                f"k = {horizon} (the policy's chunk_size); drop it or use a shorter chunk"
            )
        p = frames["progress"].to_numpy()
        future = np.minimum(np.arange(len(p)) + horizon, len(p) - 1)
        out.append(frames.assign(advantage=p[future] - p))
    return pd.concat(out, ignore_index=True)


def awr_weights(
    advantage: np.ndarray, temperature: float, max_weight: float, mask_regressing: bool = False
) -> np.ndarray:
    """w = min(exp(tau * A), w_max); 0 where A < 0 with ``mask_regressing``."""
    weights = np.minimum(np.exp(temperature * advantage), max_weight).astype(np.float32)
    return np.where(advantage < 0, 0.0, weights).astype(np.float32) if mask_regressing else weights


ADVANTAGE_PROGRESS = ("raw", "running_max")


def advantage_table(table, horizon: int, normalization: str = "episode", progress: str = "raw"):
    """A progress table (``progress.annotation.COLUMNS``) with ``advantage`` = p_{t+k} - p_t, where p is
    the per-episode progress (``episode``) or the similarity gain over the mean start distance of all
    episodes (``dataset``), taken as measured (``raw``) or as its running maximum within the episode
    (``running_max``: the best state reached so far, so that a dip and the climb back out of it both have
    advantage 0 and only new progress has a positive one)."""
    if progress not in ADVANTAGE_PROGRESS:
        raise ValueError(f"advantage_progress={progress!r}: expected one of {ADVANTAGE_PROGRESS}")
    if normalization == "dataset":
        table = table.sort_values("index")
        start = table.groupby("episode_index")["similarity"].transform("first")
        scale = table.groupby("episode_index")["similarity"].first().abs().mean()
        table = table.assign(progress=(table["similarity"] - start) / scale)
    elif normalization != "episode":
        raise ValueError(f"advantage_normalization={normalization!r}: expected 'episode' or 'dataset'")
    if progress == "running_max":
        table = table.sort_values("index")
        table = table.assign(progress=table.groupby("episode_index")["progress"].cummax())
    return progress_advantage(table, horizon)


DROPPED_WEIGHT = 0.1  # a frame weighing less is all but dropped from the weighted loss


def dropped_share(weights: np.ndarray) -> float:
    """The share of the frames weighing under ``DROPPED_WEIGHT``."""
    return float(np.mean(weights < DROPPED_WEIGHT))


def effective_sample_size(weights: np.ndarray) -> float:
    """(sum w)^2 / (N sum w^2): the share of the frames the weights leave (1 for uniform weights)."""
    return float(weights.sum() ** 2 / max((weights**2).sum(), 1e-12) / len(weights))
