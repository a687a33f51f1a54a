"""The FR3's scripted expert: the task's stage plan tracked with mink IK, as absolute joint-position
actions."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import mink
import mujoco
import numpy as np

from lerobot_ag2manip.sim.scene import ARM_JOINTS, HOME_ARM_QPOS, TCP_SITE, fr3_model
from lerobot_ag2manip.sim.scripted.plan import PlanFollower

if TYPE_CHECKING:
    from lerobot_ag2manip.sim.env import Ag2ManipEnv

_IK_ITERATIONS = 3
# Joint speed cap of the plan (rad/s), well under the FR3's 2.62 rad/s: recorded actions must replay on the
# real arm, where the robot plugin clamps anything faster.
MAX_JOINT_SPEED = 1.2


class ScriptedExpert(PlanFollower):
    """The task's stage plan tracked by the FR3 with mink IK: absolute joint-position actions for an
    ``Ag2ManipEnv``. Call ``reset()`` after ``env.reset()``."""

    embodiment = "fr3"

    def __init__(self, env: Ag2ManipEnv, suboptimal: str | Sequence[str] | None = None, seed: int = 0):
        super().__init__(env, suboptimal, seed)
        self.ik_model = fr3_model()
        self.configuration = mink.Configuration(self.ik_model)
        self.tcp_task = mink.FrameTask(
            TCP_SITE, "site", position_cost=1.0, orientation_cost=0.5, lm_damping=1.0
        )
        self.posture_task = mink.PostureTask(self.ik_model, cost=1e-2)
        self.limits = [
            mink.ConfigurationLimit(self.ik_model),
            mink.VelocityLimit(self.ik_model, dict.fromkeys(ARM_JOINTS, MAX_JOINT_SPEED)),
        ]

    def reset(self, seed: int | None = None) -> None:
        """Plan for the env's current episode; ``seed`` re-seeds the suboptimal variants' randomness."""
        env = self.env
        robot = env.embodiment.robot
        q = np.zeros(self.ik_model.nq)
        q[:7] = env.data.qpos[robot.arm_qpos]
        q[7:9] = env.data.qpos[robot.finger_qpos]
        self.configuration.update(q)
        posture = q.copy()
        posture[:7] = HOME_ARM_QPOS
        self.posture_task.set_target(posture)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, env.data.site_xmat[robot.tcp_site])
        self.plan.reset((env.data.site_xpos[robot.tcp_site], quat), float(env.agent_pos()[7]), seed=seed)

    def act(self) -> np.ndarray:
        """The next action (7 joint targets + gripper width) for the env's current state."""
        pos, quat, width = self.plan.advance()
        q = self._solve_ik(pos, quat)
        action = np.append(q[:7], width)
        if "noise" in self.suboptimal:
            action[:7] += self.plan.rng.normal(0.0, 0.01, 7)
        env = self.env
        return np.clip(action, env.action_space.low, env.action_space.high).astype(np.float32)

    def _solve_ik(self, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        self.tcp_task.set_target(mink.SE3(wxyz_xyz=np.r_[quat, pos]))
        dt = self.env.control_dt / _IK_ITERATIONS  # the velocity limit then bounds the whole control step
        for _ in range(_IK_ITERATIONS):
            vel = mink.solve_ik(
                self.configuration, [self.tcp_task, self.posture_task], dt, "daqp", 1e-3, limits=self.limits
            )
            self.configuration.integrate_inplace(vel, dt)
        return self.configuration.q
