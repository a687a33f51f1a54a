"""Robot-silhouette masks: render the FR3 alone from a dataset's joint states through a calibrated camera.

Works on any Franka FR3 dataset whose ``observation.state`` starts with the 7 joint positions followed by the
gripper opening width (this package's layout), real or simulated, given each camera's pose in the robot base
frame and its vertical field of view. The silhouette covers the whole arm, including parts hidden behind
objects: a superset of the visible agent, which is what inpainting should remove anyway.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from lerobot_ag2manip.sim.render import CameraRenderer, RenderSettings
from lerobot_ag2manip.sim.scene import attach_fr3, load_scene_spec, robot_index


@dataclass(frozen=True)
class CameraPose:
    """A camera in the robot base frame: position (m), MuJoCo ``xyaxes`` (image right, up), fovy (deg)."""

    pos: tuple[float, float, float]
    xyaxes: tuple[float, float, float, float, float, float]
    fovy: float

    def quat(self) -> list[float]:
        x, y = np.asarray(self.xyaxes[:3], dtype=float), np.asarray(self.xyaxes[3:], dtype=float)
        x /= np.linalg.norm(x)
        y -= x * np.dot(x, y)  # MuJoCo orthogonalises y against x the same way
        y /= np.linalg.norm(y)
        rot = np.column_stack([x, y, np.cross(x, y)])
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.flatten())
        return quat.tolist()

    @classmethod
    def from_scene(cls, scene_file: str | Path, camera: str) -> CameraPose:
        """A named camera of one of this package's scenes (the simulated world's calibration)."""
        model = load_scene_spec(scene_file).compile()
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam < 0:
            raise ValueError(f"scene {Path(scene_file).name} has no camera {camera!r}")
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.cam_quat[cam])
        rot = rot.reshape(3, 3)
        return cls(tuple(model.cam_pos[cam]), tuple(np.r_[rot[:, 0], rot[:, 1]]), float(model.cam_fovy[cam]))

    @classmethod
    def load(cls, path: str | Path) -> dict[str, CameraPose]:
        """``{camera: {"pos": [...], "xyaxes": [...], "fovy": deg}}`` from a JSON file."""
        expected = 'expected {camera: {"pos": [x, y, z], "xyaxes": [6 numbers], "fovy": degrees}}'
        try:
            raw = json.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ValueError(f"camera poses {path}: not a readable JSON file ({err}); {expected}") from err
        if not isinstance(raw, dict) or not raw:
            raise ValueError(f"camera poses {path}: {expected}")
        poses = {}
        for name, v in raw.items():
            try:
                pose = cls(tuple(map(float, v["pos"])), tuple(map(float, v["xyaxes"])), float(v["fovy"]))
            except (TypeError, KeyError, ValueError) as err:
                raise ValueError(f"camera poses {path}: camera {name!r}: {err!r}; {expected}") from err
            values = np.array([*pose.pos, *pose.xyaxes, pose.fovy])
            if len(pose.pos) != 3 or len(pose.xyaxes) != 6 or not np.isfinite(values).all():
                raise ValueError(f"camera poses {path}: camera {name!r} has {v}; {expected}, all finite")
            if not 0 < pose.fovy < 180:
                raise ValueError(f"camera poses {path}: camera {name!r}: fovy={pose.fovy}, expected (0, 180)")
            poses[name] = pose
        return poses


class RobotSilhouette:
    """Renders (T, H, W) bool masks of the FR3 for joint states (T, >= 8) seen by one calibrated camera."""

    def __init__(self, pose: CameraPose, height: int, width: int):
        spec = mujoco.MjSpec()
        spec.worldbody.add_camera(name="calibrated", pos=list(pose.pos), quat=pose.quat(), fovy=pose.fovy)
        self.model = attach_fr3(spec, spec.worldbody.add_site(name="robot_mount"))
        self.data = mujoco.MjData(self.model)
        self.robot = robot_index(self.model)
        self.renderer = CameraRenderer(
            self.model, ["calibrated"], RenderSettings(height, width), self.robot.agent_geoms
        )

    def __call__(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] < 8:
            raise ValueError(
                f"states have shape {states.shape}: expected (T, 8+) joint positions + gripper width"
            )
        masks = []
        for state in states:
            self.data.qpos[self.robot.arm_qpos] = state[:7]
            self.data.qpos[self.robot.finger_qpos] = state[7] / 2
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)  # camera poses are not part of mj_kinematics
            masks.append(self.renderer.agent_mask(self.data, "calibrated"))
        return np.stack(masks)

    def close(self) -> None:
        self.renderer.close()


def intersection_over_union(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0
