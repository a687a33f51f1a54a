"""Interactable regions, detected from rendered depth: antipodal parallel-jaw grasps on the moving bodies.

This replaces the paper's GraspNet. The scene (no agent) is rendered as depth + segmentation from the task's
cameras and a ring of virtual cameras around the object; the views are fused into one point cloud with
normals and body labels. Pairs of points on one movable body are kept as a grasp when

- they are at most the Franka's 8 cm apart (and at least ``min_width``),
- the jaw axis lies inside both friction cones (angle to each inward normal <= atan(mu)),
- the fingers and the palm, placed along the best free approach direction, enclose no scene points.

Each grasp is stored in its body's frame, so it moves with the drawer / door / bag it lies on. Frame
convention (the Franka hand's TCP): z = approach (palm -> fingertips), y = jaw closing axis, x = y x z.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.sim.render import geom_ids
from lerobot_ag2manip.sim.scene import GRIPPER_MAX_WIDTH, movable_bodies

GRASP_CACHE_VERSION = 3


@dataclass
class GraspSettings:
    """How grasps are sampled.

    Attributes:
        image_size: side of the square depth renders in pixels.
        ring_azimuths: number of virtual cameras per elevation, evenly spaced around the object.
        ring_elevations_deg: elevations of the virtual camera rings (MuJoCo convention: negative looks down).
        ring_distance: distance of the virtual cameras from the object's centre (m).
        voxel: voxel size of the fused cloud (m).
        max_width: largest jaw opening (m); the FR3 hand's is 0.08.
        min_width: smallest object thickness accepted (m).
        friction: Coulomb friction coefficient of the friction-cone test.
        finger_width, finger_thickness, finger_length: finger box (m), for the clearance test.
        palm_width, palm_depth: the palm behind the fingers (m).
        samples: candidate contact points drawn per body.
        keep: most grasps kept per task (greedy by score, at least ``separation`` apart).
        separation: smallest distance between kept grasp centres (m).
        seed: seed of the candidate sampling.
    """

    image_size: int = 160
    ring_azimuths: int = 8
    ring_elevations_deg: tuple[float, ...] = (-65.0, -35.0, -8.0, 8.0)
    ring_distance: float = 0.55
    voxel: float = 0.003
    max_width: float = GRIPPER_MAX_WIDTH
    min_width: float = 0.006
    friction: float = 0.5
    finger_width: float = 0.018
    finger_thickness: float = 0.01
    finger_length: float = 0.045
    palm_width: float = 0.2
    palm_depth: float = 0.03
    samples: int = 1500
    keep: int = 24
    separation: float = 0.02
    seed: int = 0


@dataclass
class Grasp:
    """One antipodal grasp. Positions in metres, quaternions (w, x, y, z).

    ``pos_local``/``quat_local`` are in the frame of ``body`` (what stays valid when the body moves);
    ``pos``/``quat`` are the world pose at detection time. ``score`` in [0, 1], higher is better."""

    body: str
    pos_local: list[float]
    quat_local: list[float]
    pos: list[float]
    quat: list[float]
    width: float
    score: float

    def world_pose(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(pos (3,), rotation (3, 3)) of the grasp in the current state."""
        body = model.body(self.body).id
        rot_local = np.empty(9)
        mujoco.mju_quat2Mat(rot_local, np.asarray(self.quat_local))
        rot_body = data.xmat[body].reshape(3, 3)
        return data.xpos[body] + rot_body @ np.asarray(self.pos_local), rot_body @ rot_local.reshape(3, 3)


@dataclass
class PointCloud:
    points: np.ndarray  # (N, 3) world
    normals: np.ndarray  # (N, 3) unit, pointing out of the surface (toward the camera that saw it)
    bodies: np.ndarray  # (N,) body id
    meta: dict = field(default_factory=dict)
    geoms: np.ndarray | None = None  # (N,) geom id


def _camera_views(model: mujoco.MjModel, data: mujoco.MjData, centre: np.ndarray, cameras, settings):
    """MjvCamera objects: the named task cameras, then the virtual rings around ``centre``."""
    views = []
    for name in cameras:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = model.camera(name).id
        views.append(cam)
    for elevation in settings.ring_elevations_deg:
        for k in range(settings.ring_azimuths):
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = centre
            cam.distance = settings.ring_distance
            cam.azimuth = 360.0 * k / settings.ring_azimuths
            cam.elevation = elevation
            views.append(cam)
    return views


def _backproject(depth: np.ndarray, glcam, position: np.ndarray, fovy_deg: float) -> np.ndarray:
    """(H, W, 3) world points of a depth image rendered from ``position`` with ``glcam``'s axes."""
    h, w = depth.shape
    forward = np.asarray(glcam.forward, dtype=float)
    up = np.asarray(glcam.up, dtype=float)
    right = np.cross(forward, up)
    tan_half = np.tan(np.deg2rad(fovy_deg) / 2)
    ys = (1 - 2 * (np.arange(h) + 0.5) / h) * tan_half
    xs = (2 * (np.arange(w) + 0.5) / w - 1) * tan_half * w / h
    rays = forward + xs[None, :, None] * right + ys[:, None, None] * up  # (H, W, 3), unit depth along axis
    return position + depth[..., None] * rays


def _normals(points: np.ndarray, geoms: np.ndarray, cam_pos: np.ndarray, max_jump: float = 0.01):
    """Per-pixel normals from central differences; invalid (False) on edges, depth jumps and background."""
    dx = points[1:-1, 2:] - points[1:-1, :-2]
    dy = points[2:, 1:-1] - points[:-2, 1:-1]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = n / np.maximum(norm, 1e-12)
    centre = points[1:-1, 1:-1]
    to_cam = cam_pos - centre
    n = np.where((np.sum(n * to_cam, axis=-1) < 0)[..., None], -n, n)
    g = geoms
    same_geom = (
        (g[1:-1, 2:] == g[1:-1, 1:-1])
        & (g[1:-1, :-2] == g[1:-1, 1:-1])
        & (g[2:, 1:-1] == g[1:-1, 1:-1])
        & (g[:-2, 1:-1] == g[1:-1, 1:-1])
    )
    valid = (g[1:-1, 1:-1] >= 0) & same_geom & (np.linalg.norm(dx, axis=-1) < 2 * max_jump)
    valid &= (np.linalg.norm(dy, axis=-1) < 2 * max_jump) & (norm[..., 0] > 0)
    # Grazing views give poor normals: keep surfaces seen within 80 degrees of head-on.
    cos_view = np.sum(n * to_cam, axis=-1) / np.maximum(np.linalg.norm(to_cam, axis=-1), 1e-12)
    valid &= cos_view > np.cos(np.deg2rad(80))
    return centre, n, valid


def fused_point_cloud(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    cameras: Sequence[str],
    centre: np.ndarray,
    settings: GraspSettings,
    hidden_groups: Sequence[int] = (),
) -> PointCloud:
    """Depth + segmentation from every view, fused into one voxel-downsampled cloud with normals."""
    size = settings.image_size
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, size)
    model.vis.global_.offheight = max(model.vis.global_.offheight, size)
    renderer = mujoco.Renderer(model, height=size, width=size)
    option = mujoco.MjvOption()
    for group in hidden_groups:
        option.geomgroup[group] = 0
    pts, nrm, bod, geo = [], [], [], []
    try:
        for cam in _camera_views(model, data, centre, cameras, settings):
            renderer.update_scene(data, camera=cam, scene_option=option)
            glcam = renderer.scene.camera[0]
            fovy = model.cam_fovy[cam.fixedcamid] if cam.type == mujoco.mjtCamera.mjCAMERA_FIXED else None
            fovy = model.vis.global_.fovy if fovy is None else fovy
            # scene.camera holds the two eyes of a stereo pair (ipd apart); a mono render is from their mean.
            glcam_pos = (
                np.asarray(renderer.scene.camera[0].pos) + np.asarray(renderer.scene.camera[1].pos)
            ) / 2
            renderer.enable_depth_rendering()
            depth = renderer.render().astype(np.float64)
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            seg = renderer.render()
            renderer.disable_segmentation_rendering()
            geoms = geom_ids(seg)
            world = _backproject(depth, glcam, glcam_pos, fovy)
            centre_pts, normals, valid = _normals(world, geoms, glcam_pos)
            g = geoms[1:-1, 1:-1][valid]
            pts.append(centre_pts[valid])
            nrm.append(normals[valid])
            bod.append(model.geom_bodyid[g])
            geo.append(g)
    finally:
        renderer.close()
    points, normals, bodies = np.concatenate(pts), np.concatenate(nrm), np.concatenate(bod)
    keys = np.floor(points / settings.voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return PointCloud(
        points[first], normals[first], bodies[first], {"views": len(pts)}, np.concatenate(geo)[first]
    )


def _approach_directions(axis: np.ndarray, count: int = 12) -> np.ndarray:
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    angles = 2 * np.pi * np.arange(count) / count
    return np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v


# Preferred approach: from above and from the robot's side of the table (the FR3 stands at the origin, +x).
PREFERRED_APPROACH = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)


def sample_grasps(cloud: PointCloud, bodies: Sequence[int], settings: GraspSettings) -> list[dict]:
    """Antipodal grasps on ``bodies`` (world frame), best first, as dicts (pos, rot, width, score, body).

    Antipodal pairs are cheap and many; the finger clearance test is not. Pairs are tried best cone first and
    skipped near an already accepted grasp, so the clearance test runs about ``keep`` times per region.
    Regions take turns (a region is one geom): the k-th best pair of every geom is tried before any geom's
    (k+1)-th, so flat rims with perfect normals cannot fill every slot and a round handle gets its grasps."""
    rng = np.random.default_rng(settings.seed)
    cos_cone = np.cos(np.arctan(settings.friction))
    pairs = []  # (cone quality, body, i, j)
    for body in bodies:
        on_body = np.flatnonzero(cloud.bodies == body)
        if on_body.size < 10:
            continue
        tree = cKDTree(cloud.points[on_body])
        picks = rng.choice(on_body, size=min(settings.samples, on_body.size), replace=False)
        for i, near in zip(
            picks, tree.query_ball_point(cloud.points[picks], settings.max_width), strict=True
        ):
            near = on_body[near]
            d = cloud.points[near] - cloud.points[i]
            dist = np.linalg.norm(d, axis=1)
            u = d / np.maximum(dist, 1e-9)[:, None]
            cos_p = -(u @ cloud.normals[i])  # the jaw at p pushes along -n_p, toward q
            cos_q = np.sum(u * cloud.normals[near], axis=1)  # q's outward normal points along u
            quality = np.where(
                (dist >= settings.min_width) & (cos_p >= cos_cone) & (cos_q >= cos_cone),
                np.minimum(cos_p, cos_q),
                -1.0,
            )
            best = int(np.argmax(quality))
            if quality[best] > 0:
                pairs.append((float(quality[best]), int(body), int(i), int(near[best])))
    pairs = _round_robin(pairs, cloud.geoms)
    # Clearance is tested against a coarser copy of the cloud: a finger box holds tens of its points.
    coarse = np.unique(
        np.floor(cloud.points / (2 * settings.voxel)).astype(np.int64), axis=0, return_index=True
    )[1]
    obstacles = cloud.points[coarse]
    tree = cKDTree(obstacles)
    kept, failed = [], []
    for cone, body, i, j in pairs:
        centre = (cloud.points[i] + cloud.points[j]) / 2
        if any(np.linalg.norm(centre - k["pos"]) < settings.separation for k in kept):
            continue
        if failed and np.min(np.linalg.norm(np.asarray(failed) - centre, axis=1)) < settings.separation / 4:
            continue  # a blocked spot stays blocked a few millimetres away
        grasp = _fit_fingers(obstacles, tree, cloud.points[i], cloud.points[j], settings)
        if grasp is None:
            failed.append(centre)
        else:
            cone_score = (cone - cos_cone) / (1 - cos_cone)
            grasp.update(body=body, score=float(0.5 * cone_score + 0.5 * grasp["free"]))
            kept.append(grasp)
        if len(kept) >= settings.keep:
            break
    kept.sort(key=lambda g: -g["score"])
    return kept


def _round_robin(pairs: list[tuple], geoms: np.ndarray | None) -> list[tuple]:
    """Pairs ordered by their rank among the pairs of the same geom (of the first point), then by quality."""
    pairs = sorted(pairs, key=lambda pair: -pair[0])
    if geoms is None:
        return pairs
    rank: dict[int, int] = {}
    keyed = []
    for pair in pairs:
        geom = int(geoms[pair[2]])
        rank[geom] = rank.get(geom, -1) + 1
        keyed.append((rank[geom], -pair[0], pair))
    keyed.sort(key=lambda item: item[:2])
    return [pair for _, _, pair in keyed]


def _fit_fingers(obstacles: np.ndarray, tree: cKDTree, p: np.ndarray, q: np.ndarray, settings: GraspSettings):
    """The preferred approach direction whose fingers and palm enclose no scene points, or None."""
    s = settings
    axis = (q - p) / np.linalg.norm(q - p)
    centre, width = (p + q) / 2, float(np.linalg.norm(q - p))
    reach = np.hypot(s.palm_width / 2, s.finger_length + s.palm_depth) + 0.01
    nearby = obstacles[tree.query_ball_point(centre, reach)] - centre
    approaches = _approach_directions(axis)  # (K, 3)
    sides = np.cross(approaches, axis)
    # Obstacle coordinates in every candidate gripper frame at once: along the jaw, sideways, along approach.
    along_jaw = nearby @ axis  # (M,)
    sideways = sides @ nearby.T  # (K, M)
    forward = approaches @ nearby.T  # (K, M)
    # Fingers: just outside each contact along the jaw, from the palm to 1 cm past the centre.
    outside = np.abs(along_jaw) - width / 2 - 0.002
    in_finger = (outside >= 0) & (outside <= s.finger_thickness)
    in_finger = in_finger[None] & (np.abs(sideways) <= s.finger_width / 2)
    in_finger &= (forward >= -s.finger_length) & (forward <= 0.01)
    in_palm = (np.abs(along_jaw) <= s.palm_width / 2)[None] & (np.abs(sideways) <= s.finger_width)
    in_palm &= (forward <= -s.finger_length) & (forward >= -s.finger_length - s.palm_depth)
    free = (in_finger.sum(axis=1) <= 2) & (in_palm.sum(axis=1) <= 2)
    if not free.any():
        return None
    preference = (1 + approaches @ PREFERRED_APPROACH) / 2
    k = int(np.argmax(np.where(free, preference, -1.0)))
    # TCP frame: x = y x z, y = jaw axis, z = approach.
    rot = np.stack([np.cross(axis, approaches[k]), axis, approaches[k]], axis=1)
    return {"pos": centre, "rot": rot, "width": width, "free": float(preference[k])}


def _to_local(model, data, body: int, pos: np.ndarray, rot: np.ndarray) -> tuple[list, list]:
    rot_body = data.xmat[body].reshape(3, 3)
    pos_local = rot_body.T @ (pos - data.xpos[body])
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (rot_body.T @ rot).ravel())
    return pos_local.tolist(), quat.tolist()


def detect_grasps(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    cameras: Sequence[str],
    settings: GraspSettings | None = None,
    exclude_bodies: Sequence[int] = (),
    hidden_groups: Sequence[int] = (),
    label: str = "scene",
) -> list[Grasp]:
    """Grasps on the movable bodies of the current state; raises if none is found."""
    settings = settings or GraspSettings()
    bodies = movable_bodies(model, exclude_bodies)
    if not bodies:
        raise ValueError(
            f"{label}: no movable body (no joint besides the agent's) to find interactable regions on"
        )
    geoms = np.flatnonzero(np.isin(model.geom_bodyid, bodies))
    lo = np.min(data.geom_xpos[geoms] - model.geom_rbound[geoms, None], axis=0)
    hi = np.max(data.geom_xpos[geoms] + model.geom_rbound[geoms, None], axis=0)
    cloud = fused_point_cloud(model, data, cameras, (lo + hi) / 2, settings, hidden_groups)
    raw = sample_grasps(cloud, bodies, settings)
    if not raw:
        names = [model.body(b).name for b in bodies]
        raise ValueError(
            f"{label}: no interactable region found (no antipodal grasp <= {settings.max_width} m wide with "
            f"finger clearance on the movable bodies {names}); the object may be too large or unseen"
        )
    grasps = []
    for g in raw:
        pos_local, quat_local = _to_local(model, data, g["body"], g["pos"], g["rot"])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, g["rot"].ravel())
        grasps.append(
            Grasp(
                model.body(g["body"]).name,
                pos_local,
                quat_local,
                g["pos"].tolist(),
                quat.tolist(),
                round(g["width"], 5),
                round(g["score"], 4),
            )
        )
    return grasps


def grasp_cache_key(scene_files: Sequence[Path], task_text: str, seed: int, settings: GraspSettings) -> str:
    digest = hashlib.sha256()
    for file in scene_files:
        digest.update(Path(file).read_bytes())
    digest.update(task_text.encode())
    digest.update(json.dumps({"seed": seed, "settings": asdict(settings), "v": GRASP_CACHE_VERSION}).encode())
    return digest.hexdigest()[:20]


def save_grasps(grasps: Sequence[Grasp], path: Path) -> Path:
    write_file(path, lambda tmp: tmp.write_text(json.dumps([asdict(g) for g in grasps], indent=1)))
    return path


def load_grasps(path: Path) -> list[Grasp]:
    try:
        return [Grasp(**g) for g in json.loads(Path(path).read_text())]
    except (json.JSONDecodeError, TypeError) as err:
        raise ValueError(
            f"grasp file {path} is corrupt ({err}); delete it to detect the grasps again"
        ) from err


def project(model, data, camera: str, points: np.ndarray, height: int, width: int) -> np.ndarray:
    """(N, 2) pixel coordinates (u, v) of world points in a named camera's image."""
    cam = model.camera(camera).id
    rot = data.cam_xmat[cam].reshape(3, 3)
    local = (np.atleast_2d(points) - data.cam_xpos[cam]) @ rot  # camera looks along -z, y up
    focal = height / 2 / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    z = np.maximum(-local[:, 2], 1e-6)
    return np.stack([width / 2 + focal * local[:, 0] / z, height / 2 - focal * local[:, 1] / z], axis=1)


def draw_grasps(image: np.ndarray, model, data, camera: str, grasps: Sequence[Grasp]) -> np.ndarray:
    """The image with each grasp drawn as a gripper outline (green = best score, red = worst)."""
    import cv2

    out = np.ascontiguousarray(image.copy())
    h, w = out.shape[:2]
    scores = np.array([g.score for g in grasps])
    span = max(scores.max() - scores.min(), 1e-6) if len(scores) else 1.0
    for g, s in zip(grasps, scores, strict=True):
        pos, rot = g.world_pose(model, data)
        jaw, approach = rot[:, 1], rot[:, 2]
        half = jaw * g.width / 2
        tips = [pos - half, pos + half]
        bases = [t - approach * 0.04 for t in tips]
        wrist = pos - approach * 0.07
        uv = project(model, data, camera, np.array([*tips, *bases, wrist, pos]), h, w).astype(int)
        t = (s - scores.min()) / span
        colour = (int(255 * (1 - t)), int(255 * t), 0)
        thick = max(1, h // 160)
        for a, b in ((0, 2), (1, 3), (2, 3)):
            cv2.line(out, tuple(uv[a]), tuple(uv[b]), colour, thick, cv2.LINE_AA)
        cv2.line(out, tuple((uv[2] + uv[3]) // 2), tuple(uv[4]), colour, thick, cv2.LINE_AA)
        cv2.circle(out, tuple(uv[5]), thick + 1, (255, 255, 0), -1)
    return out
