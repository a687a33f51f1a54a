"""Copies of a LeRobotDataset that keep less of it, through LeRobot's own dataset tools, each built beside its
target and moved into place when complete (an existing finished copy is kept)."""

from __future__ import annotations

import shutil
from pathlib import Path

from lerobot.utils.constants import OBS_ENV_STATE

from lerobot_ag2manip.fileio import normal_scheduling, partial_dir, swap_into_place


def _build(out: Path, make) -> Path:
    if (out / "meta" / "info.json").is_file():
        return out
    partial = partial_dir(out)
    shutil.rmtree(partial, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    make(partial)
    normal_scheduling()  # LeRobot's dataset tools re-encode videos
    swap_into_place(partial, out)
    return out


def first_episodes(source: Path, out: Path, episodes: int, repo_id: str) -> Path:
    """The first ``episodes`` episodes of the dataset at ``source`` (LeRobot's ``delete_episodes``, which
    re-encodes the video files that held the dropped episodes too)."""
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id, root=source)
    total = dataset.meta.total_episodes
    if not 1 <= episodes < total:
        raise ValueError(f"episodes={episodes}: expected 1 to {total - 1} of the {total} in {source}")
    return _build(out, lambda tmp: delete_episodes(dataset, list(range(episodes, total)), tmp, repo_id))


def without_environment_state(source: Path, out: Path, repo_id: str) -> Path:
    """The dataset without ``observation.environment_state`` (LeRobot's ``remove_feature``): LeRobot's ACT and
    Diffusion take every ``observation.*`` feature as an input, and the real arm has no such sensor."""
    from lerobot.datasets.dataset_tools import remove_feature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id, root=source)
    if OBS_ENV_STATE not in dataset.meta.features:
        raise ValueError(f"{source} has no {OBS_ENV_STATE} to remove")
    return _build(out, lambda tmp: remove_feature(dataset, OBS_ENV_STATE, tmp))
