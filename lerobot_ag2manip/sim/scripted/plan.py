"""The plan every scripted agent follows: a task's stages (a list in its YAML spec), advanced one control step
at a time into tool-frame targets, with suboptimal variants.

Stages, each with a ``duration`` in seconds:
    gripper      {width}                     ramp the gripper opening (m)
    move         {site, offset}              TCP to a site's pose, offset in the site's frame
    shift        {offset}                    TCP by a world-frame offset
    follow_joint {joint, target}             carry the TCP rigidly with the joint's moving body to ``target``
    carry        {body, site, offset}        translate the TCP so the held body's centre reaches a site
    wait         {}
A ``move`` marked ``grasp: true`` is where a failed first grasp is staged; the stage marked
``moves_object: true`` (the push, the lift, the carry) is where the failing variants act.

Suboptimal variants (for mixed-quality demonstrations, as people teleoperating an arm give them). These
still succeed: ``detour`` (a via point off the straight path), ``pause`` (idle waits), ``failed_grasp`` (miss
the first grasp, back off, retry), ``noise`` (joint-target noise). These fail (``FAILING_MODES``; the
recorder ends such an episode when its plan ends, as an operator who gives up stops recording):
``stop_short`` (the object moves only 15-45 % of its way, then the plan goes on from there), ``let_go``
(halfway through moving the object the hand lets go: a held bag or basket falls, a pushed drawer or door is
left, and the hand backs off), ``undo`` (the held object is lifted 40-55 % of its way, then lowered
60-100 % of that back and released: progress undone; only where the plan grasps and lifts the object: a
pushing contact cannot pull a part back, and carrying the basket back slides the fingers off its handle).
One failing variant acts per episode (the first listed).
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from lerobot_ag2manip.geometry import min_jerk, slerp

if TYPE_CHECKING:
    from lerobot_ag2manip.sim.env import Ag2ManipEnv


SUCCEEDING_MODES = ("detour", "pause", "failed_grasp", "noise")


FAILING_MODES = ("stop_short", "let_go", "undo")


SUBOPTIMAL_MODES = SUCCEEDING_MODES + FAILING_MODES


def parse_suboptimal(modes: str | Sequence[str] | None) -> tuple[str, ...]:
    """Mode names, with ``all`` for every succeeding variant (as before the failing ones existed) and
    ``failing`` for every failing one."""
    if not modes:
        return ()
    names = [m.strip() for m in modes.split(",")] if isinstance(modes, str) else list(modes)
    aliases = {"all": SUCCEEDING_MODES, "failing": FAILING_MODES}
    expanded: list[str] = []
    for m in (m for m in names if m):
        if m not in SUBOPTIMAL_MODES and m not in aliases:
            raise ValueError(
                f"unknown suboptimal mode {m!r}: expected any of {SUBOPTIMAL_MODES}, 'all' or 'failing'"
            )
        expanded += [x for x in aliases.get(m, (m,)) if x not in expanded]
    return tuple(expanded)


def applicable_modes(spec, modes: Sequence[str]) -> tuple[str, ...]:
    """The modes among ``modes`` that change the plan of task ``spec`` (the others would leave it clean)."""
    stages = spec.expert
    grasp = next((i for i, s in enumerate(stages) if s.get("grasp")), None)
    target = next((i for i, s in enumerate(stages) if s.get("moves_object")), None)
    holds = (
        grasp is not None
        and target is not None
        and any(s["type"] == "gripper" and s["width"] == 0.0 for s in stages[grasp:target])
    )
    needs = {
        "detour": any(s["type"] == "move" for s in stages),
        "failed_grasp": grasp is not None,
        "stop_short": target is not None,
        "let_go": target is not None,
        "undo": holds and stages[target]["type"] == "shift",
    }
    return tuple(m for m in modes if needs.get(m, True))


class StagePlan:
    """A task's stage plan, advanced one control step at a time into (position, quaternion, gripper width)
    targets of a tool frame (the FR3's TCP, or a hand's grip point).

    Stages are evaluated against the live simulation (site poses are read when a stage starts), so the plan
    adapts to the randomised start state. A stage may carry ``arc`` (a world-frame offset added as
    ``arc * sin(pi s)`` along the way, 0 at both ends: curved paths).
    """

    def __init__(self, env: Ag2ManipEnv, suboptimal: str | Sequence[str] | None = None, seed: int = 0):
        self.env = env
        self.suboptimal = parse_suboptimal(suboptimal)
        self.rng = np.random.default_rng(seed)
        self._stages: list[dict[str, Any]] = []

    def reset(
        self,
        start_pose: tuple[np.ndarray, np.ndarray],
        start_width: float,
        stages: Sequence[Mapping[str, Any]] | None = None,
        seed: int | None = None,
    ) -> None:
        """Plan from ``start_pose`` (pos, wxyz quat) for the env's current episode; ``stages`` defaults to the
        task's expert plan; ``seed`` re-seeds the suboptimal variants' randomness."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        plan = self.env.task_spec.expert if stages is None else stages
        self._stages = self._with_variants([dict(s) for s in plan])
        self._index, self._step_in_stage = -1, 0
        self.pose = (np.array(start_pose[0], dtype=float), np.array(start_pose[1], dtype=float))
        self.width = float(start_width)
        self._width_before_close = self.width  # what a "width: previous" stage reopens to
        self._next_stage()

    @property
    def done(self) -> bool:
        return self._index >= len(self._stages)

    @property
    def stage(self) -> Mapping[str, Any] | None:
        return None if self.done else self._stages[self._index]

    def advance(self) -> tuple[np.ndarray, np.ndarray, float]:
        """One control step along the plan; returns the target (pos, quat, width). Holds once done."""
        if not self.done:
            self._step_in_stage += 1
            s = min_jerk(self._step_in_stage / self._n_steps)
            self.pose = self._stage_pose(s)
            self.width = self._start_width + s * (self._target_width - self._start_width)
            if self._step_in_stage >= self._n_steps:
                self._next_stage()
        return self.pose[0], self.pose[1], self.width

    def _with_variants(self, stages: list[dict[str, Any]]) -> list[dict[str, Any]]:
        rng = self.rng
        if "failed_grasp" in self.suboptimal:
            for i, stage in enumerate(stages):
                if stage.get("grasp"):
                    direction = rng.normal(size=2)
                    miss = np.r_[0.045 * direction / np.linalg.norm(direction), 0.0]
                    retry = stages[i - 1] if i > 0 and stages[i - 1]["type"] == "move" else stage
                    stages[i:i] = [
                        {**stage, "grasp": False, "world_offset": miss.tolist()},
                        {"type": "gripper", "width": 0.0, "duration": 0.4},
                        {"type": "shift", "offset": [0.0, 0.0, 0.06], "duration": 0.6},
                        {"type": "gripper", "width": "previous", "duration": 0.3},
                        dict(retry),
                    ]
                    break
        failing = [m for m in self.suboptimal if m in FAILING_MODES]
        if failing:
            stages = self._failing_variant(failing[0], stages)
        if "detour" in self.suboptimal:
            first_move = next(i for i, s in enumerate(stages) if s["type"] == "move")
            via = {
                "type": "shift",
                "offset": [rng.uniform(-0.05, 0.1), rng.choice([-1, 1]) * rng.uniform(0.08, 0.14), 0.08],
                "duration": 1.0,
            }
            stages.insert(first_move, via)
        if "pause" in self.suboptimal:
            for _ in range(2):
                at = int(rng.integers(1, len(stages)))
                stages.insert(at, {"type": "wait", "duration": float(rng.uniform(0.4, 1.0))})
        return stages

    def _failing_variant(self, mode: str, stages: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The plan with the object stage cut short, let go of, or undone; unchanged where ``mode`` does not
        apply (see ``applicable_modes``)."""
        at = next((i for i, s in enumerate(stages) if s.get("moves_object")), None)
        if at is None:
            return stages
        stage, rng = stages[at], self.rng
        holds = any(s["type"] == "gripper" and s["width"] == 0.0 for s in stages[:at]) and any(
            s.get("grasp") for s in stages[:at]
        )
        release = [{"type": "gripper", "width": "previous", "duration": 0.3}] if holds else []
        back_off = [
            {"type": "shift", "offset": [0.0, 0.0, 0.08], "duration": 0.8},
            {"type": "wait", "duration": 1.0},
        ]
        if mode == "stop_short":
            short = {**stage, "travel_scale": float(rng.uniform(0.15, 0.45))}
            return [*stages[:at], short, *stages[at + 1 :]]
        if mode == "let_go":
            fraction = float(rng.uniform(0.3, 0.7))
            partial = {**stage, "travel_scale": fraction, "duration": stage["duration"] * fraction}
            return [*stages[:at], partial, *release, *back_off]
        if mode == "undo" and holds and stage["type"] == "shift":
            way = {**stage, "travel_scale": float(rng.uniform(0.4, 0.55))}
            back = {"type": "return", "fraction": float(rng.uniform(0.6, 1.0)), "duration": stage["duration"]}
            return [*stages[:at], way, back, *release, *back_off]
        return stages

    def _next_stage(self) -> None:
        self._index += 1
        self._step_in_stage = 0
        if self.done:
            return
        stage = self._stages[self._index]
        self._n_steps = max(1, round(stage["duration"] / self.env.control_dt))
        self._start_pose = self.pose
        self._start_width = self.width
        self._target_width = self.width
        self._arc = np.asarray(stage.get("arc", [0.0, 0.0, 0.0]), dtype=float)
        kind = stage["type"]
        m, d = self.env.model, self.env.data
        pos, quat = self._start_pose
        if stage.get("moves_object"):
            self._object_stage_start = pos.copy()
        if kind == "gripper":
            self._target_width = self._width_before_close if stage["width"] == "previous" else stage["width"]
            if stage["width"] == 0.0:
                self._width_before_close = self.width
            self._target_pose = self._start_pose
        elif kind == "move":
            site = m.site(stage["site"]).id
            site_pos, site_mat = d.site_xpos[site], d.site_xmat[site].reshape(3, 3)
            target_pos = site_pos + site_mat @ np.asarray(stage.get("offset", [0, 0, 0]), dtype=float)
            target_pos = target_pos + np.asarray(stage.get("world_offset", [0, 0, 0]), dtype=float)
            target_quat = np.empty(4)
            mujoco.mju_mat2Quat(target_quat, site_mat.flatten())
            self._target_pose = (target_pos, target_quat)
        elif kind == "shift":
            self._target_pose = (pos + np.asarray(stage["offset"], dtype=float), quat)
        elif kind == "carry":
            body = m.body(stage["body"]).id
            site = m.site(stage["site"]).id
            held = pos - d.xipos[body]
            target = d.site_xpos[site] + np.asarray(stage.get("offset", [0, 0, 0]), dtype=float)
            self._target_pose = (
                np.r_[target[:2] + held[:2], pos[2] + target[2] - d.site_xpos[site][2]],
                quat,
            )
        elif kind == "follow_joint":
            joint = m.joint(stage["joint"]).id
            self._joint = (m.jnt_type[joint], d.xanchor[joint].copy(), d.xaxis[joint].copy())
            self._joint_travel = stage["target"] - d.qpos[m.jnt_qposadr[joint]]
            self._target_pose = None
        elif kind == "return":  # back toward where the object stage started
            start = self._object_stage_start
            self._target_pose = (pos + stage["fraction"] * (start - pos), quat)
        elif kind == "wait":
            self._target_pose = self._start_pose
        else:
            raise ValueError(f"unknown expert stage type {kind!r} in task {self.env.task}")
        scale = stage.get("travel_scale", 1.0)
        if kind == "follow_joint":
            self._joint_travel *= scale
        elif scale != 1.0:
            self._target_pose = (pos + scale * (self._target_pose[0] - pos), self._target_pose[1])

    def _stage_pose(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        pos0, quat0 = self._start_pose
        if self._target_pose is None:  # follow_joint: the part's motion applied to the tool pose
            jtype, anchor, axis = self._joint
            amount = s * self._joint_travel
            if jtype == mujoco.mjtJoint.mjJNT_SLIDE:
                return pos0 + amount * axis, quat0
            rot = np.empty(4)
            mujoco.mju_axisAngle2Quat(rot, axis, amount)
            pos = np.empty(3)
            mujoco.mju_rotVecQuat(pos, pos0 - anchor, rot)
            quat = np.empty(4)
            mujoco.mju_mulQuat(quat, rot, quat0)
            return anchor + pos, quat
        pos1, quat1 = self._target_pose
        return pos0 + s * (pos1 - pos0) + np.sin(np.pi * s) * self._arc, slerp(quat0, quat1, s)


class PlanFollower(abc.ABC):
    """A scripted agent that follows the task's stage plan with one embodiment (``reset()`` after
    ``env.reset()``, then ``act()`` every step)."""

    embodiment = ""

    def __init__(self, env: Ag2ManipEnv, suboptimal: str | Sequence[str] | None = None, seed: int = 0):
        if env.embodiment.name != self.embodiment:
            raise ValueError(
                f"{type(self).__name__} drives the {self.embodiment!r} embodiment, "
                f"not {env.embodiment.name!r}"
            )
        self.env = env
        self.plan = StagePlan(env, suboptimal, seed)

    @property
    def suboptimal(self) -> tuple[str, ...]:
        return self.plan.suboptimal

    @suboptimal.setter
    def suboptimal(self, modes: str | Sequence[str] | None) -> None:
        self.plan.suboptimal = parse_suboptimal(modes)

    @property
    def done(self) -> bool:
        return self.plan.done

    @abc.abstractmethod
    def reset(self, seed: int | None = None) -> None:
        """Plan for the env's current episode; ``seed`` re-seeds the agent's randomness."""

    @abc.abstractmethod
    def act(self) -> np.ndarray:
        """The next action for the env's current state."""


def run_expert_episode(
    env: Ag2ManipEnv, expert: PlanFollower, seed: int, max_steps: int | None = None
) -> Mapping[str, Any]:
    """Roll the expert out once without rendering; returns success and the number of steps."""
    env.reset(seed=seed)
    expert.reset(seed)
    steps = max_steps or env.task_spec.episode_steps
    for t in range(steps):
        _, _, terminated, _, info = env.step(expert.act())
        if terminated:
            return {"success": True, "steps": t + 1}
    return {"success": False, "steps": steps}
