from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots import RobotConfig


@RobotConfig.register_subclass("franka_fr3")
@dataclass(kw_only=True)
class FrankaFR3Config(RobotConfig):
    """A Franka FR3 with the Franka hand, driven through franky-control (libfranka).

    The observation and action layouts are the simulated world's: 7 joint positions (rad) + gripper opening
    width (m) as ``fr3_joint1.pos .. fr3_joint7.pos`` and ``gripper.pos``; cameras under their config names.

    Attributes:
        ip: the FR3's FCI address (for franky-sim on loopback, the address it prints).
        control_hz: rate ``send_action`` is expected at; sets how far one tick may move (see max_joint_speed).
        cameras: LeRobot camera configs by name (``front``, ``left``, ... as in the recorded datasets).
        max_joint_speed: rad/s; a commanded target may move at most ``max_joint_speed / control_hz`` per tick
            from the previous target sent (from the measured joints for the first one). Above the scripted
            experts' 1.2 rad/s, so replaying our recordings does not clamp; the FR3's own limit is 2.62 rad/s
            (joints 1-4).
        max_lead: rad a target may run ahead of the measured joints.
        velocity_feedforward: pass each target with the stream's velocity (the change from the previous target
            times ``control_hz``), reached one tick after it is sent, then come to rest there if no target
            follows. Off (the default), every target is planned to come to rest at it. On, the commanded path
            follows the stream 4.5x closer on franky-sim, but a stream that ends moving passes its last
            target (by 0.011 rad in the replays of BENCHMARKS.md) before it comes back to rest there; off
            until checked on an FR3.
        max_command_deviation: rad the commanded joints (libfranka's ``q_d``) may be from the last target
            sent; beyond it the arm is stopped and ``send_action`` raises (franky's motion no longer follows).
        joint_limit_margin: rad kept inside the FR3's joint limits when clamping.
        relative_dynamics_factor: franky's scaling (0, 1] of its joint velocity, acceleration and jerk limits
            (Panda's, below the FR3's: 2.175 rad/s and, on joint 2, 7.5 rad/s^2); how fast the arm moves is
            set by max_joint_speed. On franky-sim a stream that asks for more than the scaled limits allow
            can run away: of 20 replays started 0.2-0.4 rad off on a busy machine, 2 at 0.5 and none at 1.0
            (BENCHMARKS.md).
        gripper_mode: ``binary`` (a width below ``grasp_threshold`` grasps with ``gripper_force``, above it
            opens) or ``continuous`` (moves to every commanded width that differs by more than 5 mm).
        grasp_threshold: width in m that separates "close" from "open" commands in binary mode.
        gripper_speed: m/s. gripper_force: N, for grasps.
        realtime: require a real-time kernel (libfranka's RealtimeConfig.Enforce); off by default.
        connect_timeout_s: bound on connecting to the robot and the gripper.
        stale_state_s: the state is considered lost when the robot's clock has not advanced for this long.
    """

    ip: str
    control_hz: float = 20.0
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    max_joint_speed: float = 1.5
    max_lead: float = 0.25
    velocity_feedforward: bool = False
    max_command_deviation: float = 0.5
    joint_limit_margin: float = 0.01
    relative_dynamics_factor: float = 1.0
    gripper_mode: str = "binary"
    grasp_threshold: float = 0.04
    gripper_speed: float = 0.1
    gripper_force: float = 20.0
    realtime: bool = False
    connect_timeout_s: float = 5.0
    stale_state_s: float = 0.5

    def __post_init__(self):
        super().__post_init__()
        if not self.ip:
            raise ValueError("robot.ip: expected the FR3's FCI IP address")
        checks = {
            "control_hz": self.control_hz > 0,
            "max_joint_speed": self.max_joint_speed > 0,
            "max_lead": self.max_lead > 0,
            "max_command_deviation": self.max_command_deviation > 0,
            "joint_limit_margin": self.joint_limit_margin >= 0,
            "relative_dynamics_factor": 0 < self.relative_dynamics_factor <= 1,
            "grasp_threshold": 0 <= self.grasp_threshold <= 0.08,
            "gripper_speed": self.gripper_speed > 0,
            "gripper_force": self.gripper_force > 0,
            "connect_timeout_s": self.connect_timeout_s > 0,
            "stale_state_s": self.stale_state_s > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"robot.{name}={getattr(self, name)!r} is out of range")
        if self.gripper_mode not in ("binary", "continuous"):
            raise ValueError(f"robot.gripper_mode={self.gripper_mode!r}: expected 'binary' or 'continuous'")

    @property
    def max_joint_step(self) -> float:
        """rad one tick may move a joint."""
        return self.max_joint_speed / self.control_hz
