"""The tasks as gymnasium environments (``Ag2Manip/<Task>-v0``: the Franka FR3).

FR3 action: absolute joint position targets, 7 arm joints (rad) + gripper opening width (m, 0..0.08).
Observation: ``pixels`` (camera name -> uint8 HWC image), ``agent_pos`` (7 joint positions + gripper width),
``environment_state`` (the objects' joints and free-body poses, see ``sim/objects.py``: recorded for
measuring progress; a policy that reads it is privileged and cannot run on the real arm).
``embodiment="hand"`` puts the floating human hand of ``sim/hand.py`` in the same scene instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from lerobot_ag2manip.sim.diagnosis import EpisodeTracer
from lerobot_ag2manip.sim.embodiment import EMBODIMENTS, Embodiment, FR3Embodiment
from lerobot_ag2manip.sim.hand import HandEmbodiment
from lerobot_ag2manip.sim.objects import ObjectState
from lerobot_ag2manip.sim.render import CameraRenderer, RenderSettings
from lerobot_ag2manip.sim.scene import AGENT_GROUP, load_scene_spec
from lerobot_ag2manip.sim.tasks import (
    TaskSpec,
    apply_solved_state,
    get_task,
    make_success,
    object_root_pose,
    place_object,
)

ACTION_NAMES = FR3Embodiment.action_names
STATE_NAMES = FR3Embodiment.state_names
SETTLE_SUBSTEPS = 50  # free objects spawn 1 mm above the table; let them come to rest before step 0


def parse_cameras(cameras: str | Sequence[str]) -> tuple[str, ...]:
    names = [c.strip() for c in cameras.split(",")] if isinstance(cameras, str) else list(cameras)
    names = [c for c in names if c]
    if not names:
        raise ValueError(f"cameras={cameras!r}: expected at least one camera name")
    return tuple(names)


class Ag2ManipEnv(gym.Env):
    """One task of the simulated world.

    Args:
        task: task name (see ``lerobot_ag2manip.sim.tasks.task_names()``).
        cameras: cameras rendered into ``pixels`` (comma-separated string or sequence).
        image_height, image_width: observation image size.
        control_hz: control rate; physics runs at the scene's timestep in between.
        action_bounds: ``"error"`` raises on an action outside the joint/gripper limits, ``"clip"`` clips it.
            NaN or infinite actions always raise.
        shadows, multisamples: rendering quality (off by default: software rendering is 30-50x faster).
        render_mode: only ``"rgb_array"``: ``render()`` returns the observation cameras side by side.
        obs_type: ``"pixels_agent_pos"`` (images and joint state) or ``"agent_pos"`` (no rendering at all).
        embodiment: ``"fr3"`` (the robot) or ``"hand"`` (the floating human hand; see ``sim/hand.py``).
        diagnosis_dir: write every seeded episode's trace, failure cause and key frames there when it ends
            (at the next reset or at ``close``; see ``sim/diagnosis.py``). None: no tracing.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str,
        cameras: str | Sequence[str] = ("front",),
        image_height: int = 128,
        image_width: int = 128,
        control_hz: int = 20,
        action_bounds: str = "error",
        shadows: bool = False,
        multisamples: int = 0,
        render_mode: str | None = "rgb_array",
        obs_type: str = "pixels_agent_pos",
        embodiment: str = "fr3",
        diagnosis_dir: str | Path | None = None,
    ):
        self.task_spec = get_task(task)
        self.cameras = parse_cameras(cameras)
        for cam in self.cameras:
            self.task_spec.check_camera(cam)
        if action_bounds not in ("error", "clip"):
            raise ValueError(f"action_bounds={action_bounds!r}: expected 'error' or 'clip'")
        if obs_type not in ("pixels_agent_pos", "agent_pos"):
            raise ValueError(f"obs_type={obs_type!r}: expected 'pixels_agent_pos' or 'agent_pos'")
        self.obs_type = obs_type
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: expected 'rgb_array' or None")
        self.render_mode = render_mode
        self.action_bounds = action_bounds
        self.task = self.task_spec.name
        self.task_description = self.task_spec.description

        self.embodiment = make_embodiment(embodiment, self.task_spec)
        scene = load_scene_spec(self.task_spec.scene)
        object_joints = [j.name for j in scene.joints]  # before the agent is added to the spec
        self.model = self.embodiment.compile(scene)
        self.data = mujoco.MjData(self.model)
        self.embodiment.bind(self.model)
        self.objects = ObjectState.of_named_joints(self.model, object_joints)
        self.environment_state_names = self.objects.names()
        agent_geoms = self.embodiment.agent_geoms
        stray = np.setdiff1d(np.flatnonzero(self.model.geom_group == AGENT_GROUP), agent_geoms)
        if stray.size:
            raise ValueError(
                f"scene {self.task_spec.scene}: geom group {AGENT_GROUP} is reserved for the agent"
            )
        control_dt = 1.0 / control_hz
        self.n_substeps = max(1, round(control_dt / self.model.opt.timestep))
        self.control_dt = self.n_substeps * self.model.opt.timestep
        self.metadata = {**self.metadata, "render_fps": control_hz}
        self._nominal_object_pose = object_root_pose(self.model, self.task_spec)
        self.success = make_success(self.model, self.task_spec.success)
        self.renderer = CameraRenderer(
            self.model,
            self.cameras,
            RenderSettings(image_height, image_width, shadows, multisamples),
            agent_geoms,
        )

        self.action_names = self.embodiment.action_names
        self.state_names = self.embodiment.state_names
        low, high = self.embodiment.action_low, self.embodiment.action_high
        self.action_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)
        image_space = gym.spaces.Box(0, 255, (image_height, image_width, 3), dtype=np.uint8)
        spaces = {
            "agent_pos": gym.spaces.Box(-np.inf, np.inf, (len(self.state_names),), dtype=np.float32),
            "environment_state": gym.spaces.Box(
                -np.inf, np.inf, (len(self.environment_state_names),), dtype=np.float32
            ),
        }
        if obs_type == "pixels_agent_pos":
            spaces["pixels"] = gym.spaces.Dict({cam: image_space for cam in self.cameras})
        self.observation_space = gym.spaces.Dict(spaces)
        self._is_success = False
        self.diagnosis_dir = None if diagnosis_dir is None else Path(diagnosis_dir)
        self.tracer = None
        if diagnosis_dir is not None:
            self.tracer = EpisodeTracer(self.model, self.task_spec, self.objects, agent_geoms)

    # -- gymnasium API -----------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        place_object(m, d, self.task_spec, self._nominal_object_pose, self.np_random)
        self.embodiment.reset(m, d, self.np_random)
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=SETTLE_SUBSTEPS)
        self.success.reset(m, d)
        if self.tracer is not None:
            self._write_diagnosis()
            self.tracer.reset(m, d, seed)
        self._is_success = False
        return self._observation(), {"is_success": False}

    def step(self, action):
        action = self._checked_action(action)
        self.embodiment.step(self.model, self.data, action, self.n_substeps)
        self._is_success = self.success(self.model, self.data, self.control_dt)
        reward = float(self._is_success)
        observation = self._observation()
        if self.tracer is not None:
            self.tracer.step(self.model, self.data, float(action[-1]), float(observation["agent_pos"][-1]))
            if "pixels" in observation:
                self.tracer.keep_frame(observation["pixels"][self.cameras[0]], self.task_spec.episode_steps)
        return observation, reward, self._is_success, False, {"is_success": self._is_success}

    def render(self) -> np.ndarray:
        return np.concatenate([self.renderer.rgb(self.data, cam) for cam in self.cameras], axis=1)

    def close(self) -> None:
        if getattr(self, "tracer", None) is not None:
            self._write_diagnosis()
        if getattr(self, "renderer", None) is not None:
            self.renderer.close()
            self.renderer = None

    # -- what recording, goal images and experts need ------------------------------------------------------

    @property
    def is_success(self) -> bool:
        return self._is_success

    def agent_pos(self) -> np.ndarray:
        return self.embodiment.state(self.data)

    def environment_state(self) -> np.ndarray:
        return self.objects.environment_state(self.data)

    def images(self, hide_agent: bool = False) -> dict[str, np.ndarray]:
        return {cam: self.renderer.rgb(self.data, cam, hide_agent=hide_agent) for cam in self.cameras}

    def agent_masks(self) -> dict[str, np.ndarray]:
        return {cam: self.renderer.agent_mask(self.data, cam) for cam in self.cameras}

    def depths(self) -> dict[str, np.ndarray]:
        return {cam: self.renderer.depth(self.data, cam) for cam in self.cameras}

    def set_solved_state(self) -> None:
        """Put the objects in the task's solved state (the robot stays where it is)."""
        apply_solved_state(self.model, self.data, self.task_spec)

    # -- internals --------------------------------------------------------------------------------------

    def _write_diagnosis(self) -> None:
        """The episode that just ended, once (a seeded episode with at least one step)."""
        tracer = self.tracer
        if tracer.seed is not None and tracer.steps:
            tracer.write(self.diagnosis_dir, self._is_success)
        tracer.seed = None

    def _observation(self) -> dict:
        obs = {"agent_pos": self.agent_pos(), "environment_state": self.environment_state()}
        if self.obs_type == "pixels_agent_pos":
            obs["pixels"] = self.images()
        return obs

    def _checked_action(self, action) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        names = self.action_names
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}: expected {self.action_space.shape} {names}")
        bad = np.flatnonzero(~np.isfinite(action))
        if bad.size:
            raise ValueError(f"action[{names[bad[0]]}]={action[bad[0]]}: expected a finite number")
        low, high = self.action_space.low, self.action_space.high
        outside = np.flatnonzero((action < low - 1e-6) | (action > high + 1e-6))
        if outside.size and self.action_bounds == "error":
            i = outside[0]
            raise ValueError(
                f"action[{names[i]}]={action[i]:.4f} is outside its limits [{low[i]:.4f}, {high[i]:.4f}]"
            )
        return np.clip(action, low, high)


def make_embodiment(name: str, task: TaskSpec) -> Embodiment:
    """The embodiment called ``name`` (one of ``EMBODIMENTS``) for ``task``'s scene."""
    if name == "fr3":
        return FR3Embodiment(task)
    if name == "hand":
        return HandEmbodiment(task)
    raise ValueError(f"unknown embodiment {name!r}: expected one of {EMBODIMENTS}")
