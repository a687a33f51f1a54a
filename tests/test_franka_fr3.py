"""The FR3 robot plugin against franky-sim's libfranka-protocol server on loopback (no robot needed).

Every server a test starts is killed by its process-group id when the test (or module) ends."""

import gc
import os
import resource
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli import run_cli
from fr3 import action_from, arm, arm_action, joints_at_rest, settle, start_server, tick
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_ag2manip.cameras.video_file import VideoFileCamera, VideoFileCameraConfig
from lerobot_ag2manip.datasets.recorder import dataset_features, record
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.modeling_encoder import random_encoder
from lerobot_ag2manip.fileio import thread_scheduling
from lerobot_ag2manip.policies.ag2manip_awr import Ag2ManipAWRConfig
from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config, FrankaFR3Error
from lerobot_ag2manip.sim.env import STATE_NAMES

# The simulated arm keeps wall time: a test that checks how closely it tracks a path, or how fast, runs with
# no other test beside it (tests/conftest.py, `alone`). The others share the machine, the CLI replay and
# rollout too: their checks allow a busy machine's dropped ticks, and most of their time is start-up.


def test_features_have_the_simulated_world_layout(tmp_path):
    video = tmp_path / "cam.mp4"
    _write_video(video, 10)
    cfg = FrankaFR3Config(
        ip="127.0.0.1", cameras={"front": VideoFileCameraConfig(path=video, fps=20, width=64, height=48)}
    )
    robot = FrankaFR3(cfg)
    recorded = dataset_features(["front"], 48, 64)
    assert list(robot.action_features) == recorded["action"]["names"]
    state = [k for k, v in robot.observation_features.items() if v is float]
    assert state == recorded["observation.state"]["names"] == list(STATE_NAMES)
    assert robot.observation_features["front"] == recorded["observation.images.front"]["shape"]
    assert not robot.is_connected


@pytest.mark.parametrize(
    "field, value",
    [
        ("ip", ""),
        ("control_hz", 0),
        ("relative_dynamics_factor", 1.5),
        ("gripper_mode", "x"),
        ("max_command_deviation", 0.0),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=f"robot.{field}"):
        FrankaFR3Config(**{"ip": "127.0.0.1", field: value})


def _thread_schedulers() -> dict[int, int]:
    """This process's threads by id, with their scheduling policy (``/proc/self/task/*/stat``, field 41)."""
    policies = {}
    for stat in Path("/proc/self/task").glob("*/stat"):
        fields = stat.read_text().rsplit(")", 1)[1].split()
        policies[int(stat.parent.name)] = int(fields[38])  # fields from the 3rd on
    return policies


def test_the_callers_thread_keeps_its_scheduler_and_the_control_loop_runs_real_time(server_ip):
    """libfranka puts the thread that makes the Robot on SCHED_FIFO 99 where the user may (root here): the
    whole of LeRobot's loop ran real-time, busy-waiting between ticks on a core no other process then got.
    The plugin gives the caller its scheduler back; the control loop that franky starts per motion runs
    real-time."""
    before = thread_scheduling()
    robot = FrankaFR3(FrankaFR3Config(ip=server_ip))
    robot.connect()
    try:
        assert thread_scheduling() == before
        obs = robot.get_observation()
        robot.send_action(action_from(obs, fr3_joint1=obs["fr3_joint1.pos"] + 0.05))
        others = [policy for tid, policy in _thread_schedulers().items() if tid != threading.get_native_id()]
        assert thread_scheduling() == before
        # where the user may raise a thread's priority (root, as CI runs, or an rtprio limit), libfranka does
        may = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0
        assert (os.SCHED_FIFO if may else before[0]) in others, others
    finally:
        robot.disconnect()
    assert thread_scheduling() == before


def test_a_pause_mid_stream_rests_at_the_last_target_then_the_stream_goes_on(robot):
    """A stream that stops sending for longer than a tick leaves the arm at rest at the last target (each
    target is planned to come to rest there), and picks up again from there."""
    obs = robot.get_observation()
    start = arm(obs)
    step = np.r_[0.02, 0, 0, -0.02, 0, 0, 0]  # 0.4 rad/s on joints 1 and 4
    for k in range(1, 11):
        tick(robot, arm_action(obs, start + k * step))
    settle(robot, 1.0)  # the pause
    paused = arm(robot.get_observation())
    assert np.abs(paused - (start + 10 * step)).max() < 0.005, paused - (start + 10 * step)
    for k in range(11, 21):
        tick(robot, arm_action(obs, start + k * step))
    settle(robot, 1.0)
    assert np.abs(arm(robot.get_observation()) - (start + 20 * step)).max() < 0.005
    robot.move_to(start)


def test_disconnect_finishes_the_stream_at_the_last_target(server_ip):
    """A target farther than one tick may move is cut to the speed clamp; disconnect keeps streaming it
    (within the clamps) until it is reached, then leaves the arm at rest there."""
    robot = FrankaFR3(FrankaFR3Config(ip=server_ip))
    robot.connect()
    obs = robot.get_observation()
    start = arm(obs)
    goal = start + np.r_[0.3, 0, 0, -0.3, 0, 0, 0]
    sent = robot.send_action(arm_action(obs, goal))
    assert abs(sent["fr3_joint1.pos"] - goal[0]) > 0.2  # cut to one tick's move
    robot.disconnect()
    assert np.abs(joints_at_rest(server_ip) - goal).max() < 0.005
    robot.connect()
    robot.move_to(start)
    robot.disconnect()


def test_a_command_that_runs_away_stops_the_arm_with_a_clear_error(server_ip):
    """franky's motion that no longer follows the stream (on franky-sim: its planner seeded from a starved
    simulator, BENCHMARKS.md) is stopped at the next tick. Here a bound far below a fast stream's lag trips
    it, so the check runs on a real motion."""
    robot = FrankaFR3(FrankaFR3Config(ip=server_ip, max_command_deviation=0.002))
    robot.connect()
    try:
        obs = robot.get_observation()
        start = arm(obs)
        with pytest.raises(
            FrankaFR3Error, match=r"fr3_joint1 is 0\.\d+ rad from the last target sent.*arm was stopped"
        ):
            for k in range(1, 20):
                tick(robot, arm_action(obs, start + np.r_[0.05 * k, 0, 0, 0, 0, 0, 0]))
        settle(robot, 0.3)
        before = arm(robot.get_observation())
        settle(robot, 0.2)
        assert np.abs(arm(robot.get_observation()) - before).max() < 1e-3  # at rest
        robot.move_to(start)
    finally:
        robot.disconnect()


def _run_away_and_keep_the_error(ip: str) -> None:
    robot = FrankaFR3(FrankaFR3Config(ip=ip, max_command_deviation=0.002))
    robot.connect()
    obs = robot.get_observation()
    start = arm(obs)
    kept = None
    try:
        for k in range(1, 20):
            tick(robot, arm_action(obs, start + np.r_[0.05 * k, 0, 0, 0, 0, 0, 0]))
    except FrankaFR3Error as err:
        kept = err  # its traceback holds this frame, which holds it: a cycle that outlives the call
    assert kept is not None, "the runaway guard did not trip"
    robot.move_to(start)
    robot.disconnect()


def test_a_connect_after_an_error_kept_in_a_reference_cycle_does_not_wait_for_the_old_client():
    """The arm serves one client at a time; an exception's traceback holds the frames that had the franky
    Robot, and a caught error kept in a reference cycle held the old connection open until a garbage
    collection, so the next connect waited forever. A watchdog stops the server after 20 s: a hang fails the
    test instead of the suite."""
    server = start_server()
    watchdog = threading.Timer(20.0, server.stop)
    gc.disable()
    try:
        _run_away_and_keep_the_error(server.ip)
        watchdog.start()
        again = FrankaFR3(FrankaFR3Config(ip=server.ip))
        again.connect()
        again.disconnect()
        assert watchdog.is_alive(), "connect waited for the old client until the watchdog stopped the server"
    finally:
        watchdog.cancel()
        gc.enable()
        server.stop()


def test_out_of_limit_and_too_large_commands_are_clamped(robot):
    obs = robot.get_observation()
    sent = robot.send_action(action_from(obs, fr3_joint4=0.5))  # FR3 joint 4 range is [-3.04, -0.15]
    assert "fr3_joint4.pos" in robot.last_clamp
    assert sent["fr3_joint4.pos"] <= robot.joint_upper[3] + 1e-9
    # from the joints measured at the send, which differ from obs by the resting arm's jitter (1e-7 rad)
    assert sent["fr3_joint4.pos"] - obs["fr3_joint4.pos"] <= robot.config.max_joint_step + 1e-6
    before = robot.clamp_count
    sent = robot.send_action(action_from(obs, fr3_joint1=obs["fr3_joint1.pos"] + 1.0))
    assert robot.clamp_count == before + 1
    assert set(robot.last_clamp) >= {"fr3_joint1.pos"}
    assert sent["fr3_joint1.pos"] == pytest.approx(
        obs["fr3_joint1.pos"] + robot.config.max_joint_step, abs=1e-6
    )
    with pytest.raises(ValueError, match=r"action\[fr3_joint2.pos\]=nan"):
        robot.send_action(action_from(obs, fr3_joint2=float("nan")))
    with pytest.raises(ValueError, match="missing"):
        robot.send_action({"fr3_joint1.pos": 0.0})
    robot.move_to(arm(obs))


def test_wrong_ip_fails_fast_and_cleanly():
    robot = FrankaFR3(FrankaFR3Config(ip="127.0.0.254", connect_timeout_s=2.0))
    start = time.monotonic()
    with pytest.raises(ConnectionError, match="FR3 at 127.0.0.254"):
        robot.connect()
    assert time.monotonic() - start < 3.0
    assert not robot.is_connected
    with pytest.raises(FrankaFR3Error, match="not connected"):
        robot.get_observation()


def test_server_that_stops_mid_motion_gives_a_clear_error():
    server = start_server()
    ip = server.ip
    try:
        robot = FrankaFR3(FrankaFR3Config(ip=ip, stale_state_s=0.5))
        robot.connect()
        obs = robot.get_observation()
        for k in range(5):
            tick(robot, action_from(obs, fr3_joint1=obs["fr3_joint1.pos"] + 0.03 * k))
        server.stop()
        start = time.monotonic()
        with pytest.raises(FrankaFR3Error, match=f"FR3 (gripper )?at {ip}"):
            for _ in range(100):
                tick(robot, action_from(obs, fr3_joint1=obs["fr3_joint1.pos"] + 0.15))
                robot.get_observation()
        assert time.monotonic() - start < 5.0
        start = time.monotonic()
        try:  # a gripper command cut off by the dead link is reported here, after everything is released
            robot.disconnect()
        except FrankaFR3Error as err:
            assert f"FR3 gripper at {ip}: the last command failed" in str(err)
        assert time.monotonic() - start < 8.0
        assert not robot.is_connected
    finally:
        server.stop()


def test_a_failed_last_gripper_command_is_reported_at_disconnect(server_ip, monkeypatch):
    import franky

    class JammedGripper(franky.Gripper):  # the hardware fault the simulator cannot produce
        def move(self, *args):
            raise RuntimeError("gripper jammed")

    monkeypatch.setattr(franky, "Gripper", JammedGripper)
    robot = FrankaFR3(FrankaFR3Config(ip=server_ip, gripper_mode="continuous"))
    robot.connect()
    obs = robot.get_observation()
    robot.send_action(action_from(obs, gripper=0.02))  # the last command: nothing after it would report it
    expected = f"FR3 gripper at {server_ip}: the last command failed: gripper jammed"
    with pytest.raises(FrankaFR3Error, match=expected):
        robot.disconnect()
    assert not robot.is_connected
    after = FrankaFR3(FrankaFR3Config(ip=server_ip, connect_timeout_s=5.0))
    after.connect()  # the jammed robot released its gripper at disconnect: the server's gripper answers
    after.disconnect()


def _write_video(path: Path, frames: int, size=(64, 48)) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 20, size)
    for i in range(frames):
        writer.write(np.full((size[1], size[0], 3), (i * 20) % 256, np.uint8))
    writer.release()


def test_video_file_camera_loops_at_its_rate(tmp_path):
    video = tmp_path / "cam.mp4"
    _write_video(video, 5, size=(32, 24))
    cam = VideoFileCamera(VideoFileCameraConfig(path=video, fps=50, width=16, height=12))
    cam.connect()
    try:
        frames = []
        for _ in range(8):
            frames.append(cam.read())
            time.sleep(0.04)
        assert frames[0].shape == (12, 16, 3) and frames[0].dtype == np.uint8
        assert len({int(f.mean()) for f in frames}) >= 3  # it advances, and keeps going past the 5th frame
    finally:
        cam.disconnect()
    with pytest.raises(ValueError, match="expected an existing video file"):
        VideoFileCameraConfig(path=tmp_path / "missing.mp4", fps=20, width=16, height=12)


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("fr3") / "push_drawer"
    # Data for the real arm: no simulator object state, which plain ACT would otherwise take as an input.
    record(
        "PushDrawer",
        1,
        root,
        cameras="front",
        image_height=48,
        image_width=64,
        progress=False,
        environment_state=False,
    )
    return root


@pytest.mark.slow
def test_lerobot_replay_plays_a_simulated_recording_on_the_arm(server_ip, sim_recording, tmp_path):
    last = LeRobotDataset("local/ag2manip_PushDrawer", root=sim_recording)[-1]["action"].numpy()[:7]
    before = joints_at_rest(server_ip)
    run_cli(
        [
            "lerobot-replay",
            "--robot.type=franka_fr3",
            f"--robot.ip={server_ip}",
            "--dataset.repo_id=local/ag2manip_PushDrawer",
            f"--dataset.root={sim_recording}",
            "--dataset.episode=0",
        ],
        tmp_path,
    )
    # From a start 0.3+ rad away, the arm ends at rest at the recording's last action: disconnect finishes
    # the stream there (the last ticks' targets are cut short when the arm lags the stream).
    after = joints_at_rest(server_ip)
    assert np.abs(before - last).max() > 0.3
    assert np.abs(after - last).max() < 0.005, after - last


@pytest.mark.slow
def test_lerobot_rollout_runs_a_policy_checkpoint(server_ip, sim_recording, tmp_path):
    """An ag2manip_awr checkpoint as lerobot-train writes it (weights, config, processors with the dataset's
    statistics; lerobot-train itself: tests/test_lerobot_integration.py, tests/test_learn.py). The robot
    side is the same for any LeRobot policy."""
    random_encoder(EncoderConfig(embedding_dim=32, image_size=48)).save_pretrained(tmp_path / "encoder")
    meta = LeRobotDatasetMetadata("local/ag2manip_PushDrawer", root=sim_recording)
    config = Ag2ManipAWRConfig(
        encoder_path=str(tmp_path / "encoder"), hidden_dim=64, weighting="uniform", device="cpu"
    )
    checkpoint = tmp_path / "pretrained_model"
    make_policy(config, ds_meta=meta).save_pretrained(checkpoint)
    for processor in make_pre_post_processors(config, dataset_stats=meta.stats):
        processor.save_pretrained(checkpoint)
    video = tmp_path / "front.mp4"
    _write_video(video, 40)
    run_cli(
        [
            "lerobot-rollout",
            f"--policy.path={checkpoint}",
            "--robot.type=franka_fr3",
            f"--robot.ip={server_ip}",
            f"--robot.cameras={{front: {{type: video_file, path: {video}, width: 64, height: 48, fps: 20}}}}",
            "--task=push the drawer closed",
            "--strategy.type=episodic",
            "--strategy.reset_to_initial_position=false",
            "--dataset.repo_id=local/rollout_fr3",
            f"--dataset.root={tmp_path / 'rollout'}",
            "--dataset.single_task=push the drawer closed",
            "--dataset.fps=20",
            "--dataset.num_episodes=1",
            "--dataset.episode_time_s=2",
            "--dataset.reset_time_s=0",
            "--dataset.push_to_hub=false",
            "--fps=20",
            "--play_sounds=false",
        ],
        tmp_path,
    )
    # LeRobot recorded what the policy asked every tick (before the robot's clamps) and the joints measured
    # before it: the arm followed the asks, a tick behind (the next measurement within a tick's step and the
    # lead clamp of the ask). Where the arm is after the command is not checked: LeRobot's loop may send a
    # few unrecorded actions after the episode's last frame (0.56 rad away on joint 4 seen twice).
    rollout = LeRobotDataset("local/rollout_fr3", root=tmp_path / "rollout")
    # 2 s at 20 Hz is 40 ticks; LeRobot's loop keeps wall time and drops ticks on a busy machine (21 seen
    # beside two training jobs), never adds any.
    assert 20 <= rollout.num_frames <= 40
    actions = np.stack([rollout[i]["action"].numpy() for i in range(rollout.num_frames)])
    states = np.stack([rollout[i]["observation.state"].numpy() for i in range(rollout.num_frames)])
    config = FrankaFR3Config(ip=server_ip)
    assert np.isfinite(actions).all()
    behind = np.abs(states[1:, :7] - actions[:-1, :7]).max(axis=1)  # the next measurement against the ask
    assert (
        np.median(behind) < config.max_joint_step and behind.max() < config.max_lead + config.max_joint_step
    )
    assert np.abs(states[-1, :7] - states[0, :7]).max() > 0.01  # the policy moved the arm
