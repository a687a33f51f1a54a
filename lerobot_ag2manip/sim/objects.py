"""The state of a scene's objects (every joint that is not the agent's): what LeRobot calls the
environment state, and the task-space view of it that ground-truth progress is measured in.

The environment state holds, first, the pose (origin in m, quaternion w, x, y, z) of the root body of
every articulated object (a cabinet placed anew at each reset), then per object joint a hinge or slide's
value (rad or m), a ball joint's quaternion, or a free body's centre of mass (m) and orientation. It is
never a single value: LeRobot reads a (1,) feature back as a scalar, which its policies cannot take.
The task-space view keeps what a task's distance is measured in: joint values and centres of mass.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
QUAT_SUFFIXES = (".qw", ".qx", ".qy", ".qz")


@dataclass
class ObjectState:
    """Where each object joint's qpos and qvel live in MjData."""

    joint_names: list[str] = field(default_factory=list)
    qpos_adr: list[int] = field(default_factory=list)
    qpos_width: list[int] = field(default_factory=list)
    dof_adr: list[int] = field(default_factory=list)
    dof_width: list[int] = field(default_factory=list)
    body: list[int] = field(default_factory=list)  # the body each joint moves
    roots: list[int] = field(default_factory=list)  # root bodies of the articulated objects
    root_names: list[str] = field(default_factory=list)

    @classmethod
    def of_joints(cls, model: mujoco.MjModel, joints: Iterable[int]) -> ObjectState:
        state = cls()
        for j in joints:
            width = {_FREE: (7, 6), _BALL: (4, 3)}.get(int(model.jnt_type[j]), (1, 1))
            state.joint_names.append(model.joint(j).name)
            state.body.append(int(model.jnt_bodyid[j]))
            state.qpos_adr.append(int(model.jnt_qposadr[j]))
            state.qpos_width.append(width[0])
            state.dof_adr.append(int(model.jnt_dofadr[j]))
            state.dof_width.append(width[1])
            if width[0] != 7:
                root = int(model.body_rootid[model.jnt_bodyid[j]])
                if root not in state.roots:
                    state.roots.append(root)
                    state.root_names.append(model.body(root).name)
        return state

    @classmethod
    def of_named_joints(cls, model: mujoco.MjModel, names: Sequence[str]) -> ObjectState:
        return cls.of_joints(model, [model.joint(name).id for name in names])

    def names(self) -> list[str]:
        """One name per environment-state value: ``drawer_slide``, or ``bag_free.x`` ... ``bag_free.qz``."""
        out = [
            f"{root}.{axis}" for root in self.root_names for axis in ("x", "y", "z", "qw", "qx", "qy", "qz")
        ]
        for name, width in zip(self.joint_names, self.qpos_width, strict=True):
            if width == 7:
                out += [f"{name}.{axis}" for axis in ("x", "y", "z")] + [name + s for s in QUAT_SUFFIXES]
            elif width == 4:
                out += [name + s for s in QUAT_SUFFIXES]
            else:
                out.append(name)
        return out

    def environment_state(self, data: mujoco.MjData) -> np.ndarray:
        """(D,) float32 in the order of ``names()``."""
        values = []
        for root in self.roots:
            values.extend(data.xpos[root])
            values.extend(data.xquat[root])
        for adr, width, body in zip(self.qpos_adr, self.qpos_width, self.body, strict=True):
            if width == 7:
                values.extend(data.xipos[body])
                values.extend(data.qpos[adr + 3 : adr + 7])
            else:
                values.extend(data.qpos[adr : adr + width])
        return np.asarray(values, dtype=np.float32)

    def task_space(self, data: mujoco.MjData) -> np.ndarray:
        """Joint values (articulated objects) and centres of mass of free bodies (m), float64."""
        values = []
        for adr, width, body in zip(self.qpos_adr, self.qpos_width, self.body, strict=True):
            if width == 7:
                values.extend(data.xipos[body])
            elif width == 1:
                values.extend(data.qpos[adr : adr + 1])
        return np.asarray(values, dtype=np.float64)


def task_space_columns(names: Sequence[str]) -> np.ndarray:
    """Indices of the environment-state values that are positions or joint values (not orientations; the
    root poses, at rest within an episode, add nothing to a distance between its frames)."""
    return np.array([i for i, n in enumerate(names) if not n.endswith(QUAT_SUFFIXES)], dtype=int)
