"""The FR3's scripted expert: the task's stage plan tracked with mink IK, as absolute joint-position
actions."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from lerobot_ag2manip.geometry import Pose, mat_to_quat
from lerobot_ag2manip.sim.ik import ArmIK
from lerobot_ag2manip.sim.scene import fr3_model, robot_index
from lerobot_ag2manip.sim.scripted.plan import PlanFollower

if TYPE_CHECKING:
    from lerobot_ag2manip.sim.env import Ag2ManipEnv

# Joint speed cap of the plan (rad/s), well under the FR3's 2.62 rad/s: recorded actions must replay on the
# real arm, where the robot plugin clamps anything faster.
MAX_JOINT_SPEED = 1.2


class ScriptedExpert(PlanFollower):
    """The task's stage plan tracked by the FR3 with mink IK: absolute joint-position actions for an
    ``Ag2ManipEnv``. Call ``reset()`` after ``env.reset()``."""

    embodiment = "fr3"

    def __init__(self, env: Ag2ManipEnv, suboptimal: str | Sequence[str] | None = None, seed: int = 0):
        super().__init__(env, suboptimal, seed)
        model = fr3_model()  # the arm alone: the plan keeps clear of the scene by construction
        self.ik = ArmIK(
            model, robot_index(model), MAX_JOINT_SPEED, collision_margin=None, orientation_cost=0.5
        )

    def reset(self, seed: int | None = None) -> None:
        """Plan for the env's current episode; ``seed`` re-seeds the suboptimal variants' randomness."""
        env = self.env
        robot = env.embodiment.robot
        ik_robot = self.ik.robot
        q = np.zeros(self.ik.model.nq)
        q[ik_robot.arm_qpos] = env.data.qpos[robot.arm_qpos]
        q[ik_robot.finger_qpos] = env.data.qpos[robot.finger_qpos]
        self.ik.reset(q)
        quat = mat_to_quat(env.data.site_xmat[robot.tcp_site])
        self.plan.reset((env.data.site_xpos[robot.tcp_site], quat), float(env.agent_pos()[7]), seed=seed)

    def act(self) -> np.ndarray:
        """The next action (7 joint targets + gripper width) for the env's current state."""
        pos, quat, width = self.plan.advance()
        self.ik.step(Pose.from_quat(pos, quat), self.env.control_dt)
        action = np.append(self.ik.arm_q, width)
        if "noise" in self.suboptimal:
            action[:7] += self.plan.rng.normal(0.0, 0.01, 7)
        env = self.env
        return np.clip(action, env.action_space.low, env.action_space.high).astype(np.float32)
