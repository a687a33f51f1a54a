"""Declarative task specs: a task is a YAML file (scene, the object that matters, start state, success
predicate, cameras, expert plan), so a new MuJoCo scene becomes a new task without new code.

Spec files live in ``sim/tasks/``; ``register_task_file`` adds a user's own.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import yaml

from lerobot_ag2manip.sim.objects import ObjectState

TASKS_DIR = Path(__file__).parent / "tasks"
CAMERAS = ("front", "left", "right")


@dataclass(frozen=True)
class TaskSpec:
    """One task, as read from its YAML file.

    Attributes:
        name: task name, e.g. ``PushDrawer`` (the gym id is ``Ag2Manip/<name>-v0``).
        description: the natural-language task string stored in datasets and given to policies.
        scene: MJCF file, relative to ``sim/assets/`` or absolute.
        episode_steps: fixed episode length in control steps.
        object_body: the body whose pose is randomised at reset (fixed or free).
        object_joint: the joint that matters (a slide/hinge for articulated objects, the freejoint otherwise).
        randomize: ``position`` (x, y, z half-ranges in metres), ``yaw_deg`` (half-range), ``robot_joints``
            (half-range in radians added to the home arm pose).
        start_joints: object joint name -> [low, high] sampled uniformly at reset.
        success: the success predicate, ``{type: ..., ...}`` (see ``make_success``).
        solved: a solved state, ``{joints: {name: value}}`` and/or ``{bodies: {name: {offset | to_site}}}``.
        cameras: the named cameras of the scene.
        reward_camera: the camera whose agent-free image the proxy's reward sees unless a run names another
            (``--camera`` of ``ag2manip-train-proxy`` and ``ag2manip-learn``). Default ``left`` (the one
            camera from which the proxy learned all four built-in tasks in the Table I analog: a lift toward
            the front camera barely changes its image), or the scene's first camera where it has no ``left``.
        expert: the scripted expert's plan (see ``sim/scripted/plan.py``).
        hand: where the human hand (``embodiment="hand"``) holds its grip point relative to the expert's tool
            frame: ``yaw_deg`` about the approach axis, ``offset`` in metres (see ``sim/hand.py``).
    """

    name: str
    description: str
    scene: str
    episode_steps: int
    object_body: str
    object_joint: str
    randomize: Mapping[str, Any] = field(default_factory=dict)
    start_joints: Mapping[str, list[float]] = field(default_factory=dict)
    success: Mapping[str, Any] = field(default_factory=dict)
    solved: Mapping[str, Any] = field(default_factory=dict)
    cameras: tuple[str, ...] = CAMERAS
    reward_camera: str | None = None
    expert: tuple[Mapping[str, Any], ...] = ()
    hand: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.reward_camera is None:
            object.__setattr__(self, "reward_camera", "left" if "left" in self.cameras else self.cameras[0])
        elif self.reward_camera not in self.cameras:
            raise ValueError(
                f"task {self.name}: reward_camera={self.reward_camera!r}: expected one of its cameras "
                f"{self.cameras}"
            )

    def check_camera(self, camera: str) -> None:
        """Refuse a camera this task's scene does not declare, naming the ones it does."""
        if camera not in self.cameras:
            raise ValueError(
                f"unknown camera {camera!r} for task {self.name}: expected one of {self.cameras}"
            )

    @classmethod
    def from_file(cls, path: str | Path) -> TaskSpec:
        path = Path(path)
        with open(path) as f:
            raw = yaml.safe_load(f)
        if not isinstance(raw, dict):
            raise ValueError(f"task file {path}: expected a mapping at top level")
        unknown = set(raw) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"task file {path}: unknown fields {sorted(unknown)}")
        raw["cameras"] = tuple(raw.get("cameras", CAMERAS))
        raw["expert"] = tuple(raw.get("expert", ()))
        scene = Path(raw["scene"])
        if not scene.is_absolute():
            # A user's spec names its scene relative to its own folder; ours relative to sim/assets/.
            local = path.parent / scene
            raw["scene"] = str(local.resolve()) if local.is_file() else raw["scene"]
        return cls(**raw)


_REGISTRY: dict[str, TaskSpec] = {}


def register_task_file(path: str | Path) -> TaskSpec:
    spec = TaskSpec.from_file(path)
    _REGISTRY[spec.name] = spec
    return spec


def _load_builtin() -> None:
    if not _REGISTRY:
        for path in sorted(TASKS_DIR.glob("*.yaml")):
            register_task_file(path)


def task_names() -> list[str]:
    _load_builtin()
    return list(_REGISTRY)


def get_task(name: str) -> TaskSpec:
    _load_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}: expected one of {list(_REGISTRY)}")
    return _REGISTRY[name]


# ---------------------------------------------------------------------------------------------------------
# Success predicates. Each is built once per env and updated every control step with the current state.


class SuccessPredicate(abc.ABC):
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:  # noqa: B027 - optional hook
        """Record what the predicate measures relative to (start height, ...)."""

    @abc.abstractmethod
    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData, dt: float) -> bool:
        """Whether the task is solved now; ``dt`` is the time since the previous call."""


class JointWithin(SuccessPredicate):
    """|q - target| <= tolerance for one joint (drawer closed, door shut)."""

    def __init__(self, model: mujoco.MjModel, joint: str, target: float, tolerance: float):
        self.qpos_adr = model.jnt_qposadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)]
        self.target, self.tolerance = target, tolerance

    def __call__(self, model, data, dt):
        return bool(abs(data.qpos[self.qpos_adr] - self.target) <= self.tolerance)


class LiftedAndHeld(SuccessPredicate):
    """A body at least ``height`` above its start height for ``hold_s`` seconds in a row."""

    def __init__(self, model: mujoco.MjModel, body: str, height: float, hold_s: float):
        self.body = _id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        self.height, self.hold_s = height, hold_s
        self.start_z, self.held_for = 0.0, 0.0

    def reset(self, model, data):
        self.start_z, self.held_for = float(data.xpos[self.body, 2]), 0.0

    def __call__(self, model, data, dt):
        lifted = data.xpos[self.body, 2] - self.start_z >= self.height
        self.held_for = self.held_for + dt if lifted else 0.0
        return self.held_for >= self.hold_s - 1e-9


class RestsInZone(SuccessPredicate):
    """A body at rest, upright, on its start height, with its centre within ``radius`` of a site (xy)."""

    def __init__(self, model, body: str, site: str, radius: float, upright_cos: float, max_speed: float):
        self.body = _id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        self.site = _id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        self.radius, self.upright_cos, self.max_speed = radius, upright_cos, max_speed
        self.start_z = 0.0

    def reset(self, model, data):
        self.start_z = float(data.xpos[self.body, 2])

    def __call__(self, model, data, dt):
        centre_xy = data.xipos[self.body, :2]
        in_zone = np.linalg.norm(centre_xy - data.site_xpos[self.site, :2]) <= self.radius
        upright = data.xmat[self.body, 8] >= self.upright_cos  # z axis of the body vs world z
        on_table = abs(data.xpos[self.body, 2] - self.start_z) <= 0.01
        speed = np.linalg.norm(data.cvel[self.body, 3:])
        return bool(in_zone and upright and on_table and speed <= self.max_speed)


_PREDICATES = {"joint_within": JointWithin, "lifted_and_held": LiftedAndHeld, "rests_in_zone": RestsInZone}


def make_success(model: mujoco.MjModel, success: Mapping[str, Any]) -> SuccessPredicate:
    kwargs = dict(success)
    kind = kwargs.pop("type", None)
    if kind not in _PREDICATES:
        raise ValueError(f"unknown success type {kind!r}: expected one of {list(_PREDICATES)}")
    return _PREDICATES[kind](model, **kwargs)


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    idx = mujoco.mj_name2id(model, kind, name)
    if idx < 0:
        raise ValueError(f"the scene has no {kind.name[6:].lower()} named {name!r}")
    return idx


# ---------------------------------------------------------------------------------------------------------
# Start and solved states.


def object_root_pose(model: mujoco.MjModel, spec: TaskSpec) -> tuple[np.ndarray, np.ndarray]:
    """Nominal (pos, quat) of the object body as written in the scene."""
    body = _id(model, mujoco.mjtObj.mjOBJ_BODY, spec.object_body)
    return model.body_pos[body].copy(), model.body_quat[body].copy()


def place_object(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    spec: TaskSpec,
    nominal: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
) -> None:
    """Randomise the object's pose around ``nominal`` and sample its start joint values."""
    body = _id(model, mujoco.mjtObj.mjOBJ_BODY, spec.object_body)
    half = np.asarray(spec.randomize.get("position", [0.0, 0.0, 0.0]), dtype=float)
    yaw = np.deg2rad(spec.randomize.get("yaw_deg", 0.0)) * rng.uniform(-1.0, 1.0)
    pos = nominal[0] + rng.uniform(-half, half)
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), nominal[1])
    joint = _id(model, mujoco.mjtObj.mjOBJ_JOINT, spec.object_joint)
    if model.jnt_type[joint] == mujoco.mjtJoint.mjJNT_FREE:
        adr = model.jnt_qposadr[joint]
        data.qpos[adr : adr + 3] = pos
        data.qpos[adr + 3 : adr + 7] = quat
    else:
        # A fixed (articulated) object: its root pose is a model parameter of this env's own model.
        model.body_pos[body] = pos
        model.body_quat[body] = quat
    for name, (low, high) in spec.start_joints.items():
        data.qpos[model.jnt_qposadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]] = rng.uniform(low, high)


def apply_solved_state(model: mujoco.MjModel, data: mujoco.MjData, spec: TaskSpec) -> None:
    """Put the objects in the spec's solved state (for goal images and predicate checks)."""
    for name, value in spec.solved.get("joints", {}).items():
        data.qpos[model.jnt_qposadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]] = value
    mujoco.mj_forward(model, data)
    for name, how in spec.solved.get("bodies", {}).items():
        body = _id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        joint = model.body_jntadr[body]
        if joint < 0 or model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"solved state moves body {name!r}, which has no freejoint")
        adr = model.jnt_qposadr[joint]
        if "offset" in how:
            data.qpos[adr : adr + 3] += np.asarray(how["offset"], dtype=float)
        if "to_site" in how:
            site = data.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, how["to_site"])]
            # Move the body's centre of mass (what the predicates measure) onto the site, keep its height.
            data.qpos[adr : adr + 2] += site[:2] - data.xipos[body, :2]
    mujoco.mj_forward(model, data)


def solved_task_space(
    model: mujoco.MjModel, data: mujoco.MjData, spec: TaskSpec, objects: ObjectState
) -> np.ndarray:
    """The objects' task-space state (``ObjectState.task_space``) in the spec's solved state of the scene as
    ``data`` has it placed; ``data`` itself is left as it is."""
    scratch = mujoco.MjData(model)
    scratch.qpos[:], scratch.qvel[:] = data.qpos, data.qvel
    apply_solved_state(model, scratch, spec)
    return objects.task_space(scratch)
