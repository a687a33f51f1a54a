"""The FR3 plugin tracking a stream on franky-sim: how closely and how far the arm follows the targets it is
sent. The simulated arm keeps wall time, so these tests run with no other test beside them
(tests/conftest.py, `alone`), as the last module of a run, when the other worker has no more to do."""

import time

import numpy as np
import pytest
from fr3 import action_from, arm, arm_action, joints_at_rest, settle, tick

from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config
from lerobot_ag2manip.sim.env import STATE_NAMES


@pytest.mark.alone
def test_state_reads_and_a_joint_trajectory_is_tracked(robot):
    obs = robot.get_observation()
    assert set(obs) == set(STATE_NAMES)
    assert all(np.isfinite(v) for v in obs.values())
    start = arm(obs)
    # Paced on the arm's clock: franky-sim's runs slow when its loop does not get a core (0.83-0.88 of wall
    # time on a 2-core machine), and a path timed on the wall clock would be judged against a slower arm.
    clock_start, wall_start = robot.controller_time_s, time.monotonic()
    errors = []
    while (elapsed := robot.controller_time_s - clock_start) < 3.0:  # joints 1 and 4 ramp 0.3 rad in 2 s
        target = start + np.r_[0.3, 0, 0, -0.3, 0, 0, 0] * min(1.0, elapsed / 2.0)
        tick(robot, arm_action(obs, target))
        errors.append(np.abs(arm(robot.get_observation()) - target).max())
    rate = (robot.controller_time_s - clock_start) / (time.monotonic() - wall_start)
    settle(robot)
    final_error = np.abs(arm(robot.get_observation()) - target).max()
    median, worst = np.median(errors), np.max(errors)
    print(f"error (rad): median {median:.4f}, max {worst:.4f}, final {final_error:.4f}; arm clock {rate:.2f}")
    assert final_error < 0.01
    assert median < 0.05
    assert robot.clamp_count == 0


@pytest.mark.alone
def test_a_fast_stream_read_between_ticks_ends_at_its_target(robot):
    """LeRobot's loops read an observation before each action. At an expert's speed (1 rad/s) the arm must
    still end where the stream ends and not beyond it (a franky Robot made on another thread than the one
    streaming ran 1.4-1.9 rad past the goal here). Re-planning the unchanged last target every tick passed
    it by 0.005-0.045 rad here and 0.26 rad once in CI; the plugin sends an unchanged target once. Alone:
    with other processes busy, franky-sim's clock runs slow and the wall-paced stream is faster on it."""
    start = arm(robot.get_observation())
    step = np.r_[0.05, 0, 0, -0.05, 0, 0, 0]  # per 20 Hz tick: 1 rad/s on joints 1 and 4, for 0.5 s
    goal = start + 10 * step
    beyond = 0.0
    for k in range(30):
        target = start + min(k, 10) * step
        tick(robot, arm_action(robot.get_observation(), target))
        q = arm(robot.get_observation())
        beyond = max(beyond, float(np.max((q - goal) * np.sign(step), where=step != 0, initial=0.0)))
    settle(robot)
    final = arm(robot.get_observation())
    print(f"fast stream: at most {beyond:.4f} rad beyond the goal, final {np.abs(final - goal).max():.4f}")
    assert np.abs(final - goal).max() < 0.01
    assert beyond < 0.01  # issue 29's aim is 0.005; franky-sim's arm sags 0.0018 holding still
    robot.move_to(start)
    settle(robot)  # the next test reads the arm as still


def _stream_on_the_arm_clock(robot, targets: np.ndarray, hz: float = 20.0) -> tuple[list, list]:
    """Send ``targets`` one per tick of the arm's clock (franky-sim's runs slower than the wall clock);
    returns the measured and the commanded joints' max error against the target sent one tick earlier."""
    measured, commanded = [], []
    clock_start = robot.controller_time_s
    obs = robot.get_observation()
    for k, target in enumerate(targets):
        if k:
            measured.append(np.abs(arm(robot.get_observation()) - targets[k - 1]).max())
            commanded.append(np.abs(robot.commanded_joint_positions() - targets[k - 1]).max())
        robot.send_action(arm_action(obs, target))
        while robot.controller_time_s < clock_start + (k + 1) / hz:
            time.sleep(0.001)
    return measured, commanded


@pytest.mark.alone
def test_the_commanded_joints_follow_the_stream_with_and_without_feedforward(server_ip):
    """A ramp and a sine (0.4 rad/s at most on joints 1 and 4), sent with and without the velocity
    feed-forward: either way the commanded joints are where the stream was one tick earlier (issue 29's aim:
    median 0.01, p95 0.03 rad) and the arm ends at rest at the last target. The measured joints trail the
    command by franky-sim's own joint controller (kv / kp = 0.1 s times the speed)."""
    for feedforward in (False, True):
        robot = FrankaFR3(FrankaFR3Config(ip=server_ip, velocity_feedforward=feedforward))
        robot.connect()
        try:
            start = arm(robot.get_observation())
            direction = np.r_[1.0, 0, 0, -1.0, 0, 0, 0]
            ramp = [start + direction * 0.02 * min(k, 20) for k in range(26)]  # 0.4 rad/s for 1 s
            sine = [start + direction * 0.1 * np.sin(2 * np.pi * k / 32) for k in range(40)]  # 1.6 s period
            robot.move_to(start)
            _, ramp_commanded = _stream_on_the_arm_clock(robot, np.array(ramp))
            robot.move_to(start)
            _, sine_commanded = _stream_on_the_arm_clock(robot, np.array(sine))
        finally:
            robot.disconnect()
        errors = np.array(ramp_commanded + sine_commanded)
        median, p95 = np.median(errors), np.percentile(errors, 95)
        assert median <= 0.01 and p95 <= 0.03, (feedforward, median, p95)
        final = joints_at_rest(server_ip)
        assert np.abs(final - sine[-1]).max() < 0.005, (feedforward, final - sine[-1])
        reset = FrankaFR3(FrankaFR3Config(ip=server_ip))
        reset.connect()
        reset.move_to(start)
        reset.disconnect()


@pytest.mark.alone  # its 5 s deadline
def test_gripper_closes_and_opens(robot):
    obs = robot.get_observation()

    def width_after(command: float) -> float:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            tick(robot, action_from(obs, gripper=command))
            width = robot.get_observation()["gripper.pos"]
            if (command < 0.04 and width < 0.005) or (command >= 0.04 and width > 0.075):
                break
        return width

    assert width_after(0.0) < 0.005
    assert width_after(0.08) > 0.075
