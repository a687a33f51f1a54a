"""Poses in numbers, shared by the scripted agents and the retargeter: quaternions (w, x, y, z, MuJoCo's
order), rigid poses, their interpolation and the minimum-jerk time scaling."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np


def min_jerk(s: float) -> float:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    if np.dot(q0, q1) < 0:
        q1 = -q1
    dot = np.clip(np.dot(q0, q1), -1.0, 1.0)
    theta = np.arccos(dot)
    if theta < 1e-6:
        return q0.copy()
    return (np.sin((1 - s) * theta) * q0 + np.sin(s * theta) * q1) / np.sin(theta)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), q)
    return out


def axis_angle_quat(axis: Sequence[float], angle: float) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_axisAngle2Quat(out, np.asarray(axis, dtype=float), angle)
    return out


def quat_inverse(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def mat_to_quat(rot: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mat2Quat(out, np.asarray(rot, dtype=float).reshape(9))
    return out


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


@dataclass(frozen=True)
class Pose:
    """A rigid pose: position (3,) m and rotation matrix (3, 3)."""

    pos: np.ndarray
    rot: np.ndarray

    def __matmul__(self, other: Pose) -> Pose:
        return Pose(self.pos + self.rot @ other.pos, self.rot @ other.rot)

    def inverse(self) -> Pose:
        return Pose(-self.rot.T @ self.pos, self.rot.T)

    def se3(self) -> mink.SE3:
        return mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(self.rot), self.pos)

    @classmethod
    def from_quat(cls, pos, quat) -> Pose:
        return cls(np.asarray(pos, dtype=float).copy(), quat_to_mat(quat))

    def translated(self, offset_local: np.ndarray) -> Pose:
        """The pose moved by ``offset_local`` expressed in its own frame."""
        return Pose(self.pos + self.rot @ offset_local, self.rot)


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """(position distance m, rotation angle rad) between two poses."""
    cos = (np.trace(a.rot.T @ b.rot) - 1.0) / 2.0
    return float(np.linalg.norm(a.pos - b.pos)), float(np.arccos(np.clip(cos, -1.0, 1.0)))


def interpolate_pose(a: Pose, b: Pose, s: float) -> Pose:
    """Straight line in position, ``slerp`` in rotation (the geodesic)."""
    rot = quat_to_mat(slerp(mat_to_quat(a.rot), mat_to_quat(b.rot), s))
    return Pose(a.pos + s * (b.pos - a.pos), rot)
