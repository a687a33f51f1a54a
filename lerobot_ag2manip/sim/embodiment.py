"""Who acts in a scene: the Franka FR3 (the robot) or a floating human hand (the stand-in for human videos).

An embodiment attaches its bodies to a scene spec, says which geoms are the agent (for masks and
agent-hidden renders), defines the action and state vectors, and turns one action into physics steps.
``Ag2ManipEnv(task, embodiment=...)`` is the same scene either way.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from lerobot_ag2manip.sim.scene import (
    ARM_JOINTS,
    GRIPPER_MAX_WIDTH,
    HOME_ARM_QPOS,
    RobotIndex,
    attach_fr3,
    robot_index,
    width_to_ctrl,
)

if TYPE_CHECKING:
    from lerobot_ag2manip.sim.tasks import TaskSpec

EMBODIMENTS = ("fr3", "hand")


class Embodiment(abc.ABC):
    """The agent of a scene. Subclasses fill the class attributes and the abstract methods."""

    name: str
    robot_type: str  # stored in LeRobotDataset metadata
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    agent_geoms: np.ndarray  # set by bind()
    action_low: np.ndarray
    action_high: np.ndarray

    @abc.abstractmethod
    def compile(self, spec: mujoco.MjSpec) -> mujoco.MjModel:
        """Add the agent to a scene spec (at its ``robot_mount`` site where it has one) and compile."""

    @abc.abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Find the agent in the compiled model; sets ``agent_geoms`` and the action bounds."""

    @abc.abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Put the agent in its start state (before the scene settles)."""

    @abc.abstractmethod
    def step(self, model: mujoco.MjModel, data: mujoco.MjData, action: np.ndarray, n_substeps: int) -> None:
        """Apply one (checked) action and advance the physics by ``n_substeps``."""

    @abc.abstractmethod
    def state(self, data: mujoco.MjData) -> np.ndarray:
        """(len(state_names),) float32."""


class FR3Embodiment(Embodiment):
    """The FR3 with hand. Action: absolute targets of fr3_joint1..7 (rad) + gripper opening width (m)."""

    name = "fr3"
    robot_type = "franka_fr3"
    # LeRobot's naming (its rollout routes only `.pos`/`.vel` scalars to policies); the gripper value is the
    # opening width in metres. Shared by the env, the recorded datasets and the real FR3 robot.
    state_names = (*(f"{joint}.pos" for joint in ARM_JOINTS), "gripper.pos")
    action_names = state_names

    def __init__(self, task: TaskSpec):
        self.joint_noise = float(task.randomize.get("robot_joints", 0.0))
        self.robot: RobotIndex | None = None

    def compile(self, spec: mujoco.MjSpec) -> mujoco.MjModel:
        mount = spec.site("robot_mount")
        if mount is None:
            raise ValueError("the scene has no 'robot_mount' site to attach the FR3 to")
        return attach_fr3(spec, mount)

    def bind(self, model: mujoco.MjModel) -> None:
        self.robot = robot_index(model)
        self.agent_geoms = self.robot.agent_geoms
        self.action_low = np.append(self.robot.arm_lower, 0.0).astype(np.float32)
        self.action_high = np.append(self.robot.arm_upper, GRIPPER_MAX_WIDTH).astype(np.float32)

    def reset(self, model, data, rng):
        robot, noise = self.robot, self.joint_noise
        arm = np.clip(HOME_ARM_QPOS + rng.uniform(-noise, noise, 7), robot.arm_lower, robot.arm_upper)
        data.qpos[robot.arm_qpos] = arm
        data.qpos[robot.finger_qpos] = GRIPPER_MAX_WIDTH / 2
        data.ctrl[robot.arm_actuators] = arm
        data.ctrl[robot.gripper_actuator] = width_to_ctrl(GRIPPER_MAX_WIDTH)

    def step(self, model, data, action, n_substeps):
        data.ctrl[self.robot.arm_actuators] = action[:7]
        data.ctrl[self.robot.gripper_actuator] = width_to_ctrl(action[7])
        mujoco.mj_step(model, data, nstep=n_substeps)

    def state(self, data):
        width = data.qpos[self.robot.finger_qpos].sum()
        return np.append(data.qpos[self.robot.arm_qpos], width).astype(np.float32)
