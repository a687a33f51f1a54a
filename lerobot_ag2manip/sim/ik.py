"""The FR3's differential IK, with mink, for the scripted expert and the retargeter: one TCP ``FrameTask``
and a ``PostureTask`` toward the home pose, under ``ConfigurationLimit``, ``VelocityLimit`` (a joint-speed
cap) and, inside a task's scene, ``CollisionAvoidanceLimit`` (arm and hand against the table, the scene and
the objects).

The configuration is the whole model, so the collision limit sees the objects where they are; every degree
of freedom that is not an arm joint (fingers, drawers, doors, free objects) is frozen exactly with a
``DofFreezingTask`` constraint and set from outside (``set_scene_qpos``).
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from lerobot_ag2manip.geometry import Pose, interpolate_pose, pose_error
from lerobot_ag2manip.sim.scene import ARM_JOINTS, HOME_ARM_QPOS, TCP_SITE, RobotIndex, movable_bodies

IK_SOLVER = "daqp"
IK_DAMPING = 1e-3
SOLVE_STRIDE = 0.02  # m between the intermediate targets of ArmIK.solve


class ArmIK:
    """IK for the FR3 of a compiled model (``model`` holds the robot, ``robot`` indexes it).

    Args:
        model: a model with the FR3: a task's scene (an ``Ag2ManipEnv``'s model) or the FR3 alone
            (``fr3_model``).
        robot: where the FR3 lives in it.
        max_joint_speed: joint speed cap (rad/s) of the ``VelocityLimit``.
        collision_margin: distance (m) the collision limit keeps between the paired geoms; ``None``: no
            collision limit (the scripted expert, whose plan keeps clear by construction).
        orientation_cost: the TCP task's orientation cost (its position cost is 1).
        iterations: IK iterations per control step (each integrates ``dt / iterations``).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot: RobotIndex,
        max_joint_speed: float,
        collision_margin: float | None = 0.005,
        orientation_cost: float = 1.0,
        iterations: int = 3,
    ):
        self.model, self.robot, self.iterations = model, robot, iterations
        self.configuration = mink.Configuration(model)
        self.tcp_task = mink.FrameTask(
            TCP_SITE, "site", position_cost=1.0, orientation_cost=orientation_cost, lm_damping=1.0
        )
        self.posture_task = mink.PostureTask(model, cost=1e-2)
        frozen = [dof for dof in range(model.nv) if dof not in set(robot.arm_dof.tolist())]
        self._frozen_qpos = np.setdiff1d(np.arange(model.nq), robot.arm_qpos)
        self.freeze = [mink.DofFreezingTask(model, dof_indices=frozen)] if frozen else []
        self.base_limits = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, dict.fromkeys(ARM_JOINTS, max_joint_speed)),
        ]
        robot_bodies = set(robot.agent_bodies.tolist())
        collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        robot_geoms = [g for g in robot.agent_geoms if collides[g]]
        self._robot_geoms = set(robot_geoms)
        hand_bodies = {model.body("hand").id, *(model.jnt_bodyid[j] for j in _finger_joints(model))}
        self.hand_geoms = [g for g in robot_geoms if model.geom_bodyid[g] in hand_bodies]
        self.arm_geoms = [g for g in robot_geoms if g not in self.hand_geoms]
        moving = set(movable_bodies(model, exclude=sorted(robot_bodies)))
        scene = [g for g in range(model.ngeom) if collides[g] and model.geom_bodyid[g] not in robot_bodies]
        self.object_geoms = [g for g in scene if model.geom_bodyid[g] in moving]
        self.static_geoms = [g for g in scene if g not in self.object_geoms]
        self._collision_margin = collision_margin
        # Recorded object states may sit a hair outside their joint's range (a slammed drawer at -6 mm); a
        # frozen joint outside its range makes the configuration limit infeasible, so they are clipped.
        self._qpos_low, self._qpos_high = np.full(model.nq, -np.inf), np.full(model.nq, np.inf)
        for j in np.flatnonzero(model.jnt_limited):
            if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                adr = model.jnt_qposadr[j]
                self._qpos_low[adr], self._qpos_high[adr] = model.jnt_range[j]
        self._limits = {hand: self._make_limits(hand) for hand in (True, False)}
        self.hand_avoids_objects = True

    def _make_limits(self, hand_vs_objects: bool) -> list:
        if self._collision_margin is None:
            return self.base_limits
        pairs = [(self.arm_geoms + self.hand_geoms, self.static_geoms)]
        if self.object_geoms:
            pairs.append((self.arm_geoms + (self.hand_geoms if hand_vs_objects else []), self.object_geoms))
        collision = mink.CollisionAvoidanceLimit(
            self.model,
            pairs,
            minimum_distance_from_collisions=self._collision_margin,
            collision_detection_distance=self._collision_margin + 0.05,
        )
        return [*self.base_limits, collision]

    @property
    def limits(self) -> list:
        """The limits in force: the hand avoids the objects only while ``hand_avoids_objects``."""
        return self._limits[self.hand_avoids_objects]

    # -- state ---------------------------------------------------------------------------------------

    def reset(self, qpos: np.ndarray) -> None:
        """Start from a full scene qpos (the env's, after reset); the posture target is the home pose."""
        self.configuration.update(np.asarray(qpos, dtype=float).copy())
        posture = self.configuration.q.copy()
        posture[self.robot.arm_qpos] = HOME_ARM_QPOS
        self.posture_task.set_target(posture)

    @property
    def arm_q(self) -> np.ndarray:
        return self.configuration.q[self.robot.arm_qpos].copy()

    def set_scene_qpos(self, values: dict[int, np.ndarray]) -> None:
        """Overwrite frozen qpos entries (address -> values), e.g. an object's recorded joint state."""
        q = self.configuration.q.copy()
        for adr, value in values.items():
            value = np.atleast_1d(value)
            q[adr : adr + len(value)] = value
        frozen = self._frozen_qpos
        q[frozen] = np.clip(q[frozen], self._qpos_low[frozen], self._qpos_high[frozen])
        self.configuration.update(q)

    def tcp_pose(self) -> Pose:
        d = self.configuration.data
        site = self.robot.tcp_site
        return Pose(d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy())

    # -- solving -------------------------------------------------------------------------------------

    def step(self, target: Pose, dt: float, limits: list | None = None) -> tuple[float, float]:
        """One control step of ``dt`` toward ``target`` under the limits; returns the remaining
        (position, rotation) error."""
        self.tcp_task.set_target(target.se3())
        sub_dt = dt / self.iterations  # the velocity limit then bounds the whole control step
        for _ in range(self.iterations):
            try:
                velocity = mink.solve_ik(
                    self.configuration,
                    [self.tcp_task, self.posture_task],
                    sub_dt,
                    IK_SOLVER,
                    IK_DAMPING,
                    limits=self.limits if limits is None else limits,
                    constraints=self.freeze,
                )
            except mink.NoSolutionFound:
                break  # the limits admit no motion from here (e.g. already in contact): stay
            self.configuration.integrate_inplace(velocity, sub_dt)
        return pose_error(self.tcp_pose(), target)

    def solve(self, target: Pose, iterations: int = 60, tolerance: float = 5e-4) -> tuple[float, float]:
        """Converge to ``target`` with joint limits only (no speed cap, no collisions): the reachability
        test of grasp screening. Returns the final (position, rotation) error.

        The frame task's Levenberg-Marquardt damping grows with the error, so a far target is approached
        through intermediate poses at most ``SOLVE_STRIDE`` apart first."""
        limits = self.base_limits[:1]
        start = self.tcp_pose()
        distance, angle = pose_error(start, target)
        legs = int(np.ceil(max(distance / SOLVE_STRIDE, angle / (10 * SOLVE_STRIDE))))
        for k in range(1, legs):
            self.step(interpolate_pose(start, target, k / legs), 0.1, limits)
        error = pose_error(self.tcp_pose(), target)
        for _ in range(iterations // self.iterations):
            previous, error = error, self.step(target, 0.1, limits)
            if error[0] < tolerance and error[1] < 10 * tolerance:
                break
            if previous[0] - error[0] < 0.01 * tolerance and previous[1] - error[1] < 0.1 * tolerance:
                break  # settled: what is left is the posture task's pull or the edge of the workspace
        return error

    def penetration(self, allowed_geoms: set[int] = frozenset()) -> float:
        """Deepest penetration (m) of a robot geom into a geom that is not the robot's and not in
        ``allowed_geoms`` (what the fingers may touch), in the current configuration; 0 when none."""
        m, d = self.model, self.configuration.data
        mujoco.mj_collision(m, d)
        return max(
            (depth for _, _, depth in robot_contacts(d, self._robot_geoms, allowed_geoms)), default=0.0
        )

    def clearance(self, allowed_geoms: set[int] = frozenset(), cutoff: float = 0.05) -> float:
        """Smallest distance (m) from a hand geom (the fingers included) to a geom that is not the robot's and
        not in ``allowed_geoms``, in the current configuration; ``cutoff`` when everything is farther.
        Negative where they overlap."""
        m, d = self.model, self.configuration.data
        fromto = np.zeros(6)
        others = [g for g in (*self.static_geoms, *self.object_geoms) if g not in allowed_geoms]
        return min(
            (mujoco.mj_geomDistance(m, d, g, o, cutoff, fromto) for g in self.hand_geoms for o in others),
            default=cutoff,
        )

    def limit_margin(self) -> float:
        """Smallest distance (rad) of an arm joint to its limits, in the current configuration."""
        q = self.arm_q
        return float(min(np.min(q - self.robot.arm_lower), np.min(self.robot.arm_upper - q)))


def robot_contacts(data: mujoco.MjData, robot_geoms: set[int], allowed_geoms: set[int] = frozenset()):
    """(robot geom, other geom, penetration depth m) of every penetrating contact between the robot and a
    geom that is neither the robot's nor in ``allowed_geoms``."""
    for contact in data.contact[: data.ncon]:
        g1, g2 = int(contact.geom1), int(contact.geom2)
        if (g1 in robot_geoms) == (g2 in robot_geoms) or contact.dist >= 0:
            continue  # not a robot contact, the robot touching itself, or not penetrating
        ours, other = (g1, g2) if g1 in robot_geoms else (g2, g1)
        if other not in allowed_geoms:
            yield ours, other, -float(contact.dist)


def _finger_joints(model: mujoco.MjModel) -> list[int]:
    return [model.joint(name).id for name in ("finger_joint1", "finger_joint2")]
