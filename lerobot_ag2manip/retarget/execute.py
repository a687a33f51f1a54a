"""The execution check: a retargeted plan played through the FR3 env's own controller at its control rate
and judged by the task's success predicate, with the reasons a failure had.

Failure reasons, the first that applies: ``unreachable`` (the plan has waypoints the IK could not reach),
``collision`` (the robot pressed into the table, the scene or an object it was not holding), ``grasp
slipped`` (the held body moved more than ``slip_tolerance`` in the TCP's frame while held), ``timeout``
(the plan ran out, or the episode's length, without the predicate holding).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from lerobot_ag2manip.geometry import Pose
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory
from lerobot_ag2manip.retarget.planner import Retargeter, RetargetPlan
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.ik import robot_contacts

FAILURE_REASONS = ("unreachable", "collision", "grasp slipped", "timeout")


class JointTrajectoryPlayer:
    """Plays precomputed FR3 actions, one per ``act()``, then holds the last (a scripted agent for
    ``run_expert_episode`` and the recorder)."""

    suboptimal: tuple[str, ...] = ()

    def __init__(self, actions: np.ndarray):
        self.actions = np.asarray(actions, dtype=np.float32)
        self.t = 0

    def reset(self, seed: int | None = None) -> None:
        self.t = 0

    @property
    def done(self) -> bool:
        return self.t >= len(self.actions)

    def act(self) -> np.ndarray:
        action = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return action.copy()


@dataclass
class ExecutionReport:
    """What playing a plan in the FR3 env did."""

    success: bool
    steps: int  # env steps played (to success, or the episode's length)
    plan_steps: int
    reason: str | None  # one of FAILURE_REASONS when not successful
    max_slip_m: float  # largest motion of the held body in the TCP frame while held
    collisions: list[dict] = field(default_factory=list)  # first few {step, robot_geom, other_geom, depth_m}
    clamped_actions: int = 0  # actions the env had to clip to its limits
    max_joint_step_rad: float = 0.0  # largest change of a joint target between two steps
    object_path: np.ndarray | None = None  # (steps + 1, 3) held body's position (m)
    tcp_path: np.ndarray | None = None  # (steps + 1, 3)


class ExecutionCheck:
    """Plays plans in ``env`` (an FR3 ``Ag2ManipEnv``; ``obs_type="agent_pos"`` makes it fast).

    Args:
        slip_tolerance: held-body motion in the TCP frame (m) counted as a slipped grasp.
        collision_depth: penetration (m) of a robot contact counted as a collision.
    """

    def __init__(self, env: Ag2ManipEnv, slip_tolerance: float = 0.03, collision_depth: float = 0.003):
        self.env, self.slip_tolerance, self.collision_depth = env, slip_tolerance, collision_depth
        self.robot = env.embodiment.robot

    def run(self, plan: RetargetPlan, seed: int) -> ExecutionReport:
        env = self.env
        m, d = env.model, env.data
        env.reset(seed=seed)
        robot_geoms = set(self.robot.agent_geoms.tolist())
        held = m.body(plan.held_body).id
        held_geoms = set(np.flatnonzero(m.geom_bodyid == held).tolist())
        touch_from = plan.segment("descend")[0]
        hold_from, hold_to = plan.segment("close")[1], plan.segment("hold")[1]
        player = JointTrajectoryPlayer(plan.actions)
        low, high = env.action_space.low, env.action_space.high
        collisions, clamped, slip, success = [], 0, 0.0, False
        object_path, tcp_path = [d.xpos[held].copy()], [d.site_xpos[self.robot.tcp_site].copy()]
        previous = d.qpos[self.robot.arm_qpos].copy()
        max_step, reference, steps = 0.0, None, 0
        for t in range(env.task_spec.episode_steps):
            action = player.act()
            clamped += int(np.count_nonzero((action < low - 1e-6) | (action > high + 1e-6)))
            action = np.clip(action, low, high)
            max_step = max(max_step, float(np.max(np.abs(action[:7] - previous[:7]))))
            previous = action
            _, _, terminated, _, _ = env.step(action)
            steps = t + 1
            object_path.append(d.xpos[held].copy())
            tcp_path.append(d.site_xpos[self.robot.tcp_site].copy())
            if hold_from <= t < hold_to:
                rel = self._tcp_in_body(held)
                reference = rel if reference is None else reference
                slip = max(slip, float(np.linalg.norm(rel.pos - reference.pos)))
            if len(collisions) < 5:
                allowed = held_geoms if t >= touch_from else set()
                collisions.extend(self._collisions(t, robot_geoms, allowed, 5 - len(collisions)))
            if terminated:
                success = True
                break
        reason = None
        if not success:
            if plan.unreachable:
                reason = "unreachable"
            elif collisions:
                reason = "collision"
            elif slip > self.slip_tolerance:
                reason = "grasp slipped"
            else:
                reason = "timeout"
        return ExecutionReport(
            success=success,
            steps=steps,
            plan_steps=len(plan.actions),
            reason=reason,
            max_slip_m=slip,
            collisions=collisions,
            clamped_actions=clamped,
            max_joint_step_rad=max_step,
            object_path=np.asarray(object_path),
            tcp_path=np.asarray(tcp_path),
        )

    def _tcp_in_body(self, body: int) -> Pose:
        d = self.env.data
        site = self.robot.tcp_site
        tcp = Pose(d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy())
        return Pose(d.xpos[body].copy(), d.xmat[body].reshape(3, 3).copy()).inverse() @ tcp

    def _collisions(self, t: int, robot_geoms: set, allowed: set, most: int) -> list[dict]:
        m = self.env.model
        out = []
        for ours, other, depth in robot_contacts(self.env.data, robot_geoms, allowed):
            if depth < self.collision_depth:
                continue
            out.append(
                {
                    "step": t,
                    "robot_geom": _geom_name(m, ours),
                    "other_geom": _geom_name(m, other),
                    "depth_m": round(depth, 4),
                }
            )
            if len(out) >= most:
                break
        return out


def plan_and_check(
    retargeter: Retargeter,
    checker: ExecutionCheck,
    trajectory: ProxyTrajectory,
    wall_s: dict[str, float] | None = None,
) -> tuple[RetargetPlan, ExecutionReport]:
    """Plan ``trajectory`` and play the plan. Where a door's or drawer's grasp slipped (and was not the
    dataset's usual hold), plan again without that hold, at most ``slip_replans`` times; where a released
    free body was set down (a timeout) more than ``place_tolerance`` from where the proxy left it, plan
    again with the miss added to its path, at most ``place_corrections`` times; the last plan and its
    report. The retargeter's env must be reset with the trajectory's seed; raises the planner's ValueError
    where no grasp is reachable. ``wall_s`` gets the seconds spent planning (``plan``) and playing
    (``check``) added."""
    settings, wall_s = retargeter.settings, {} if wall_s is None else wall_s
    offset, slipped, corrections = np.zeros(3), [], 0
    while True:
        t0 = time.perf_counter()
        if slipped or corrections:
            retargeter.env.reset(seed=trajectory.seed)
        plan = retargeter.plan(trajectory, offset, slipped)
        t1 = time.perf_counter()
        report = checker.run(plan, trajectory.seed)
        wall_s["plan"] = round(wall_s.get("plan", 0.0) + t1 - t0, 3)
        wall_s["check"] = round(wall_s.get("check", 0.0) + time.perf_counter() - t1, 3)
        # a door's or drawer's hold that slipped is replanned, unless it is the one the dataset shows: another
        # would add a way of holding it for the sake of one episode
        if report.reason == "grasp slipped" and plan.object_target is None:
            tried = [*slipped, plan.hold]
            was_usual = plan.hold == retargeter.history.usual()
            if (
                not was_usual
                and len(slipped) < settings.slip_replans
                and any(c.hold not in tried for c in plan.candidates)
            ):
                slipped = tried
                continue
            break
        if report.reason != "timeout" or not plan.release or plan.object_target is None:
            break
        miss = plan.object_target - report.object_path[-1]
        miss[2] = 0.0  # set down on the table: only where on it is corrected
        if np.linalg.norm(miss) <= settings.place_tolerance or corrections == settings.place_corrections:
            break
        offset, corrections = offset + miss, corrections + 1
    return plan, report


def _geom_name(model: mujoco.MjModel, geom: int) -> str:
    name = model.geom(geom).name
    return name or f"{model.body(model.geom_bodyid[geom]).name}/geom{geom}"
