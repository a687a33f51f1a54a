"""The Franka FR3 through franky-control: joint-target streaming with clamping, gripper, cameras."""

from __future__ import annotations

import gc
import logging
import socket
import threading
import time
from functools import cached_property
from typing import Any

import numpy as np
from lerobot.cameras import make_cameras_from_configs
from lerobot.robots import Robot

from lerobot_ag2manip.errors import Ag2ManipError
from lerobot_ag2manip.fileio import Scheduling, set_thread_scheduling, thread_scheduled_as, thread_scheduling
from lerobot_ag2manip.robots.franka_fr3.config_franka_fr3 import FrankaFR3Config
from lerobot_ag2manip.sim.env import ACTION_NAMES, STATE_NAMES
from lerobot_ag2manip.sim.scene import GRIPPER_MAX_WIDTH, fr3_arm_limits

logger = logging.getLogger(__name__)


class FrankaFR3Error(Ag2ManipError):
    """The FR3 (or its connection) failed; the message says what and what was done about it."""


ROBOT_PORT, GRIPPER_PORT = 1337, 1338  # libfranka's TCP command ports on the FR3 (and on franky-sim)
FINISH_TICKS_S = 5.0  # how long disconnect may keep streaming toward the last target asked for
SETTLE_S, SETTLE_TOLERANCE = 2.0, 1e-3  # disconnect's wait for the joints to reach their command (s, rad)


def _check_reachable(ip: str, port: int, timeout_s: float, what: str) -> None:
    """Fail within ``timeout_s`` where libfranka's own connect would hang (its timeout cannot be set). The
    connect itself must then run in the calling thread: a franky Robot made on another thread streams
    motions that run away (franky-sim: the arm driven 2.5 rad past a replay's targets, to a joint limit)."""
    try:
        socket.create_connection((ip, port), timeout=timeout_s).close()
    except OSError as err:
        raise ConnectionError(f"{what}: no answer on port {port} within {timeout_s:.1f} s ({err})") from err


class _GripperWorker:
    """Runs gripper commands one at a time on a thread of its own, always the newest one asked for.

    Gripper commands take hundreds of ms, and franky's Gripper deadlocks when a command is issued while
    another still runs, so ``send_action`` only posts a request here and returns at once.
    """

    def __init__(self, gripper, name: str):
        self._gripper = gripper
        self._request: tuple | None = None
        self._wake = threading.Condition()
        self._closing = False
        self.last_error: Exception | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def post(self, method: str, *args) -> None:
        with self._wake:
            self._request = (method, args)  # a request not yet started is superseded, not queued
            self._wake.notify()

    def _run(self) -> None:
        while True:
            with self._wake:
                while self._request is None and not self._closing:
                    self._wake.wait()
                if self._request is None:
                    return
                method, args = self._request
                self._request = None
            try:
                getattr(self._gripper, method)(*args)
            except Exception as err:  # noqa: BLE001 - surfaced on the next action or at disconnect
                # Without its frames: they hold the gripper, whose connection would then stay open (and
                # the server's gripper busy) until a garbage collection.
                self.last_error = err.with_traceback(None)

    def close(self, timeout_s: float) -> bool:
        """Finish the running command (drop any pending one); False if it did not end in time."""
        with self._wake:
            self._request, self._closing = None, True
            self._wake.notify()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            return False
        self._gripper = None  # the connection closes here, not at the next garbage collection
        return True


class FrankaFR3(Robot):
    """A Franka FR3 with the Franka hand.

    ``send_action`` streams absolute joint targets: each tick the target is clamped to the joint limits, to
    ``max_joint_step`` from the previous target and to ``max_lead`` from the measured joints, then sent as a
    franky motion that preempts the previous one (non-blocking; franky re-plans a jerk-limited trajectory
    from the commanded state); a target equal to the last one sent is not sent again, as the motion running
    already comes to rest there. With ``velocity_feedforward`` the motion reaches the target one tick later at
    the stream's velocity and then comes to rest there; without, it comes to rest at the target directly.
    ``disconnect`` first finishes the stream at the last target asked for (within the same clamps).
    """

    config_class = FrankaFR3Config
    name = "franka_fr3"

    def __init__(self, config: FrankaFR3Config):
        super().__init__(config)
        self.config = config
        self.cameras = make_cameras_from_configs(config.cameras)
        lower, upper = fr3_arm_limits()
        self.joint_lower = lower + config.joint_limit_margin
        self.joint_upper = upper - config.joint_limit_margin
        self._robot = None
        self._gripper = None
        self._gripper_closed: bool | None = None
        self._gripper_target: float | None = None
        self._gripper_worker: _GripperWorker | None = None
        self._control_scheduling: Scheduling | None = None  # what libfranka gave the Robot's thread, if other
        self._last_sent: np.ndarray | None = None  # the rate limit is applied to changes of this
        self._last_asked: np.ndarray | None = None  # within the joint limits; disconnect finishes there
        self._feedforward_limit = np.zeros(7)  # rad/s, set at connect from franky's limits
        self._last_state_time: float | None = None
        self._last_state_wall = 0.0
        self.clamp_count = 0
        self.last_clamp: dict[str, tuple[float, float]] = {}

    # -- features ---------------------------------------------------------------------------------------

    @cached_property
    def observation_features(self) -> dict[str, type | tuple]:
        cams = {name: (cfg.height, cfg.width, 3) for name, cfg in self.config.cameras.items()}
        return {**dict.fromkeys(STATE_NAMES, float), **cams}

    @cached_property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_NAMES, float)

    # -- connection -------------------------------------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        return self._robot is not None and all(cam.is_connected for cam in self.cameras.values())

    @property
    def is_calibrated(self) -> bool:
        return True  # absolute joint encoders: nothing to calibrate

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        self._robot.relative_dynamics_factor = self.config.relative_dynamics_factor
        # franky's planner refuses a waypoint faster than its own limits (Panda's: 2.175 rad/s on joints 1-4,
        # below the FR3's 2.62) times the dynamics factor, with Ruckig error -100.
        limit = np.asarray(self._robot.joint_velocity_limit.get(), dtype=float)
        self._feedforward_limit = 0.95 * self.config.relative_dynamics_factor * limit

    def connect(self, calibrate: bool = True) -> None:
        if self._robot is not None:
            raise FrankaFR3Error(f"{self} is already connected")
        import franky

        realtime = franky.RealtimeConfig.Enforce if self.config.realtime else franky.RealtimeConfig.Ignore
        ip, timeout = self.config.ip, self.config.connect_timeout_s
        _check_reachable(ip, ROBOT_PORT, timeout, f"FR3 at {ip}")
        _check_reachable(ip, GRIPPER_PORT, timeout, f"FR3 gripper at {ip}")
        # The arm serves one client at a time: a franky Robot of an earlier connection that only a reference
        # cycle keeps alive (an exception's traceback holds the frames that had it) would make this connect
        # wait for it forever (seen on franky-sim after a caught FrankaFR3Error).
        gc.collect()
        caller = thread_scheduling()
        try:
            robot = franky.Robot(ip, realtime_config=realtime)
            # libfranka puts the thread that makes the Robot on its real-time scheduler (SCHED_FIFO 99,
            # where the user may) for a 1 kHz control loop it expects to run there. franky runs that loop
            # on a thread of its own, started by each motion and inheriting the starter's scheduling. So the
            # caller's thread goes back to its own, and motions are started under the real-time one: LeRobot's
            # loop, which busy-waits between ticks, took a whole core from every other process
            # (BENCHMARKS.md, "The caller's thread after connect").
            given = thread_scheduling()
            self._control_scheduling = None if given == caller else given  # None: nothing to switch
            set_thread_scheduling(caller)
            gripper = franky.Gripper(ip)
        except Exception as err:
            set_thread_scheduling(caller)
            raise ConnectionError(f"FR3 at {ip}: {err}") from err
        if robot.has_errors:
            logger.warning("FR3 at %s reported errors on connect; running error recovery", ip)
            robot.recover_from_errors()
        self._robot, self._gripper = robot, gripper
        self._gripper_worker = _GripperWorker(gripper, f"{self} gripper")
        try:
            self.configure()
            for cam in self.cameras.values():
                cam.connect()
        except Exception:
            self.disconnect()
            raise
        logger.info("%s connected to %s", self, ip)

    def disconnect(self) -> None:
        """Stop the arm, finish the gripper command, close the cameras; raises ``FrankaFR3Error`` afterwards
        when the last gripper command failed (everything is released first)."""
        errors = []
        if self._robot is not None:
            try:
                self._finish_stream(self._robot)
            except Exception as err:  # noqa: BLE001 - a dead link must not keep the process from cleaning up
                errors.append(f"finishing the stream: {err}")
        robot, self._robot = self._robot, None
        self._gripper = None
        if robot is not None:
            try:
                # The last target is at most max_lead away (0.2 s at full speed): let it finish, with room
                # for a busy machine to run the arm's clock slow, and stop only if it does not.
                if robot.join_motion(timeout=3.0):
                    self._wait_for_joints_to_reach_command(robot)
                else:
                    robot.stop()
            except Exception as err:  # noqa: BLE001 - a dead link must not keep the process from cleaning up
                errors.append(f"stopping the arm: {err}")
        worker, self._gripper_worker = self._gripper_worker, None
        if worker is not None and not worker.close(self.config.connect_timeout_s):
            errors.append(f"the running gripper command did not end within {self.config.connect_timeout_s} s")
        gripper_error = worker.last_error if worker is not None else None
        for cam in self.cameras.values():
            if cam.is_connected:
                cam.disconnect()
        self._gripper_closed = self._gripper_target = self._last_state_time = None
        self._last_sent = self._last_asked = None
        for error in errors:
            logger.warning("%s disconnect: %s", self, error)
        if gripper_error is not None:  # no later send_action will report it: the caller must hear it now
            raise FrankaFR3Error(
                f"FR3 gripper at {self.config.ip}: the last command failed: {gripper_error}"
            ) from gripper_error

    # -- observation ------------------------------------------------------------------------------------

    def _require_connection(self):
        if self._robot is None:
            raise FrankaFR3Error(f"{self} is not connected: call connect() first")
        return self._robot

    def _state(self):
        """The robot's latest state; raises when it stopped updating (link lost)."""
        robot = self._require_connection()
        try:
            state = robot.state
        except Exception as err:
            raise FrankaFR3Error(f"FR3 at {self.config.ip}: reading the state failed: {err}") from err
        now = time.monotonic()
        robot_time = state.time.to_sec()
        if robot_time != self._last_state_time:
            self._last_state_time, self._last_state_wall = robot_time, now
        elif now - self._last_state_wall > self.config.stale_state_s:
            raise FrankaFR3Error(
                f"FR3 at {self.config.ip}: state has not updated for {now - self._last_state_wall:.2f} s "
                "(connection lost?)"
            )
        return state

    def _joint_positions(self) -> np.ndarray:
        """Measured joint positions."""
        return np.asarray(self._state().q, dtype=np.float64)

    @property
    def controller_time_s(self) -> float:
        """The arm controller's clock at the last state (s). The FR3's keeps wall time; franky-sim's advances
        one 1 ms step per loop turn, so it runs slow on a machine too busy for its loop."""
        self._joint_positions()  # the same link check as an observation
        return self._last_state_time

    def commanded_joint_positions(self) -> np.ndarray:
        """The 7 joint positions the controller is commanding now (libfranka's ``q_d``): where the stream's
        motion is, apart from how the arm's own joint controller follows it."""
        return np.asarray(self._state().q_d, dtype=np.float64)

    def get_observation(self) -> dict[str, Any]:
        q = self._joint_positions()
        obs: dict[str, Any] = dict(zip(ACTION_NAMES[:7], q.tolist(), strict=True))
        try:
            obs[ACTION_NAMES[7]] = float(self._gripper.width)
        except Exception as err:
            raise FrankaFR3Error(f"FR3 gripper at {self.config.ip}: reading the width failed: {err}") from err
        for name, cam in self.cameras.items():
            obs[name] = cam.read_latest()
        return obs

    # -- action -----------------------------------------------------------------------------------------

    def move_to(self, joint_positions, timeout_s: float = 30.0) -> None:
        """Blocking move to 7 joint positions (within the limits) at the configured dynamics factor, e.g.
        to a dataset's first state before replaying it. Not for the control loop."""
        import franky

        robot = self._require_connection()
        target = np.clip(np.asarray(joint_positions, dtype=float), self.joint_lower, self.joint_upper)
        if target.shape != (7,) or not np.isfinite(target).all():
            raise ValueError(f"joint_positions={joint_positions!r}: expected 7 finite joint angles (rad)")
        self._surface_motion_errors(robot)
        self._start_motion(robot, franky.JointMotion(target.tolist()))
        self._last_sent = self._last_asked = target
        if not robot.join_motion(timeout=timeout_s):
            robot.stop()
            raise FrankaFR3Error(f"FR3 at {self.config.ip}: move_to did not finish within {timeout_s} s")

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        """Send joint targets and a gripper width; returns what was actually sent (after clamping)."""
        robot = self._require_connection()
        missing = [name for name in ACTION_NAMES if name not in action]
        if missing:
            raise ValueError(f"action is missing {missing}: expected keys {list(ACTION_NAMES)}")
        target = np.array([float(action[name]) for name in ACTION_NAMES])
        bad = np.flatnonzero(~np.isfinite(target))
        if bad.size:
            raise ValueError(f"action[{ACTION_NAMES[bad[0]]}]={target[bad[0]]}: expected a finite number")
        sent = self._stream_to(robot, target[:7])
        width = float(np.clip(target[7], 0.0, GRIPPER_MAX_WIDTH))
        self._command_gripper(width)
        return {**dict(zip(ACTION_NAMES[:7], sent.tolist(), strict=True)), ACTION_NAMES[7]: width}

    def _stream_to(self, robot, target: np.ndarray, log: bool = True) -> np.ndarray:
        """Clamp the 7 joint targets and send them as the stream's next motion; returns what was sent."""
        import franky

        state = self._state()
        current = np.asarray(state.q, dtype=np.float64)
        self._check_command_follows_stream(robot, np.asarray(state.q_d, dtype=np.float64))
        previous = current if self._last_sent is None else self._last_sent
        self._last_asked = np.clip(target, self.joint_lower, self.joint_upper)
        sent = self._clamp(target, current, log)
        self._surface_motion_errors(robot)
        if self._running_motion_ends_at(sent, previous):
            return sent
        if self.config.velocity_feedforward:
            limit = self._feedforward_limit
            velocity = np.clip((sent - previous) * self.config.control_hz, -limit, limit)
            tick = franky.Duration(max(1, round(1000.0 / self.config.control_hz)))
            motion = franky.JointWaypointMotion(
                [
                    franky.JointWaypoint(franky.JointState(sent, velocity), minimum_time=tick),
                    franky.JointWaypoint(franky.JointState(sent)),  # at rest there if no target follows
                ]
            )
        else:
            motion = franky.JointMotion(sent.tolist())
        try:
            self._start_motion(robot, motion)
        except Exception as err:
            raise FrankaFR3Error(f"FR3 at {self.config.ip}: sending the joint target failed: {err}") from err
        return sent

    def _start_motion(self, robot, motion) -> None:
        """``robot.move(motion)``, not waiting; the control thread it starts gets libfranka's scheduling."""
        with thread_scheduled_as(self._control_scheduling):
            robot.move(motion, asynchronous=True)

    @staticmethod
    def _running_motion_ends_at(sent: np.ndarray, previous: np.ndarray) -> bool:
        """True when the target is the one sent before: the motion running already comes to rest there.
        A new motion would be planned from the state franky seeds it with, which franky-sim reports as a
        smoothed finite difference of its command: re-planning a stream's unchanged last target from it
        passed that target by 0.03-0.06 rad (BENCHMARKS.md, "The end of a fast stream")."""
        return bool(np.array_equal(sent, previous))

    def _check_command_follows_stream(self, robot, commanded: np.ndarray) -> None:
        """Stop the arm and raise when the commanded joints are farther than ``max_command_deviation`` from
        the last target sent: franky's motion no longer follows the stream (seen on franky-sim when its loop
        is starved: the command coasted on at 2 rad/s to a joint limit)."""
        import franky

        if self._last_sent is None:
            return
        deviation = np.abs(commanded - self._last_sent)
        joint = int(deviation.argmax())
        if deviation[joint] <= self.config.max_command_deviation:
            return
        self._last_sent = self._last_asked = None  # nothing to finish at disconnect
        outcome = "the arm was stopped"
        try:
            robot.stop()
            try:  # the stopped motion ends as "preempted": consumed here, not raised by the next command
                robot.join_motion(timeout=1.0)
                robot.poll_motion()
            except franky.ControlException:
                pass
            robot.recover_from_errors()
        except Exception as err:  # noqa: BLE001 - the runaway is the error to report
            outcome = f"stopping the arm failed: {err}"
        raise FrankaFR3Error(
            f"FR3 at {self.config.ip}: the commanded {ACTION_NAMES[joint][: -len('.pos')]} is "
            f"{deviation[joint]:.3f} rad from the last target sent (robot.max_command_deviation="
            f"{self.config.max_command_deviation}): the motion ran away; {outcome}"
        )

    @staticmethod
    def _wait_for_joints_to_reach_command(robot) -> None:
        """Wait (at most ``SETTLE_S``) until the measured joints are at the commanded ones: the arm holds
        where it is when the client leaves, and franky-sim's joint controller trails its command by about
        0.1 s times the speed (the FR3's own by far less)."""
        deadline = time.monotonic() + SETTLE_S
        while time.monotonic() < deadline:
            state = robot.state
            if np.abs(np.asarray(state.q) - np.asarray(state.q_d)).max() < SETTLE_TOLERANCE:
                return
            time.sleep(0.01)

    def _finish_stream(self, robot) -> None:
        """Keep streaming the last target asked for, at ``control_hz`` and within the clamps, until it is the
        one sent (a lagging arm leaves the last targets cut short by ``max_lead``)."""
        for _ in range(round(FINISH_TICKS_S * self.config.control_hz)):
            if self._last_asked is None or np.abs(self._last_asked - self._last_sent).max() < 1e-9:
                return
            self._stream_to(robot, self._last_asked, log=False)
            time.sleep(1.0 / self.config.control_hz)
        logger.warning("%s: the last target was not reached within %.0f s of streaming", self, FINISH_TICKS_S)

    def _clamp(self, target: np.ndarray, current: np.ndarray, log: bool = True) -> np.ndarray:
        step, lead = self.config.max_joint_step, self.config.max_lead
        reference = current if self._last_sent is None else self._last_sent
        sent = np.clip(target, self.joint_lower, self.joint_upper)
        sent = np.clip(sent, reference - step, reference + step)
        sent = np.clip(sent, current - lead, current + lead)
        self._last_sent = sent
        if not log:
            return sent
        clamped = np.flatnonzero(np.abs(sent - target) > 1e-9)
        self.last_clamp = {ACTION_NAMES[i]: (float(target[i]), float(sent[i])) for i in clamped}
        if clamped.size:
            self.clamp_count += 1
            logger.warning(
                "%s clamped %s (asked -> sent, rad): %s",
                self,
                ", ".join(self.last_clamp),
                {k: (round(a, 4), round(b, 4)) for k, (a, b) in self.last_clamp.items()},
            )
        return sent

    def _surface_motion_errors(self, robot) -> None:
        """A libfranka reflex (collision, limit violation) ends the running motion with an error: recover
        the robot so it can move again, then raise so the caller knows the command did not execute. The
        aborted motion's target is forgotten: the next one is sent even if it is the same, and disconnect
        does not move an arm that a reflex stopped."""
        cause = None
        try:
            robot.poll_motion()
            problem = "robot reported errors" if robot.has_errors else None
        except Exception as err:
            problem, cause = f"motion aborted by libfranka ({err})", err
        if problem is None:
            return
        self._last_sent = self._last_asked = None
        recovered = robot.recover_from_errors()
        raise FrankaFR3Error(
            f"FR3 at {self.config.ip}: {problem}; error recovery {'succeeded' if recovered else 'FAILED'}"
        ) from cause

    def _command_gripper(self, width: float) -> None:
        """Post a gripper command when the commanded state changes (each takes hundreds of ms)."""
        cfg, worker = self.config, self._gripper_worker
        if worker.last_error is not None:
            error, worker.last_error = worker.last_error, None
            raise FrankaFR3Error(f"FR3 gripper at {cfg.ip}: the last command failed: {error}")
        if cfg.gripper_mode == "binary":
            close = width < cfg.grasp_threshold
            if close == self._gripper_closed:
                return
            self._gripper_closed = close
            if close:
                # Grasp anything between fully closed and fully open, with the configured force.
                worker.post("grasp", 0.0, cfg.gripper_speed, cfg.gripper_force, 0.0, GRIPPER_MAX_WIDTH)
            else:
                worker.post("move", GRIPPER_MAX_WIDTH, cfg.gripper_speed)
        elif self._gripper_target is None or abs(width - self._gripper_target) > 0.005:
            self._gripper_target = width
            worker.post("move", width, cfg.gripper_speed)
