"""The proxy agent (paper Sec. III-C): the task's scene with the robot replaced by a free-floating sphere.

Exploration phase: the action (3,) in [-1, 1] moves the sphere's position target by up to ``max_delta`` per
control step (clipped to a workspace box); three PD-driven slide joints track it. When the sphere's centre
comes within ``interact_radius`` of a detected grasp (``proxy/grasps.py``), the episode switches to the
interaction phase: a connect constraint ties the sphere to the grasp point of that body (the sphere is drawn
onto it by the constraint, no teleport), the PD servos and the sphere's contacts switch off, and the action
becomes a force of at most ``max_force`` newtons applied through the sphere at the grasp point.

With ``release_steps`` > 0 the action has a fourth component that opens the grip while holding; once it is
fully open the object is let go for good (the released phase): the object falls or settles under physics
alone, the sphere stays where it let go, and the rest of the episode's actions do nothing.

The sphere lives in the agent geom group: it collides in exploration, but the reward image never shows it.
Observation (float32): sphere position (3) and velocity (3), phase (1), the object's root pose (7), every
object joint's qpos and qvel — the paper's robot state r_t and environment state s_t — and, with a release
action, how far the grip is open (1).
"""

from __future__ import annotations

import copy
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from lerobot_ag2manip import fileio
from lerobot_ag2manip.proxy.grasps import (
    Grasp,
    GraspSettings,
    detect_grasps,
    grasp_cache_key,
    load_grasps,
    save_grasps,
)
from lerobot_ag2manip.sim.env import SETTLE_SUBSTEPS
from lerobot_ag2manip.sim.objects import ObjectState
from lerobot_ag2manip.sim.render import CameraRenderer, RenderSettings
from lerobot_ag2manip.sim.scene import AGENT_GROUP, ASSETS_DIR, load_scene_spec, movable_bodies
from lerobot_ag2manip.sim.tasks import (
    TaskSpec,
    apply_solved_state,
    get_task,
    make_success,
    object_root_pose,
    place_object,
    solved_task_space,
)

PROXY_BODY = "proxy"
PROXY_GEOM = "proxy_sphere"
EXPLORATION, INTERACTION, RELEASED = 0, 1, 2
# The sphere tracks a target that moves at most max_delta (3 cm) per control step; 10 cm beyond r_int it
# cannot enter a region within one step, so the entry test may skip that step's substeps.
ENTRY_CHECK_MARGIN = 0.1
# Moving bodies within this (m, and quaternion units) of the last reward image's poses look the same at the
# reward images' size (a 64 px pixel spans about 1 cm of the table).
STATIC_TOLERANCE = 1e-5


@dataclass
class ProxySettings:
    """The proxy agent and its episode.

    Attributes:
        radius: collision radius of the sphere r_e (m).
        mass: sphere mass (kg); light, so that being drawn onto a grasp barely jolts the object.
        interact_radius: r_int (m): entering this distance of a grasp point starts the interaction phase.
        max_delta: largest position-target move per control step in exploration (m).
        max_force: largest force on the attached object in interaction (N, Euclidean norm).
        carry_damping: viscous damping (N s/m) on the sphere while it holds a free object, whose weight it
            also carries (gravity compensation), as a hand would. With both, a force moves a held bag at
            about F / c (at most 0.4 m/s, like the exploration phase's 3 cm per step) in any direction; with
            neither, PPO (even with the oracle reward) learned never to touch the bag (seen while this env
            was built; no benchmark keeps that run). Doors and drawers hang on their joints and get neither.
        carry_gravcomp: the share of a held free object's weight the sphere carries: 1 (default) holds it
            up wherever it is let be; below 1 the rest of its weight pulls it down at about
            (1 - share) m g / ``carry_damping``, so that it settles onto the table unless held up, as a hand
            that carries a weight does.
        release_steps: 0 (default): the proxy holds on to the end of the episode. n > 0: a fourth action
            component a opens the grip by a / n per interaction step (clipped to closed..open), and the proxy
            lets go when it is fully open (n steps of a = 1). The untrained policy's random actions open it
            fully in 11-23 % of 40-60-step holds at n = 8 (42-60 % at 5, 4-11 % at 10: a clipped Gaussian
            random walk), so PPO tries letting go without doing it at once. Tasks judged with the object at
            rest (MoveBasket) otherwise end with the object held, where the proxy's pushes undo them (at 3
            seeds it did not lift MoveBasket beyond the seed spread: BENCHMARKS, "A release action").
        kp: PD stiffness of the slide servos (N/m); damping is critical for ``mass``.
        control_hz: control rate; physics runs at the scene's timestep in between.
        episode_steps: control steps per episode (the paper uses 75).
        workspace_low, workspace_high: box the position target stays in (m, world frame).
        start: nominal start position of the sphere (m; about the FR3's home TCP).
        start_noise: half-range of the uniform noise added to ``start`` at reset (m).
    """

    radius: float = 0.02
    mass: float = 0.01
    interact_radius: float = 0.10
    max_delta: float = 0.03
    max_force: float = 10.0
    carry_damping: float = 25.0
    carry_gravcomp: float = 1.0
    release_steps: int = 0
    kp: float = 40.0
    control_hz: int = 15
    episode_steps: int = 75
    workspace_low: tuple[float, float, float] = (0.2, -0.45, 0.03)
    workspace_high: tuple[float, float, float] = (1.0, 0.45, 0.5)
    start: tuple[float, float, float] = (0.3, 0.0, 0.45)
    start_noise: float = 0.03

    def __post_init__(self):
        for name in ("radius", "mass", "interact_radius", "max_delta", "max_force", "kp"):
            if not getattr(self, name) > 0:
                raise ValueError(f"proxy {name}={getattr(self, name)}: expected a positive number")
        if self.carry_damping < 0:
            raise ValueError(f"proxy carry_damping={self.carry_damping}: expected >= 0")
        if not (isinstance(self.release_steps, int) and self.release_steps >= 0):
            raise ValueError(f"proxy release_steps={self.release_steps!r}: expected an int >= 0")
        if not 0 <= self.carry_gravcomp <= 1:
            raise ValueError(f"proxy carry_gravcomp={self.carry_gravcomp}: expected a share in [0, 1]")
        if self.control_hz <= 0 or self.episode_steps <= 0:
            raise ValueError(
                f"control_hz={self.control_hz}, episode_steps={self.episode_steps}: expected positive ints"
            )
        low, high = np.asarray(self.workspace_low), np.asarray(self.workspace_high)
        if low.shape != (3,) or high.shape != (3,) or np.any(low >= high):
            raise ValueError(
                f"workspace {self.workspace_low}..{self.workspace_high}: expected low < high in x, y, z"
            )
        if np.any(np.asarray(self.start) < low) or np.any(np.asarray(self.start) > high):
            raise ValueError(
                f"proxy start {self.start} is outside the workspace "
                f"{self.workspace_low}..{self.workspace_high}"
            )


def add_proxy(spec: mujoco.MjSpec, settings: ProxySettings, attachable: dict[str, bool]) -> None:
    """Add the sphere on three slide joints with PD servos, and one inactive attachment per attachable body
    (name -> whether it is a free body).

    A free body is held by a weld (a parallel gripper does not let the bag spin about the grasp point); an
    articulated one by a connect, which leaves the door free to turn about its hinge under the sphere."""
    body = spec.worldbody.add_body(name=PROXY_BODY, gravcomp=1.0)
    for axis, name in zip(np.eye(3), "xyz", strict=True):
        body.add_joint(name=f"proxy_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
    body.add_geom(
        name=PROXY_GEOM,
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[settings.radius, 0, 0],
        mass=settings.mass,
        group=AGENT_GROUP,
        rgba=[0.95, 0.3, 0.8, 1.0],
    )
    kv = 2.0 * np.sqrt(settings.kp * settings.mass)
    for name in "xyz":
        actuator = spec.add_actuator(
            name=f"proxy_{name}", target=f"proxy_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        actuator.set_to_position(kp=settings.kp, kv=kv)
    for name, free in attachable.items():
        spec.add_equality(
            name=f"attach_{name}",
            type=mujoco.mjtEq.mjEQ_WELD if free else mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1=PROXY_BODY,
            name2=name,
            active=False,
        )


def _scene_files(task: TaskSpec) -> list[Path]:
    scene = Path(task.scene)
    scene = scene if scene.is_absolute() else ASSETS_DIR / scene
    return [scene, *sorted(scene.parent.glob("*.xml"))]  # includes (workspace.xml) live beside it


class ProxyEnv(gym.Env):
    """One task with the proxy agent. See the module docstring.

    Args:
        task: task name.
        camera: the camera whose agent-free image is the reward image (default: the task's
            ``reward_camera``).
        image_size: side of the reward image (the encoder's input size).
        settings: the proxy and episode settings.
        grasps: interactable regions; ``None`` detects them (cached per scene and ``grasp_seed``).
        grasp_seed: reset seed of the scene state the grasps are detected in.
        grasp_settings: how grasps are detected.
        render_reward: render the reward image into ``info["reward_image"]`` at every step, and say in
            ``info["objects_in_bounds"]`` whether the objects are still in bounds (``objects_in_bounds``).
        reuse_static_frames: when no object moved since the last reward image (every moving body within
            ``STATIC_TOLERANCE``; the sphere is not in the image), put ``None`` in ``info["reward_image"]``
            instead of rendering the same picture again: the reward wrapper reuses its last embedding.
        cache_dir: where detected grasps are kept (default ``$AG2MANIP_CACHE/grasps``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(
        self,
        task: str,
        camera: str | None = None,
        image_size: int = 64,
        settings: ProxySettings | None = None,
        grasps: list[Grasp] | None = None,
        grasp_seed: int = 0,
        grasp_settings: GraspSettings | None = None,
        render_reward: bool = True,
        cache_dir: str | Path | None = None,
        reuse_static_frames: bool = True,
    ):
        self.task_spec = get_task(task)
        camera = self.task_spec.reward_camera if camera is None else camera
        self.task_spec.check_camera(camera)
        self.task, self.camera = self.task_spec.name, camera
        self.settings = settings or ProxySettings()
        self.render_mode = "rgb_array"
        s = self.settings
        spec = load_scene_spec(self.task_spec.scene)
        scene_model = spec.compile()
        free_joint = int(mujoco.mjtJoint.mjJNT_FREE)
        self.attachable = {
            scene_model.body(b).name: int(scene_model.jnt_type[scene_model.body_jntadr[b]]) == free_joint
            if scene_model.body_jntadr[b] >= 0
            else False
            for b in movable_bodies(scene_model)
        }
        add_proxy(spec, s, self.attachable)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.proxy_body = m.body(PROXY_BODY).id
        self.proxy_geom = m.geom(PROXY_GEOM).id
        self.proxy_qpos = np.array([m.joint(f"proxy_{n}").qposadr[0] for n in "xyz"])
        self.proxy_dof = np.array([m.joint(f"proxy_{n}").dofadr[0] for n in "xyz"])
        self.proxy_actuators = np.array([m.actuator(f"proxy_{n}").id for n in "xyz"])
        self._gravcomp = m.body_gravcomp.copy()
        self._servo_gain = m.actuator_gainprm[self.proxy_actuators].copy()
        self._servo_bias = m.actuator_biasprm[self.proxy_actuators].copy()
        self._contype, self._conaffinity = (
            int(m.geom_contype[self.proxy_geom]),
            int(m.geom_conaffinity[self.proxy_geom]),
        )
        self.attach_eq = {name: m.equality(f"attach_{name}").id for name in self.attachable}
        self.object_body = m.body(self.task_spec.object_body).id
        self.moving_bodies = [m.body(name).id for name in self.attachable]  # dict order: scene order
        self.objects = ObjectState.of_joints(
            m, [j for j in range(m.njnt) if m.jnt_bodyid[j] != self.proxy_body]
        )
        self.n_substeps = max(1, round(1.0 / s.control_hz / m.opt.timestep))
        self.control_dt = self.n_substeps * m.opt.timestep
        self.metadata = {**self.metadata, "render_fps": s.control_hz}
        self._nominal_object_pose = object_root_pose(m, self.task_spec)
        self.success = make_success(m, self.task_spec.success)
        self.image_size = image_size
        self.render_reward = render_reward
        self.reuse_static_frames = reuse_static_frames
        self._rendered_poses: np.ndarray | None = None  # moving-body poses of the last reward image
        self.renderer = CameraRenderer(
            m, [camera], RenderSettings(image_size, image_size), agent_geoms=[self.proxy_geom]
        )
        self._camera_id = m.camera(camera).id
        self._half_view = float(np.tan(np.deg2rad(m.cam_fovy[self._camera_id]) / 2))  # of a square image
        self.workspace_low = np.asarray(s.workspace_low, dtype=float)
        self.workspace_high = np.asarray(s.workspace_high, dtype=float)
        self.grasp_settings = grasp_settings or GraspSettings()
        self.cache_dir = Path(cache_dir) if cache_dir else fileio.cache_dir("grasps")
        self.grasps = grasps if grasps is not None else self.find_grasps(grasp_seed)
        if not self.grasps:
            raise ValueError(f"task {self.task}: the grasp list is empty (no interactable region)")
        unknown = {g.body for g in self.grasps} - set(self.attachable)
        if unknown:
            raise ValueError(f"grasps lie on {sorted(unknown)}: expected bodies of {self.attachable}")
        self._grasp_body = np.array([m.body(g.body).id for g in self.grasps])
        self._grasp_local = np.array([g.pos_local for g in self.grasps])
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4 if s.release_steps else 3,), dtype=np.float32)
        n_obs = 7 + 7 + sum(self.objects.qpos_width) + sum(self.objects.dof_width) + (s.release_steps > 0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n_obs,), dtype=np.float32)
        self.phase, self.grasp_index, self.t = EXPLORATION, -1, 0
        self.attach_distance = float("nan")
        self.grip_open = 0.0  # closed 0 .. 1 open, where the object is let go (release_steps > 0)
        self._gap = 0.0  # reach_gap() after the last step (or reset)
        self._target = np.zeros(3)
        self._start_image: np.ndarray | None = None
        self._solved_state = self._start_state = np.zeros(0)
        self._is_success = False

    # -- interactable regions ------------------------------------------------------------------------------

    def find_grasps(self, seed: int) -> list[Grasp]:
        """The grasps of this scene in the state ``reset(seed)`` starts in, detected once and cached."""
        task_text = json.dumps(asdict(self.task_spec), sort_keys=True, default=str)
        key = grasp_cache_key(_scene_files(self.task_spec), task_text, seed, self.grasp_settings)
        path = self.cache_dir / f"{self.task}-seed{seed}-{key}.json"
        if path.is_file():
            return load_grasps(path)
        self._reset_state(np.random.default_rng(seed))
        grasps = detect_grasps(
            self.model,
            self.data,
            self.task_spec.cameras,
            self.grasp_settings,
            exclude_bodies=[self.proxy_body],
            hidden_groups=[AGENT_GROUP],
            label=f"task {self.task}",
        )
        save_grasps(grasps, path)
        return grasps

    def grasp_positions(self) -> np.ndarray:
        """(G, 3) world positions of the grasp points in the current state."""
        d = self.data
        rot = d.xmat[self._grasp_body].reshape(-1, 3, 3)
        return d.xpos[self._grasp_body] + np.einsum("gij,gj->gi", rot, self._grasp_local)

    # -- gymnasium API -----------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._reset_state(self.np_random)
        self._gap = self.reach_gap()
        self.success.reset(self.model, self.data)
        self._solved_state = self._solved_object_state()
        self._start_state = self.object_state()
        self._is_success = False
        self._start_image = self._render_reward_image() if self.render_reward else None
        return self._observation(), {"is_success": False, "phase": self.phase}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"proxy action has shape {action.shape}: expected {self.action_space.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"proxy action {action.tolist()}: expected finite numbers")
        action = np.clip(action, -1.0, 1.0)
        m, d, s = self.model, self.data, self.settings
        gap_before = self._gap
        entered, effort = False, 0.0
        if self.phase == EXPLORATION:
            self._target = np.clip(
                self._target + s.max_delta * action[:3], self.workspace_low, self.workspace_high
            )
            d.ctrl[self.proxy_actuators] = self._target
            entered = self._explore(self.n_substeps)
        elif self.phase == INTERACTION:
            if s.release_steps:
                self.grip_open = float(np.clip(self.grip_open + action[3] / s.release_steps, 0.0, 1.0))
            if self.grip_open >= 1.0:
                self._release()  # before this step's physics, which then runs without a force
            else:
                force = s.max_force * action[:3]
                norm = np.linalg.norm(force)
                force = force if norm <= s.max_force else force * (s.max_force / norm)
                d.xfrc_applied[self.proxy_body, :3] = force
                effort = float(np.sum((force / s.max_force) ** 2))
            mujoco.mj_step(m, d, nstep=self.n_substeps)
        else:  # released: physics alone
            mujoco.mj_step(m, d, nstep=self.n_substeps)
        self.t += 1
        self._gap = self.reach_gap()
        self._is_success = self.success(m, d, self.control_dt)
        truncated = self.t >= s.episode_steps
        info = {
            "is_success": self._is_success,
            "phase": self.phase,
            "grasp": self.grasp_index,
            "entered_interaction": entered,
            "object_state": self.object_state(),
            "solved_state": self._solved_state,
            "start_state": self._start_state,
            "reach_gap": (gap_before, self._gap),
            "effort": effort,  # (|force| / max_force)^2 of the interaction phase, 0 while exploring
        }
        if self.render_reward:
            static = self.reuse_static_frames and self._rendered_poses is not None
            static = (
                static and np.abs(self._moving_body_poses() - self._rendered_poses).max() <= STATIC_TOLERANCE
            )
            info["reward_image"] = None if static else self._render_reward_image()
            info["objects_in_bounds"] = self.objects_in_bounds()
        return self._observation(), 0.0, False, truncated, info

    def render(self) -> np.ndarray:
        """The reward camera with the sphere drawn (for people; the reward never sees it)."""
        return self.renderer.rgb(self.data, self.camera, hide_agent=False)

    def close(self) -> None:
        if getattr(self, "renderer", None) is not None:
            self.renderer.close()
            self.renderer = None

    # -- what the reward, the trajectory file and the tests read -------------------------------------------

    @property
    def is_success(self) -> bool:
        return self._is_success

    @property
    def solved_state(self) -> np.ndarray:
        """The object's task-space state in this episode's solved scene (what the oracle compares to)."""
        return self._solved_state

    def reward_image(self) -> np.ndarray:
        """(S, S, 3) uint8: the reward camera without the sphere."""
        return self.renderer.rgb(self.data, self.camera, hide_agent=True)

    def start_image(self) -> np.ndarray:
        """The reward image at this episode's reset (for beta = S(z_0, z_g))."""
        return self.reward_image() if self._start_image is None else self._start_image

    def goal_image(self, seed: int = 0) -> np.ndarray:
        """The reward camera's agent-free image of the solved task from the scene ``reset(seed)`` starts in;
        the simulation and the episode (phase, step count, target, grasp) are left as they were."""
        m, saved = self.model, copy.copy(self.data)
        # Resetting places a fixed object by editing the model; put those parameters back afterwards.
        fields = (
            "body_pos",
            "body_quat",
            "actuator_gainprm",
            "actuator_biasprm",
            "geom_contype",
            "geom_conaffinity",
            "body_gravcomp",
            "dof_damping",
        )
        params = {name: getattr(m, name).copy() for name in fields}
        episode = (
            self.phase,
            self.grasp_index,
            self.t,
            self._target.copy(),
            self.attach_distance,
            self.grip_open,
        )
        try:
            self._reset_state(np.random.default_rng(seed))
            apply_solved_state(m, self.data, self.task_spec)
            return self.reward_image()
        finally:
            self.data = saved
            for name, value in params.items():
                getattr(m, name)[:] = value
            self.phase, self.grasp_index, self.t, self._target, self.attach_distance, self.grip_open = episode

    def object_state(self) -> np.ndarray:
        """Task-space object state the oracle compares: joint values (articulated) or the centre of mass of
        each free body (m)."""
        return self.objects.task_space(self.data)

    def reach_gap(self) -> float:
        """How far (m) the sphere's centre is outside the nearest interactable region; 0 once attached."""
        if self.phase != EXPLORATION:
            return 0.0
        return max(self._nearest_grasp()[1] - self.settings.interact_radius, 0.0)

    def objects_in_bounds(self) -> bool:
        """Whether every moving body's centre of mass is inside the workspace box (where the robot reaches)
        and in the reward camera's view."""
        centres = self.data.xipos[self.moving_bodies]
        inside = np.all((centres >= self.workspace_low) & (centres <= self.workspace_high))
        return bool(inside) and self.objects_in_view()

    def objects_in_view(self) -> bool:
        """Whether every moving body's centre of mass projects inside the reward camera's (square) image:
        the reward cannot judge what it does not see."""
        d, cam = self.data, self._camera_id
        # Camera frame: x right, y up, looking along -z.
        local = (d.xipos[self.moving_bodies] - d.cam_xpos[cam]) @ d.cam_xmat[cam].reshape(3, 3)
        depth = -local[:, 2]
        return bool(np.all(depth > 0) and np.all(np.abs(local[:, :2]) <= self._half_view * depth[:, None]))

    def sphere_position(self) -> np.ndarray:
        return self.data.xpos[self.proxy_body].copy()

    # -- internals --------------------------------------------------------------------------------------

    def _reset_state(self, rng: np.random.Generator) -> None:
        m, d, s = self.model, self.data, self.settings
        mujoco.mj_resetData(m, d)
        place_object(m, d, self.task_spec, self._nominal_object_pose, rng)
        start = np.asarray(s.start) + rng.uniform(-s.start_noise, s.start_noise, 3)
        d.qpos[self.proxy_qpos] = start
        self._target = start.copy()
        d.ctrl[self.proxy_actuators] = start
        m.actuator_gainprm[self.proxy_actuators] = self._servo_gain
        m.actuator_biasprm[self.proxy_actuators] = self._servo_bias
        m.body_gravcomp[:] = self._gravcomp
        m.dof_damping[self.proxy_dof] = 0.0
        m.geom_contype[self.proxy_geom], m.geom_conaffinity[self.proxy_geom] = (
            self._contype,
            self._conaffinity,
        )
        d.eq_active[:] = 0
        self.phase, self.grasp_index, self.t = EXPLORATION, -1, 0
        self.attach_distance = float("nan")
        self.grip_open = 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=SETTLE_SUBSTEPS)

    def _moving_body_poses(self) -> np.ndarray:
        d = self.data
        return np.concatenate([d.xpos[self.moving_bodies].ravel(), d.xquat[self.moving_bodies].ravel()])

    def _render_reward_image(self) -> np.ndarray:
        self._rendered_poses = self._moving_body_poses()
        return self.reward_image()

    def _explore(self, n_substeps: int) -> bool:
        """Advance ``n_substeps`` physics steps; attach at the first substep the sphere is inside a region.

        Far from every region (more than ``ENTRY_CHECK_MARGIN`` beyond r_int, farther than the sphere can
        travel in one control step) the substeps run in one call; near one, one at a time, so the switch
        happens at the substep of entry. The rest of that control step runs attached, with no force."""
        m, d, r_int = self.model, self.data, self.settings.interact_radius
        if self._nearest_grasp()[1] > r_int + ENTRY_CHECK_MARGIN:
            mujoco.mj_step(m, d, nstep=n_substeps)
            index, dist = self._nearest_grasp()
            if dist > r_int:
                return False
            self._attach(index, dist)  # it moved faster than the margin assumes: attach at the step's end
            return True
        for done in range(1, n_substeps + 1):
            mujoco.mj_step(m, d)
            index, dist = self._nearest_grasp()
            if dist <= r_int:
                self._attach(index, dist)
                if done < n_substeps:
                    mujoco.mj_step(m, d, nstep=n_substeps - done)
                return True
        return False

    def _nearest_grasp(self) -> tuple[int, float]:
        dist = np.linalg.norm(self.grasp_positions() - self.data.xpos[self.proxy_body], axis=1)
        index = int(np.argmin(dist))
        return index, float(dist[index])

    def _attach(self, index: int, distance: float) -> None:
        m, d = self.model, self.data
        self.attach_distance = distance  # sphere centre to grasp point when the region was entered
        grasp = self.grasps[index]
        eq = self.attach_eq[grasp.body]
        if self.attachable[grasp.body]:
            # Weld (runtime layout): the point eq_data[3:6] of the sphere (its centre) meets the point
            # eq_data[0:3] of the object (the grasp), and the object keeps its orientation relative to the
            # world-aligned sphere (eq_data[6:10]).
            body = m.body(grasp.body).id
            m.eq_data[eq, 0:3] = grasp.pos_local
            m.eq_data[eq, 3:6] = 0.0
            m.eq_data[eq, 6:10] = d.xquat[body]
            m.eq_data[eq, 10] = 1.0
            m.body_gravcomp[body] = self.settings.carry_gravcomp
            m.dof_damping[self.proxy_dof] = self.settings.carry_damping
        else:
            # Connect: the sphere's centre (body1 frame origin) meets the grasp point (body2 frame).
            m.eq_data[eq, 0:3] = 0.0
            m.eq_data[eq, 3:6] = grasp.pos_local
        d.eq_active[eq] = 1
        # The servos would pull the sphere back to its target and its contacts would fight the constraint.
        m.actuator_gainprm[self.proxy_actuators] = 0.0
        m.actuator_biasprm[self.proxy_actuators] = 0.0
        m.geom_contype[self.proxy_geom] = m.geom_conaffinity[self.proxy_geom] = 0
        self.phase, self.grasp_index = INTERACTION, index

    def _release(self) -> None:
        """Let go of the held object for good: it keeps its momentum and nothing carries or damps it; the
        sphere's servos hold it where it let go, its contacts stay off (it sits inside the grasped part)."""
        m, d = self.model, self.data
        body = m.body(self.grasps[self.grasp_index].body).id
        d.eq_active[self.attach_eq[self.grasps[self.grasp_index].body]] = 0
        m.body_gravcomp[body] = self._gravcomp[body]
        m.dof_damping[self.proxy_dof] = 0.0
        d.xfrc_applied[self.proxy_body] = 0.0
        self._target = d.xpos[self.proxy_body].copy()
        d.ctrl[self.proxy_actuators] = self._target
        m.actuator_gainprm[self.proxy_actuators] = self._servo_gain
        m.actuator_biasprm[self.proxy_actuators] = self._servo_bias
        self.phase = RELEASED

    def _solved_object_state(self) -> np.ndarray:
        return solved_task_space(self.model, self.data, self.task_spec, self.objects)

    def _observation(self) -> np.ndarray:
        d = self.data
        parts = [
            d.qpos[self.proxy_qpos],
            d.qvel[self.proxy_dof],
            [float(self.phase)],
            d.xpos[self.object_body],
            d.xquat[self.object_body],
        ]
        o = self.objects
        for adr, width in zip(o.qpos_adr, o.qpos_width, strict=True):
            parts.append(d.qpos[adr : adr + width])
        for adr, width in zip(o.dof_adr, o.dof_width, strict=True):
            parts.append(d.qvel[adr : adr + width])
        if self.settings.release_steps:
            parts.append([self.grip_open])
        return np.concatenate(parts).astype(np.float32)
