"""The proxy trajectory file: what one proxy rollout did, step by step — the input of retargeting.

Per state t = 0..T (T+1 rows; row 0 is the reset state): sphere pose, phase, the grasp being held (-1 before
the interaction phase), the pose of every moving body and every object joint's qpos. Per action t = 0..T-1:
the action and its reward. The grasps themselves (pose in their body's frame, width, score) travel along, so
the file alone says where the gripper must close.

Stored as one ``.npz`` (arrays + a JSON header), written to a temporary name and moved into place.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.proxy.env import RELEASED
from lerobot_ag2manip.proxy.grasps import Grasp

TRAJECTORY_VERSION = 1
ARRAYS = (
    "sphere_pos",
    "sphere_quat",
    "phase",
    "grasp",
    "body_pos",
    "body_quat",
    "joint_qpos",
    "actions",
    "rewards",
)


@dataclass
class ProxyTrajectory:
    task: str
    camera: str
    seed: int
    control_dt: float
    success: bool
    success_step: int | None  # first step at which the task predicate held, or None
    grasps: list[Grasp]
    body_names: list[str]
    joint_names: list[str]
    joint_qpos_width: list[int]  # qpos entries per joint (1 hinge/slide, 7 free)
    sphere_pos: np.ndarray  # (T+1, 3) m
    sphere_quat: np.ndarray  # (T+1, 4) w x y z (the sphere does not turn: identity)
    phase: np.ndarray  # (T+1,) int8: 0 exploration, 1 interaction, 2 released
    grasp: np.ndarray  # (T+1,) int16 index into ``grasps``, -1 while exploring
    body_pos: np.ndarray  # (T+1, B, 3) m
    body_quat: np.ndarray  # (T+1, B, 4)
    joint_qpos: np.ndarray  # (T+1, sum(joint_qpos_width))
    actions: np.ndarray  # (T, A) in [-1, 1]: A = 3, or 4 with the release action
    rewards: np.ndarray  # (T,)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        steps = len(self.actions)
        width = np.shape(self.actions)[1] if np.ndim(self.actions) == 2 else 3
        expected = {
            "sphere_pos": (steps + 1, 3),
            "sphere_quat": (steps + 1, 4),
            "phase": (steps + 1,),
            "grasp": (steps + 1,),
            "body_pos": (steps + 1, len(self.body_names), 3),
            "body_quat": (steps + 1, len(self.body_names), 4),
            "joint_qpos": (steps + 1, sum(self.joint_qpos_width)),
            "actions": (steps, width if width in (3, 4) else 3),
            "rewards": (steps,),
        }
        for name, shape in expected.items():
            value = np.asarray(getattr(self, name))
            if value.shape != shape:
                raise ValueError(f"proxy trajectory field {name} has shape {value.shape}: expected {shape}")
            setattr(self, name, value)

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def release_row(self) -> int | None:
        """The first state row after the proxy let go (its step ran without the object), or None."""
        released = np.flatnonzero(self.phase == RELEASED)
        return int(released[0]) if released.size else None

    @property
    def attached_grasp(self) -> Grasp | None:
        taken = self.grasp[self.grasp >= 0]
        return self.grasps[int(taken[0])] if taken.size else None

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {
            "version": TRAJECTORY_VERSION,
            **{
                k: getattr(self, k)
                for k in ("task", "camera", "seed", "control_dt", "success", "success_step")
            },
            "grasps": [asdict(g) for g in self.grasps],
            "body_names": self.body_names,
            "joint_names": self.joint_names,
            "joint_qpos_width": self.joint_qpos_width,
            "extra": self.extra,
        }
        arrays = {k: getattr(self, k) for k in ARRAYS}
        with_header = {"header": np.array(json.dumps(header)), **arrays}
        # A file object, not a name: numpy would add ".npz" to the temporary name.
        write_file(path, lambda tmp: _savez(tmp, with_header))
        return path

    @classmethod
    def load(cls, path: str | Path) -> ProxyTrajectory:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"proxy trajectory {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as npz:
                header = json.loads(str(npz["header"]))
                arrays = {k: npz[k] for k in ARRAYS}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
            raise ValueError(f"proxy trajectory {path} is not a readable trajectory file ({err})") from err
        if header.get("version") != TRAJECTORY_VERSION:
            raise ValueError(
                f"proxy trajectory {path} has version {header.get('version')}: expected {TRAJECTORY_VERSION}"
            )
        header.pop("version")
        header["grasps"] = [Grasp(**g) for g in header["grasps"]]
        return cls(**header, **arrays)


class TrajectoryRecorder:
    """Collects a ``ProxyEnv`` episode into a ``ProxyTrajectory``: call ``record(env)`` after reset and after
    every step (with the step's action)."""

    def __init__(self):
        self.rows: dict[str, list] = {k: [] for k in ARRAYS}
        self.success_step: int | None = None

    def record(self, env, action: np.ndarray | None = None) -> None:
        d = env.data
        rows = self.rows
        rows["sphere_pos"].append(env.sphere_position())
        rows["sphere_quat"].append(d.xquat[env.proxy_body].copy())
        rows["phase"].append(env.phase)
        rows["grasp"].append(env.grasp_index)
        rows["body_pos"].append(d.xpos[env.moving_bodies].copy())
        rows["body_quat"].append(d.xquat[env.moving_bodies].copy())
        o = env.objects
        rows["joint_qpos"].append(
            np.concatenate([d.qpos[a : a + w] for a, w in zip(o.qpos_adr, o.qpos_width, strict=True)])
        )
        if action is not None:
            rows["actions"].append(np.asarray(action, dtype=np.float32))
            if env.is_success and self.success_step is None:
                self.success_step = len(rows["actions"])

    def finish(self, env, seed: int, rewards: np.ndarray, extra: dict | None = None) -> ProxyTrajectory:
        r = self.rows
        arrays = {
            "sphere_pos": np.array(r["sphere_pos"]),
            "sphere_quat": np.array(r["sphere_quat"]),
            "phase": np.array(r["phase"], dtype=np.int8),
            "grasp": np.array(r["grasp"], dtype=np.int16),
            "body_pos": np.array(r["body_pos"]),
            "body_quat": np.array(r["body_quat"]),
            "joint_qpos": np.array(r["joint_qpos"]),
            "actions": np.array(r["actions"], dtype=np.float32).reshape(-1, env.action_space.shape[0]),
            "rewards": np.asarray(rewards, dtype=np.float32),
        }
        return ProxyTrajectory(
            task=env.task,
            camera=env.camera,
            seed=int(seed),
            control_dt=float(env.control_dt),
            success=bool(env.is_success),
            success_step=self.success_step,
            grasps=list(env.grasps),
            body_names=[env.model.body(b).name for b in env.moving_bodies],
            joint_names=list(env.objects.joint_names),
            joint_qpos_width=list(env.objects.qpos_width),
            extra=extra or {},
            **arrays,
        )


def record_rollout(env, act: Callable[[np.ndarray], np.ndarray], seed: int, extra: dict | None = None):
    """One episode of ``act(observation) -> action`` in a ``ProxyEnv`` from ``reset(seed)``, recorded as a
    ``ProxyTrajectory`` (rewards are not computed here: NaN)."""
    obs, _ = env.reset(seed=seed)
    recorder = TrajectoryRecorder()
    recorder.record(env)
    for _ in range(env.settings.episode_steps):
        action = act(obs)
        obs, _, _, truncated, _ = env.step(action)
        recorder.record(env, action)
        if truncated:
            break
    return recorder.finish(env, seed, np.full(len(recorder.rows["actions"]), np.nan), extra)


def _savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with open(path, "wb") as file:
        np.savez_compressed(file, **arrays)
