"""``ag2manip-replay-record``: play a retargeted dataset's episodes on the FR3 and record its cameras and
state as a new LeRobotDataset (for ``ag2manip-mask``, ``ag2manip-annotate`` and ``lerobot-train``):

    ag2manip-replay-record --dataset_root=outputs/learn_PushDrawer/dataset --output_dir=data/fr3_drawer \\
        --robot.type=franka_fr3 --robot.ip=172.16.0.2 \\
        --robot.cameras="{front: {type: opencv, index_or_path: 0, width: 128, height: 128, fps: 30}}"
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from lerobot.robots import RobotConfig

from lerobot_ag2manip.cameras import video_file  # noqa: F401  registers the camera type video_file
from lerobot_ag2manip.datasets.replay_record import read_source, replay_and_record
from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config
from lerobot_ag2manip.scripts import console_script, parse_flags


@dataclass
class ReplayRecordConfig:
    """Flags of ``ag2manip-replay-record``.

    Attributes:
        dataset_root: the LeRobotDataset of FR3 joint targets to replay (``ag2manip-learn``'s ``dataset/``,
            ``ag2manip-retarget``'s output, or a recording of the simulated world).
        output_dir: where the recorded dataset goes (must not exist; built beside it and moved into place).
        robot: ``--robot.type=franka_fr3`` and its flags; its cameras are recorded under their names, and its
            ``control_hz`` must be the dataset's fps.
        episodes: the source episodes to play, in order (default: all).
        repo_id: the recorded dataset's repo id (default: ``local/replay_source_fr3_replay``).
        progress: show a progress bar.
    """

    dataset_root: Path | None = None
    output_dir: Path | None = None
    robot: RobotConfig | None = None
    episodes: list[int] | None = None
    repo_id: str | None = None
    progress: bool = True


def run(cfg: ReplayRecordConfig) -> dict:
    if cfg.dataset_root is None or cfg.output_dir is None:
        raise ValueError("pass --dataset_root=DIR (the dataset to replay) and --output_dir=DIR (a new one)")
    if not isinstance(cfg.robot, FrankaFR3Config):
        raise ValueError(f"robot: expected --robot.type=franka_fr3 --robot.ip=..., got {cfg.robot!r}")
    source = read_source(cfg.dataset_root, cfg.episodes)
    if cfg.robot.control_hz != source.fps:
        raise ValueError(
            f"robot.control_hz={cfg.robot.control_hz}: the dataset is at {source.fps} fps; pass "
            f"--robot.control_hz={source.fps}"
        )
    return replay_and_record(FrankaFR3(cfg.robot), source, cfg.output_dir, cfg.repo_id, cfg.progress)


@console_script("ag2manip-replay-record")
def main() -> None:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    summary = run(parse_flags(ReplayRecordConfig))
    print(json.dumps({k: summary[k] for k in ("output_dir", "episodes_kept", "source_episodes")}))


if __name__ == "__main__":
    main()
