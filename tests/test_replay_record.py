"""``ag2manip-replay-record`` against franky-sim: a recording of the simulated world replayed on the arm with
a ``video_file`` camera standing in for a real one, into a dataset that loads and that ``ag2manip-mask``
takes; the pre-flight check; a fault mid-episode."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli import run_cli
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.datasets.replay_record import (
    SUMMARY_FILE,
    ReplayFaultError,
    SourceEpisodes,
    preflight,
    read_source,
    replay_and_record,
)
from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config
from lerobot_ag2manip.robots.franka_fr3.sim_server import FrankySimServer
from lerobot_ag2manip.scripts.mask import MaskConfig
from lerobot_ag2manip.scripts.mask import run as mask_run
from lerobot_ag2manip.scripts.replay_record import ReplayRecordConfig, run
from lerobot_ag2manip.sim.env import STATE_NAMES
from lerobot_ag2manip.sim.scene import fr3_arm_limits

REPO = "local/ag2manip_PushDrawer"
# franky-sim addresses of this module's own (test_franka_fr3 counts up from 127.0.0.20)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """Two PushDrawer expert episodes recorded in the simulated world (no object state: a real arm's data)."""
    root = tmp_path_factory.mktemp("replay") / "push_drawer"
    record("PushDrawer", 2, root, cameras="front", image_height=48, image_width=64, progress=False,
           environment_state=False)  # fmt: skip
    return root


@pytest.fixture(scope="module")
def camera_video(tmp_path_factory):
    path = tmp_path_factory.mktemp("camera") / "front.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 20, (64, 48))
    for i in range(40):
        writer.write(np.full((48, 64, 3), (i * 6) % 256, np.uint8))
    writer.release()
    return path


def _camera_flag(video) -> str:
    return f"--robot.cameras={{front: {{type: video_file, path: {video}, width: 64, height: 48, fps: 20}}}}"


def test_replay_record_writes_a_dataset_that_loads_and_masks(source, camera_video, tmp_path):
    out = tmp_path / "fr3_push_drawer"
    with FrankySimServer("127.0.1.61") as ip:
        proc = run_cli(
            [
                "ag2manip-replay-record",
                f"--dataset_root={source}",
                f"--output_dir={out}",
                "--robot.type=franka_fr3",
                f"--robot.ip={ip}",
                _camera_flag(camera_video),
                "--episodes=[1]",
                "--progress=false",
            ],
            tmp_path,
        )
    assert json.loads(proc.stdout.strip().splitlines()[-1])["episodes_kept"] == 1
    recorded = LeRobotDataset("local/replay_source_fr3_replay", root=out)
    original = LeRobotDataset(REPO, root=source, episodes=[1])
    assert recorded.meta.total_episodes == 1 and recorded.num_frames == original.num_frames
    assert recorded.meta.features["observation.state"]["names"] == list(STATE_NAMES)
    assert recorded.meta.robot_type == "franka_fr3"
    frame = recorded[10]
    assert frame["observation.images.front"].shape == (3, 48, 64)
    assert frame["task"] == original[10]["task"]
    # Each recorded state trails the action sent a tick earlier by franky-sim's lag (its joint controller:
    # 0.1 s times the speed; BENCHMARKS.md): 0.06 rad median on an idle machine, 0.12-0.17 beside three busy
    # processes (when 35 of 107 ticks were clamped), never more than the plugin's lead clamp. The actions
    # recorded are those sent: the source's, except where that clamp held a lagging arm back.
    summary = json.loads((out / SUMMARY_FILE).read_text())
    for episode in summary["episodes"]:
        assert episode["tracking_error_rad"]["median"] < 0.15, episode
        assert episode["tracking_error_rad"]["max"] < FrankaFR3Config.max_lead + 0.05, episode
    sent = np.stack([recorded[i]["action"].numpy() for i in range(recorded.num_frames)])
    asked = np.stack([original[i]["action"].numpy() for i in range(original.num_frames)])
    differs = np.abs(sent - asked).max(axis=1) > 1e-4
    assert differs.sum() == sum(e["ticks_clamped"] for e in summary["episodes"]) < 0.2 * len(sent)
    mask_out = tmp_path / "agnostic"
    mask_run(
        MaskConfig(
            input_root=out,
            output_dir=mask_out,
            repo_id="local/replay_source_fr3_replay",
            masker="robot_silhouette",
            scene_cameras="PushDrawer",
        )
    )
    masked = LeRobotDataset("local/replay_source_fr3_replay", root=mask_out)
    assert masked.num_frames == recorded.num_frames


def _source_with(actions: np.ndarray, fps: int = 20) -> SourceEpisodes:
    start = np.r_[actions[0], 0.0]
    return SourceEpisodes(
        root="src", repo_id=REPO, fps=fps, episodes=[3], actions=[actions], start_states=[start], tasks=["t"]
    )


def test_preflight_refuses_an_episode_beyond_a_limit_and_names_the_frame():
    lower, upper = fr3_arm_limits()
    home = np.r_[0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.8, 0.04]
    ok = np.tile(home, (10, 1))
    preflight(_source_with(ok), lower, upper, 1.5)
    beyond = ok.copy()
    beyond[6:, 3] = -0.13  # fr3_joint4's upper limit is -0.1518
    beyond[4, 3], beyond[5, 3] = -0.16, -0.15
    with pytest.raises(ValueError, match=r"src episode 3 frame 5: fr3_joint4.pos=-0.1500 rad is outside"):
        preflight(_source_with(beyond), lower, upper, 10.0)
    fast = ok.copy()
    fast[7:, 0] = 0.2  # 0.2 rad in one frame at 20 fps = 4 rad/s
    with pytest.raises(ValueError, match=r"frame 7: fr3_joint1.pos moves 0.2000 rad in a frame, above"):
        preflight(_source_with(fast), lower, upper, 1.5)
    broken = ok.copy()
    broken[2, 5] = np.nan
    with pytest.raises(ValueError, match="frame 2: fr3_joint6.pos is nan"):
        preflight(_source_with(broken), lower, upper, 1.5)


def test_bad_input_is_refused_in_one_line_before_the_arm_is_contacted(source, tmp_path):
    robot = FrankaFR3Config(ip="127.0.1.63")  # no server there: every refusal comes first
    cases = [
        ({"dataset_root": tmp_path, "output_dir": tmp_path / "o"}, "expected a LeRobotDataset"),
        ({"dataset_root": source, "output_dir": tmp_path}, "already exists"),
        ({"dataset_root": source, "output_dir": tmp_path / "o", "episodes": [5]}, "in 0..1"),
        ({"dataset_root": source, "output_dir": tmp_path / "o", "robot": None}, "--robot.type=franka_fr3"),
    ]
    for flags, message in cases:
        with pytest.raises(ValueError, match=message):
            run(ReplayRecordConfig(**{"robot": robot, **flags}))
    proc = subprocess.run(
        [str(Path(sys.executable).parent / "ag2manip-replay-record"), f"--dataset_root={source}",
         f"--output_dir={tmp_path / 'o'}", "--robot.type=franka_fr3", "--robot.ip=127.0.1.63",
         "--robot.control_hz=30"],
        capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=300,
    )  # fmt: skip
    assert proc.returncode != 0 and proc.stderr.strip().splitlines() == [
        "ag2manip-replay-record: robot.control_hz=30.0: the dataset is at 20 fps; pass --robot.control_hz=20"
    ], proc.stderr[-2000:]
    assert not (tmp_path / "o").exists()


class _ServerDiesAt(FrankaFR3):
    """The FR3 plugin on a server that is stopped after ``ticks`` actions (a real lost link)."""

    def __init__(self, config, server, ticks):
        super().__init__(config)
        self._server, self._ticks = server, ticks

    def send_action(self, action):
        self._ticks -= 1
        if self._ticks == 0:
            self._server.stop()
        return super().send_action(action)


def test_a_fault_mid_episode_keeps_the_finished_episodes(source, tmp_path):
    src = read_source(source)
    out = tmp_path / "out"
    server = FrankySimServer("127.0.1.64")
    ip = server.start()
    try:
        robot = _ServerDiesAt(FrankaFR3Config(ip=ip, stale_state_s=0.5), server, len(src.actions[0]) + 20)
        expected = r"stopped at episode 1 frame \d+: .*kept 1 finished episodes"
        with pytest.raises(ReplayFaultError, match=expected):
            replay_and_record(robot, src, out, progress=False)
    finally:
        server.stop()
    kept = LeRobotDataset("local/replay_source_fr3_replay", root=out)
    assert kept.meta.total_episodes == 1 and kept.num_frames == len(src.actions[0])
    assert json.loads((out / SUMMARY_FILE).read_text())["fault"].startswith("episode 1 frame")
    assert not (tmp_path / ".out.partial").exists()
