"""The human hand's script: the task's stage plan performed the way a person would (``sim/hand.py`` is the
hand itself)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from lerobot_ag2manip.geometry import axis_angle_quat, quat_inverse, quat_mul, quat_rotate
from lerobot_ag2manip.sim.scene import GRIPPER_MAX_WIDTH
from lerobot_ag2manip.sim.scripted.plan import PlanFollower

if TYPE_CHECKING:
    from lerobot_ag2manip.sim.env import Ag2ManipEnv


class HandScript(PlanFollower):
    """The task's stage plan performed by the hand the way a person would.

    Per episode (seeded): an overall speed (0.7-1.2x the robot plan's durations, each stage jittered),
    curved reaches (an arc of 1-5 cm on every free-space move), an idle hover before reaching and now and
    then a hesitation before the grasp, a tremor of a few millimetres and a slow sway while waiting. The
    task spec's ``hand`` entry places the hand relative to the robot's tool frame: ``yaw_deg`` about its
    approach axis and ``offset`` (m, in that frame), e.g. so that the knuckles, not the grip point, push.
    """

    embodiment = "hand"

    def __init__(self, env: Ag2ManipEnv, suboptimal: str | Sequence[str] | None = None, seed: int = 0):
        super().__init__(env, suboptimal, seed)
        placement = env.task_spec.hand
        self._offset = np.asarray(placement.get("offset", [0.0, 0.0, 0.0]), dtype=float)
        self._yaw = float(np.deg2rad(placement.get("yaw_deg", 0.0)))
        self.style = np.random.default_rng([seed, 1])

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.style = np.random.default_rng([seed, 1])
        rng, env = self.style, self.env
        self._hand_yaw = axis_angle_quat([0, 0, 1], self._yaw + rng.uniform(-0.15, 0.15))
        state = env.agent_pos().astype(float)
        tool_quat = quat_mul(state[3:7], quat_inverse(self._hand_yaw))
        tool_pos = state[:3] - quat_rotate(tool_quat, self._offset)
        width = GRIPPER_MAX_WIDTH * (1.0 - state[7])
        self.plan.reset((tool_pos, tool_quat), width, stages=self._humanized(env.task_spec.expert), seed=seed)
        tremor_scale = 3.0 if "noise" in self.suboptimal else 1.0
        self._tremor = (
            rng.uniform(0.4, 2.0, (2, 3)),  # Hz
            rng.uniform(0.0, 2 * np.pi, (2, 3)),
            tremor_scale * rng.uniform(0.001, 0.0025, (2, 3)),  # m
        )
        self._sway = (
            rng.uniform(0.15, 0.45, 3),
            rng.uniform(0.0, 2 * np.pi, 3),
            rng.uniform(0.004, 0.012, 3),
        )
        self._sway_weight = 0.0
        self._t = 0

    def _humanized(self, stages: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
        rng = self.style
        speed = rng.uniform(0.7, 1.2)
        out: list[dict[str, Any]] = [{"type": "wait", "duration": float(rng.uniform(0.2, 0.8))}]
        for stage in stages:
            stage = {**stage, "duration": stage["duration"] * speed * rng.uniform(0.9, 1.1)}
            if stage.get("grasp") and rng.uniform() < 0.5:
                out.append({"type": "wait", "duration": float(rng.uniform(0.2, 0.5))})  # hesitate
            if stage["type"] in ("move", "shift") and not stage.get("grasp"):
                direction = np.r_[rng.normal(size=2), abs(rng.normal())]
                stage["arc"] = (rng.uniform(0.01, 0.05) * direction / np.linalg.norm(direction)).tolist()
            out.append(stage)
        return out

    def act(self) -> np.ndarray:
        pos, quat, width = self.plan.advance()
        t = self._t * self.env.control_dt
        self._t += 1
        freq, phase, amp = self._tremor
        wobble = (amp * np.sin(2 * np.pi * freq * t + phase)).sum(axis=0)
        waiting = self.plan.stage is not None and self.plan.stage["type"] == "wait"
        self._sway_weight += 0.15 * (float(waiting) - self._sway_weight)  # eases in and out over ~0.3 s
        s_freq, s_phase, s_amp = self._sway
        wobble += self._sway_weight * s_amp * np.sin(2 * np.pi * s_freq * t + s_phase)
        hand_quat = quat_mul(quat, self._hand_yaw)
        hand_pos = pos + quat_rotate(quat, self._offset) + wobble
        grip = 1.0 - width / GRIPPER_MAX_WIDTH
        action = np.r_[hand_pos, hand_quat, grip]
        return np.clip(action, self.env.action_space.low, self.env.action_space.high).astype(np.float32)
