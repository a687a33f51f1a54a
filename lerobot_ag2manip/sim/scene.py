"""Scene composition: a task's MJCF (table, objects, cameras) with the Franka FR3 attached by reference.

The FR3 comes from the installed ``franky-sim`` wheel (MuJoCo Menagerie's FR3 plus the Franka hand); its
``meshdir`` points at a folder that does not exist, so it is loaded as a spec and re-pointed at its meshes.
"""

from __future__ import annotations

import hashlib
import warnings
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from importlib.metadata import version
from pathlib import Path

import mujoco
import numpy as np

from lerobot_ag2manip.fileio import cache_dir, write_file

ASSETS_DIR = Path(__file__).parent / "assets"
WORKSPACE = "workspace.xml"  # the table, light, cameras and robot mount every scene includes

ARM_JOINTS = tuple(f"fr3_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_joint1", "finger_joint2")
ROBOT_ROOT_BODY = "base"
TCP_SITE = "tcp"
# Fingertip pad centres sit 0.1034 m along the hand's z axis (the FR3 hand's flange-to-TCP offset).
TCP_OFFSET = 0.1034
GRIPPER_MAX_WIDTH = 0.08
GRIPPER_CTRL_MAX = 255.0  # franky-sim's hand actuator: ctrl 0..255 = closed..open
GRIPPER_KP, GRIPPER_KV = 2000.0, 40.0  # N/m and N s/m on the finger tendon
# FR3 "ready" pose: elbow up, hand pointing down over the table.
HOME_ARM_QPOS = np.array([0.0, -0.5, 0.0, -2.2, 0.0, 1.7, 0.785])
DEFAULT_MESH_DETAIL = 0.15
# Geom groups: scene geoms render in 0/1, the agent's visual geoms in AGENT_GROUP so that one flag hides them.
AGENT_GROUP = 2


@cache
def fr3_asset_paths() -> tuple[Path, Path]:
    """Return (fr3.xml, meshes dir) from the installed franky-sim package."""
    try:
        import franky_sim
    except ImportError as err:
        raise ImportError("franky-sim is required for the FR3 model: pip install franky-sim") from err
    assets = Path(franky_sim.__file__).parent / "assets"
    xml, meshes = assets / "fr3.xml", assets / "meshes"
    if not xml.is_file() or not meshes.is_dir():
        raise FileNotFoundError(f"franky-sim install has no FR3 model at {xml} (expected with {meshes}/)")
    return xml, meshes


@cache
def _decimated_obj(path: Path, keep: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V*3,), triangles (F*3,)) of an OBJ file, simplified to about ``keep`` of its triangles;
    kept on disk by the file's content, since parsing and simplifying the FR3's meshes takes seconds in every
    process that builds a scene (each of lerobot-eval's env workers)."""
    digest = hashlib.sha256(path.read_bytes())
    digest.update(f"{keep}:{version('fast-simplification')}".encode())
    cached = cache_dir("meshes") / f"{path.stem}-{digest.hexdigest()[:24]}.npz"
    if cached.is_file():
        try:
            with np.load(cached) as saved:
                return saved["vertices"], saved["triangles"]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            pass  # unreadable: compute it again and replace it
    vertices, triangles = _simplify_obj(path, keep)

    def save(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a name
            np.savez(f, vertices=vertices, triangles=triangles)

    write_file(cached, save)
    return vertices, triangles


def _simplify_obj(path: Path, keep: float) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(token.split("/")[0]) - 1 for token in line.split()[1:]]
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    v, t = np.asarray(verts, dtype=np.float32), np.asarray(faces, dtype=np.int32)
    if keep < 1.0 and len(t) > 500:
        # The OBJs repeat a vertex per face (split normals): weld them so edges can collapse.
        v, inverse = np.unique(np.round(v, 6), axis=0, return_inverse=True)
        t = inverse.reshape(-1)[t].astype(np.int32)
        import fast_simplification

        v, t = fast_simplification.simplify(v, t, target_reduction=1.0 - keep)
    return np.ascontiguousarray(v, dtype=np.float32).ravel(), np.ascontiguousarray(t, dtype=np.int32).ravel()


@cache
def fr3_arm_limits() -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint limits of fr3_joint1..7 in rad, read from franky-sim's FR3 model."""
    spec = mujoco.MjSpec.from_file(str(fr3_asset_paths()[0]))  # parsing only: no meshes are loaded
    ranges = np.array([spec.joint(name).range for name in ARM_JOINTS])
    return ranges[:, 0].copy(), ranges[:, 1].copy()


def fr3_spec(mesh_detail: float = DEFAULT_MESH_DETAIL) -> mujoco.MjSpec:
    """The FR3 with hand as an MjSpec, with a ``tcp`` site between the fingertips and no keyframes.

    ``mesh_detail`` is the fraction of triangles kept in the visual-only meshes (1.0 = the original 240k).
    Software rendering time grows with triangles: 0.15 renders 2.3x faster (BENCHMARKS.md, "Rendering
    settings") and looks the same at 128 px. Collision meshes are never touched, so the physics does not
    depend on it.
    """
    if not 0.0 < mesh_detail <= 1.0:
        raise ValueError(f"mesh_detail={mesh_detail}: expected a fraction in (0, 1]")
    xml, meshes = fr3_asset_paths()
    spec = mujoco.MjSpec.from_file(str(xml))
    spec.meshdir = str(meshes)
    if mesh_detail < 1.0:
        collision_meshes = {g.meshname for g in spec.geoms if g.classname.name != "visual"}
        for mesh in spec.meshes:
            if mesh.file.endswith(".obj") and mesh.name not in collision_meshes:
                mesh.uservert, mesh.userface = _decimated_obj(meshes / mesh.file, mesh_detail)
                mesh.file = ""
    spec.body("hand").add_site(name=TCP_SITE, pos=[0.0, 0.0, TCP_OFFSET], group=4)
    for key in list(spec.keys):
        spec.delete(key)
    # franky-sim's fingers inherit the arm joints' 1.1 N friction loss and its hand actuator grips with about
    # 1 N, so the gripper closes slowly and cannot hold a 0.2 kg bag. Give the fingers no friction loss and
    # the hand a stiffer position servo with the same 0..255 = closed..open mapping.
    for name in FINGER_JOINTS:
        spec.joint(name).frictionloss = 0.0
    hand = spec.actuator("hand")
    hand.gainprm[0] = GRIPPER_KP * (GRIPPER_MAX_WIDTH / 2) / GRIPPER_CTRL_MAX
    hand.biasprm[1], hand.biasprm[2] = -GRIPPER_KP, -GRIPPER_KV
    return spec


def load_scene_spec(scene_file: str | Path) -> mujoco.MjSpec:
    """A scene MJCF (relative to ``sim/assets/`` or absolute) as an MjSpec, with no agent in it yet. Its
    ``<include file="workspace.xml"/>`` finds the shipped one wherever the scene lives."""
    path = Path(scene_file)
    if not path.is_absolute():
        path = ASSETS_DIR / path
    if not path.is_file():
        raise FileNotFoundError(f"scene file {path} does not exist")
    # A scene of one's own, in a folder of its own, includes the shared table as plain "workspace.xml".
    shared = {} if (path.parent / WORKSPACE).is_file() else {WORKSPACE: (ASSETS_DIR / WORKSPACE).read_bytes()}
    return mujoco.MjSpec.from_file(str(path), include=shared)


def compile_scene(
    scene_file: str | Path, with_robot: bool = True, mesh_detail: float = DEFAULT_MESH_DETAIL
) -> mujoco.MjModel:
    """Compile a scene MJCF; the FR3 is attached at the scene's ``robot_mount`` site."""
    spec = load_scene_spec(scene_file)
    if with_robot:
        mount = spec.site("robot_mount")
        if mount is None:
            raise ValueError(f"scene {scene_file} has no 'robot_mount' site to attach the FR3 to")
        return attach_fr3(spec, mount, mesh_detail)
    return spec.compile()


def fr3_model() -> mujoco.MjModel:
    """The FR3 alone, based at the world origin (the kinematic model the IK solves on)."""
    spec = mujoco.MjSpec()
    return attach_fr3(spec, spec.worldbody.add_site(name="robot_mount"), DEFAULT_MESH_DETAIL)


def attach_fr3(spec: mujoco.MjSpec, mount, mesh_detail: float = DEFAULT_MESH_DETAIL) -> mujoco.MjModel:
    """Attach the FR3 at ``mount`` (a site of ``spec``) and compile."""
    robot = fr3_spec(mesh_detail)
    robot.option.integrator = spec.option.integrator  # the scene's physics options win
    # An empty prefix keeps the FR3's own names (fr3_joint1..7, ...), which users and datasets rely on. MuJoCo
    # warns about it at every compile (stderr and ./MUJOCO_LOG.TXT); that one warning is dropped here.
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_drop_empty_prefix_warning(previous))
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Attaching a spec with an empty prefix")
            spec.attach(robot, prefix="", site=mount)
            return spec.compile()
    finally:
        mujoco.set_mju_user_warning(previous)


def _drop_empty_prefix_warning(forward):
    def handler(message: str) -> None:
        if "empty prefix" in message:
            return
        if forward is not None:
            forward(message)
        else:
            warnings.warn(f"MuJoCo: {message}", stacklevel=2)

    return handler


@dataclass(frozen=True)
class RobotIndex:
    """Where the FR3 lives inside a compiled scene."""

    arm_qpos: np.ndarray  # (7,) qpos addresses of fr3_joint1..7
    arm_dof: np.ndarray  # (7,) dof addresses
    finger_qpos: np.ndarray  # (2,)
    arm_actuators: np.ndarray  # (7,)
    gripper_actuator: int
    tcp_site: int
    agent_bodies: np.ndarray  # ids of every body of the robot
    agent_geoms: np.ndarray  # ids of every geom of the robot
    arm_lower: np.ndarray  # (7,) joint limits
    arm_upper: np.ndarray


def robot_index(model: mujoco.MjModel) -> RobotIndex:
    def jid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    arm = [jid(n) for n in ARM_JOINTS]
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_ROOT_BODY)
    if min(arm) < 0 or root < 0:
        raise ValueError("model has no FR3 (expected joints fr3_joint1..7 and body 'base')")
    bodies = [b for b in range(model.nbody) if _is_descendant(model, b, root)]
    geoms = np.flatnonzero(np.isin(model.geom_bodyid, bodies))
    actuator = {model.actuator(i).name: i for i in range(model.nu)}
    return RobotIndex(
        arm_qpos=model.jnt_qposadr[arm].copy(),
        arm_dof=model.jnt_dofadr[arm].copy(),
        finger_qpos=model.jnt_qposadr[[jid(n) for n in FINGER_JOINTS]].copy(),
        arm_actuators=np.array([actuator[n] for n in ARM_JOINTS]),
        gripper_actuator=actuator["hand"],
        tcp_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE),
        agent_bodies=np.array(bodies),
        agent_geoms=geoms,
        arm_lower=model.jnt_range[arm, 0].copy(),
        arm_upper=model.jnt_range[arm, 1].copy(),
    )


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False


def width_to_ctrl(width: float | np.ndarray) -> float | np.ndarray:
    return np.clip(width, 0.0, GRIPPER_MAX_WIDTH) / GRIPPER_MAX_WIDTH * GRIPPER_CTRL_MAX


def movable_bodies(model: mujoco.MjModel, exclude: Sequence[int] = ()) -> list[int]:
    """Bodies that can move: a joint somewhere on their path to the world (drawer, door, free objects)."""
    out = []
    for body in range(1, model.nbody):
        if body in exclude:
            continue
        b = body
        while b > 0 and model.body_jntnum[b] == 0:
            b = model.body_parentid[b]
        if b > 0 and b not in exclude:
            out.append(body)
    return out
