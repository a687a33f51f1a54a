"""The LeRobot ``EnvConfig`` of the simulated tasks: ``lerobot-eval --env.type=ag2manip --env.task=...``."""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass, field
from pathlib import Path

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_ag2manip.sim import gym_id, register_envs
from lerobot_ag2manip.sim.env import ACTION_NAMES, parse_cameras
from lerobot_ag2manip.sim.render import RenderSettings
from lerobot_ag2manip.sim.tasks import get_task, register_task_file

# lerobot-eval (and lerobot-train's evaluation) runs its env workers in an AsyncVectorEnv with the forkserver
# context, and every worker forked from the bare server imported lerobot, torch, MuJoCo and this package
# again: 10 workers took minutes to start on 2 cores. The server imports them once and the workers inherit
# them (BENCHMARKS.md, "What a process pays before its first step").
multiprocessing.set_forkserver_preload([__name__])


@EnvConfig.register_subclass("ag2manip")
@dataclass
class Ag2ManipEnvConfig(EnvConfig):
    """One simulated Ag2Manip task with the Franka FR3.

    Attributes:
        task: PushDrawer, CloseCabinet, PickBag or MoveBasket (or any task registered from a YAML spec).
        task_file: a task YAML of your own (``register_task_file``); its task replaces ``task``, so that
            ``lerobot-eval --env.type=ag2manip --env.task_file=my_task.yaml`` needs no code.
        fps: control rate in Hz (also the rate datasets are recorded at).
        camera: observation camera(s), comma-separated: any of front, left, right.
        observation_height, observation_width: image size in pixels.
        episode_length: control steps per episode; None keeps the task's own length.
        action_bounds: ``clip`` (default here, since a learned policy's outputs can overshoot the joint
            limits by a hair, as a real controller would clamp them) or ``error``. NaN actions always raise.
        shadows, multisamples: rendering quality; off by default (software rendering).
        render_mode: ``rgb_array``; ``render()`` gives the observation cameras side by side (eval videos).
        diagnosis_dir: where every evaluation episode's trace, failure cause and key frames go, named by
            its reset seed (``sim/diagnosis.py``; each ``lerobot-eval`` worker writes its own). None: off.
    """

    task: str | None = "PushDrawer"
    task_file: str | None = None
    fps: int = 20
    camera: str = "front"
    observation_height: int = 128
    observation_width: int = 128
    episode_length: int | None = None
    action_bounds: str = "clip"
    shadows: bool = False
    multisamples: int = 0
    render_mode: str = "rgb_array"
    diagnosis_dir: str | None = None
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.task_file is not None:
            self.task = register_task_file(self.task_file).name
            register_envs()
        spec = get_task(self.task)
        cameras = parse_cameras(self.camera)
        for cam in cameras:
            spec.check_camera(cam)
        RenderSettings(self.observation_height, self.observation_width)  # validates the size
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"episode_length={self.episode_length}: expected a positive number of steps")
        if self.action_bounds not in ("clip", "error"):
            raise ValueError(f"action_bounds={self.action_bounds!r}: expected 'clip' or 'error'")
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(len(ACTION_NAMES),)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(len(ACTION_NAMES),)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        for cam in cameras:
            key = f"pixels/{cam}"
            self.features[key] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
            )
            self.features_map[key] = f"{OBS_IMAGES}.{cam}"

    def __setstate__(self, state: dict) -> None:
        # lerobot-eval's AsyncVectorEnv workers (forkserver) get this config by pickle, which skips
        # __post_init__: a file task must be registered there too before gym.make looks it up.
        self.__dict__.update(state)
        if self.task_file is not None:
            register_task_file(self.task_file)
            register_envs()

    @property
    def package_name(self) -> str:
        return "lerobot_ag2manip.sim"

    @property
    def gym_id(self) -> str:
        return gym_id(self.task)

    @property
    def gym_kwargs(self) -> dict:
        kwargs = {
            "cameras": self.camera,
            "image_height": self.observation_height,
            "image_width": self.observation_width,
            "control_hz": self.fps,
            "action_bounds": self.action_bounds,
            "shadows": self.shadows,
            "multisamples": self.multisamples,
            "render_mode": self.render_mode,
        }
        if self.episode_length is not None:
            kwargs["max_episode_steps"] = self.episode_length
        if self.diagnosis_dir is not None:
            kwargs["diagnosis_dir"] = str(Path(self.diagnosis_dir).resolve())
        return kwargs
