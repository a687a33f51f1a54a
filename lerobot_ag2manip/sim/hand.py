"""A floating human-like hand with forearm: the stand-in for human videos (there are none on these machines).

The hand is kinematic (a mocap body, moved smoothly across the physics substeps) and built from skin-toned
capsules: palm, four two-segment fingers, a thumb, wrist and forearm, and a sleeve. Only the palm and the
knuckle ridge collide, so it pushes drawers and doors with its fist like a person does. Closing the hand
within ``GRASP_RADIUS`` of a grasp site of a free object welds the object to the palm (an equality
constraint activated at the current relative pose, not a teleport); opening it releases the object.

Hand frame: origin at the grip point (where a held handle sits), +x along the extended fingers, +z out of
the palm, the forearm leaves the wrist along -x and rises toward -z. ``sim.scripted.hand.HandScript``
drives it through the task's stage plan (the same plan as the FR3 expert's TCP) with per-episode speed,
curved paths, a physiological tremor and idle sway, so its videos move unlike the Franka's.

Action and state: ``hand.x, hand.y, hand.z`` (m, world), ``hand.qw .. hand.qz`` (orientation) and
``hand.grip`` (0 open .. 1 closed).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from lerobot_ag2manip.geometry import axis_angle_quat, quat_inverse, quat_mul, quat_rotate, slerp
from lerobot_ag2manip.sim.embodiment import Embodiment
from lerobot_ag2manip.sim.scene import AGENT_GROUP

if TYPE_CHECKING:
    from lerobot_ag2manip.sim.tasks import TaskSpec

HAND_BODY = "human_hand"
GRASP_RADIUS = 0.03  # m between the grip point and a grasp site for a closing hand to take hold
GRIP_CLOSE, GRIP_OPEN = 0.6, 0.4  # hysteresis on the commanded grip
CURL_TIME_CONSTANT = 0.08  # s: how fast the fingers follow the commanded grip
SKIN_RGBA = (0.86, 0.66, 0.54, 1.0)
SLEEVE_RGBA = (0.22, 0.32, 0.55, 1.0)
# (knuckle y, proximal length, distal length) for index .. little finger; the thumb sits on -y (a right hand).
FINGERS = ((0.026, 0.042, 0.032), (0.009, 0.046, 0.035), (-0.008, 0.044, 0.033), (-0.024, 0.036, 0.027))
FINGER_CURL = (1.45, 1.35)  # proximal, distal joint angle (rad) of a closed hand
THUMB_CURL = 0.9
PALM_Z = -0.03  # palm centre behind the grip point
REST_POS = np.array([0.08, -0.3, 0.36])  # where the hand waits before reaching in (it enters from the side)
REST_QUAT = np.array([0.0, 1.0, 0.0, 0.0])  # palm down, fingers along +x
WORKSPACE_LOW = np.array([-0.4, -0.9, -0.05])
WORKSPACE_HIGH = np.array([1.4, 0.9, 1.2])


def add_hand(spec: mujoco.MjSpec) -> list[str]:
    """Add the hand (mocap root ``human_hand``) to a scene spec; returns its finger joint names."""
    skin = spec.add_material(name="hand_skin", rgba=SKIN_RGBA)
    sleeve = spec.add_material(name="hand_sleeve", rgba=SLEEVE_RGBA)
    hand = spec.worldbody.add_body(name=HAND_BODY, mocap=True, pos=REST_POS, quat=REST_QUAT)

    def capsule(body, name, start, end, radius, collide=False, material=skin):
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[*start, *end],
            size=[radius, 0, 0],
            material=material.name,
            group=AGENT_GROUP,
            contype=int(collide),
            conaffinity=int(collide),
            friction=[1.0, 0.01, 0.001],
        )

    for i, y in enumerate((-0.02, 0.0, 0.02)):
        capsule(hand, f"hand_palm{i}", (-0.062, y, PALM_Z), (-0.012, y * 1.2, PALM_Z), 0.015, collide=True)
    capsule(hand, "hand_knuckles", (0.0, -0.03, PALM_Z), (0.0, 0.032, PALM_Z), 0.013, collide=True)
    capsule(hand, "hand_wrist", (-0.07, 0.0, PALM_Z - 0.004), (-0.1, 0.0, PALM_Z - 0.012), 0.022)
    rise = np.array([-np.cos(0.42), 0.0, -np.sin(0.42)])  # the forearm climbs 24 degrees toward the elbow
    wrist = np.array([-0.1, 0.0, PALM_Z - 0.012])
    elbow = wrist + 0.26 * rise
    capsule(hand, "hand_forearm", wrist, elbow, 0.026)
    capsule(hand, "hand_sleeve", elbow - 0.02 * rise, elbow + 0.3 * rise, 0.04, material=sleeve)

    joints = []
    axis = [0.0, -1.0, 0.0]  # positive angles curl the fingers toward the palm side (+z)
    for i, (y, proximal, distal) in enumerate(FINGERS):
        base = hand.add_body(name=f"hand_finger{i}", pos=[0.004, y, PALM_Z])
        base.add_joint(name=f"hand_finger{i}_mcp", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis)
        capsule(base, f"hand_finger{i}_proximal", (0, 0, 0), (proximal, 0, 0), 0.0088)
        tip = base.add_body(name=f"hand_finger{i}_tip", pos=[proximal, 0, 0])
        tip.add_joint(name=f"hand_finger{i}_pip", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis)
        capsule(tip, f"hand_finger{i}_distal", (0, 0, 0), (distal, 0, 0), 0.0078)
        joints += [f"hand_finger{i}_mcp", f"hand_finger{i}_pip"]
    thumb = hand.add_body(
        name="hand_thumb", pos=[-0.045, -0.03, PALM_Z + 0.004], quat=axis_angle_quat([0, 0, 1], -0.8)
    )
    thumb.add_joint(name="hand_thumb_cmc", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.3, 0.4, -1.0])
    capsule(thumb, "hand_thumb_proximal", (0, 0, 0), (0.045, 0, 0.006), 0.011)
    capsule(thumb, "hand_thumb_distal", (0.045, 0, 0.006), (0.072, 0, 0.014), 0.0085)
    joints.append("hand_thumb_cmc")
    for body in [b for b in spec.bodies if b.name.startswith("hand_")]:
        for geom in body.geoms:
            geom.mass = 0.01  # the fingers are moved kinematically; keep their dynamics negligible
    return joints


class HandEmbodiment(Embodiment):
    """The floating hand in a task's scene. Action: target grip-point pose + grip (see module doc)."""

    name = "hand"
    robot_type = "human_hand"
    state_names = tuple(f"hand.{k}" for k in ("x", "y", "z", "qw", "qx", "qy", "qz", "grip"))
    action_names = state_names

    def __init__(self, task: TaskSpec):
        self.task = task
        self._grasp_sites = tuple(s["site"] for s in task.expert if s.get("grasp") and "site" in s)
        self.action_low = np.r_[WORKSPACE_LOW, -np.ones(4), 0.0].astype(np.float32)
        self.action_high = np.r_[WORKSPACE_HIGH, np.ones(4), 1.0].astype(np.float32)

    def compile(self, spec: mujoco.MjSpec) -> mujoco.MjModel:
        self._finger_joints = add_hand(spec)
        self._holds_free_object = False
        obj = spec.body(self.task.object_body)
        if obj is not None and any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in obj.joints):
            # A free object is held by a weld; contacts with the palm would fight it.
            self._holds_free_object = True
            spec.add_exclude(bodyname1=HAND_BODY, bodyname2=self.task.object_body)
            spec.add_equality(
                name="hand_grasp",
                type=mujoco.mjtEq.mjEQ_WELD,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1=HAND_BODY,
                name2=self.task.object_body,
                active=False,
                solref=[0.01, 1.0],
            )
        return spec.compile()

    def bind(self, model: mujoco.MjModel) -> None:
        hand = model.body(HAND_BODY).id
        self._mocap = model.body_mocapid[hand]
        bodies = [b for b in range(model.nbody) if model.body(b).name.startswith("hand_") or b == hand]
        self.agent_geoms = np.flatnonzero(np.isin(model.geom_bodyid, bodies))
        joints = [model.joint(n).id for n in self._finger_joints]
        self._finger_qpos = model.jnt_qposadr[joints]
        self._finger_dof = model.jnt_dofadr[joints]
        self._finger_closed = np.array([*FINGER_CURL * len(FINGERS), THUMB_CURL])
        self._object = model.body(self.task.object_body).id
        self._grasp_site_ids = [model.site(s).id for s in self._grasp_sites]
        self._weld = model.equality("hand_grasp").id if self._holds_free_object else -1

    def reset(self, model, data, rng):
        data.mocap_pos[self._mocap] = REST_POS + rng.uniform(-0.04, 0.04, 3)
        data.mocap_quat[self._mocap] = quat_mul(axis_angle_quat([0, 0, 1], rng.uniform(-0.3, 0.3)), REST_QUAT)
        self._curl = 0.0
        self._set_fingers(data)
        if self._weld >= 0:
            data.eq_active[self._weld] = 0

    def step(self, model, data, action, n_substeps):
        quat = np.asarray(action[3:7], dtype=float)
        norm = np.linalg.norm(quat)
        if norm < 1e-6:
            raise ValueError(f"action[hand.qw..hand.qz]={quat.tolist()}: expected a non-zero quaternion")
        quat = quat / norm
        pos0, quat0 = data.mocap_pos[self._mocap].copy(), data.mocap_quat[self._mocap].copy()
        grip = float(action[7])
        blend = min(1.0, model.opt.timestep / CURL_TIME_CONSTANT)
        for k in range(1, n_substeps + 1):
            s = k / n_substeps
            data.mocap_pos[self._mocap] = pos0 + s * (action[:3] - pos0)
            data.mocap_quat[self._mocap] = slerp(quat0, quat, s)
            self._curl += blend * (grip - self._curl)
            self._set_fingers(data)
            mujoco.mj_step(model, data)
        self._update_grasp(model, data, grip)

    def state(self, data):
        return np.r_[data.mocap_pos[self._mocap], data.mocap_quat[self._mocap], self._curl].astype(np.float32)

    def _set_fingers(self, data: mujoco.MjData) -> None:
        data.qpos[self._finger_qpos] = self._curl * self._finger_closed
        data.qvel[self._finger_dof] = 0.0

    def _update_grasp(self, model: mujoco.MjModel, data: mujoco.MjData, grip: float) -> None:
        if self._weld < 0:
            return
        held = bool(data.eq_active[self._weld])
        if held and grip < GRIP_OPEN:
            data.eq_active[self._weld] = 0
        elif not held and grip > GRIP_CLOSE and self._curl > GRIP_CLOSE:
            grip_point = data.mocap_pos[self._mocap]
            near = [np.linalg.norm(data.site_xpos[s] - grip_point) for s in self._grasp_site_ids]
            if near and min(near) <= GRASP_RADIUS:
                # Weld at the current relative pose: the object's pose in the hand's frame.
                hand_quat_inv = quat_inverse(data.mocap_quat[self._mocap])
                rel_pos = quat_rotate(hand_quat_inv, data.xpos[self._object] - grip_point)
                rel_quat = quat_mul(hand_quat_inv, data.xquat[self._object])
                model.eq_data[self._weld, :3] = 0.0
                model.eq_data[self._weld, 3:6] = rel_pos
                model.eq_data[self._weld, 6:10] = rel_quat
                model.eq_data[self._weld, 10] = 1.0
                data.eq_active[self._weld] = 1
