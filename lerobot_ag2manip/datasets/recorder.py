"""Record scripted episodes of a task as a LeRobotDataset v3, with per-frame agent masks: the FR3 expert
(``embodiment="fr3"``) or the floating human hand (``embodiment="hand"``, the stand-in for human videos).

Layout of one recording (``output_dir``)::

    meta/ data/ videos/             the LeRobotDataset (observation.images.<camera>, .state, action, and
                                    .environment_state: the objects' joints and poses, for measuring
                                    progress against the ground truth; ``environment_state=False`` leaves
                                    it out, for a dataset that trains plain ACT for the real arm, which
                                    would otherwise take it as an input)
    agent_masks/episode_000000.npz  per camera: bit-packed (T, H, W) masks of every agent pixel
    agent_hidden/episode_000000.npz per camera: (T, H, W, 3) the same frames rendered without the agent
                                    (``agent_hidden=True`` only: inpainting ground truth)
    goal_images/<camera>_agent.png, <camera>_agent_hidden.png
    summary.json                    success count and one record per episode

Everything is written to a sibling temporary directory and moved into place once finalized, so an
interrupted run never leaves a half-written dataset at ``output_dir``. ``resume=True`` extends an existing
recording to ``episodes`` in total; episode ``i`` always uses seed ``seed + i``, so a resumed recording equals
an uninterrupted one.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from lerobot.utils.constants import OBS_ENV_STATE
from PIL import Image
from tqdm import tqdm

from lerobot_ag2manip.fileio import (
    finalize,
    partial_dir,
    previous_run,
    quiet_dataset_writes,
    save_episode,
    swap_into_place,
)
from lerobot_ag2manip.sim.env import ACTION_NAMES, STATE_NAMES, Ag2ManipEnv, parse_cameras
from lerobot_ag2manip.sim.scripted import scripted_agent
from lerobot_ag2manip.sim.scripted.plan import (
    FAILING_MODES,
    applicable_modes,
    parse_suboptimal,
    run_expert_episode,
)

MASKS_DIR = "agent_masks"
HIDDEN_DIR = "agent_hidden"
GOALS_DIR = "goal_images"
SUMMARY = "summary.json"


@dataclass
class EpisodeRecord:
    episode: int
    seed: int
    success: bool
    frames: int
    suboptimal: list[str]


def dataset_features(
    cameras: Sequence[str],
    height: int,
    width: int,
    state_names: Sequence[str] = STATE_NAMES,
    action_names: Sequence[str] = ACTION_NAMES,
    environment_state_names: Sequence[str] = (),
) -> dict:
    """LeRobot features of a recording; ``observation.environment_state`` only where names are given."""
    features = {
        "observation.state": {"dtype": "float32", "shape": (len(state_names),), "names": list(state_names)},
        "action": {"dtype": "float32", "shape": (len(action_names),), "names": list(action_names)},
    }
    if environment_state_names:
        features[OBS_ENV_STATE] = {
            "dtype": "float32",
            "shape": (len(environment_state_names),),
            "names": list(environment_state_names),
        }
    for cam in cameras:
        features[f"observation.images.{cam}"] = {
            "dtype": "video",
            "shape": (height, width, 3),
            "names": ["height", "width", "channels"],
        }
    return features


def _episode_file(root: str | Path, folder: str, episode: int) -> Path:
    return Path(root) / folder / f"episode_{episode:06d}.npz"


def save_agent_masks(path: Path, masks: dict[str, np.ndarray]) -> None:
    """masks: camera -> (T, H, W) bool."""
    packed = {cam: np.packbits(m, axis=-1) for cam, m in masks.items()}
    shapes = {f"{cam}__shape": np.array(m.shape) for cam, m in masks.items()}
    np.savez_compressed(path, **packed, **shapes)


def load_agent_hidden(root: str | Path, episode: int) -> dict[str, np.ndarray]:
    """camera -> (T, H, W, 3) uint8 frames of one episode rendered with the agent hidden."""
    path = _episode_file(root, HIDDEN_DIR, episode)
    if not path.is_file():
        raise FileNotFoundError(
            f"no agent-hidden frames for episode {episode}: expected {path} (agent_hidden=True)"
        )
    with np.load(path) as z:
        return {cam: z[cam] for cam in z.files}


def load_agent_masks(root: str | Path, episode: int) -> dict[str, np.ndarray]:
    """camera -> (T, H, W) bool agent masks of one recorded episode."""
    path = _episode_file(root, MASKS_DIR, episode)
    if not path.is_file():
        raise FileNotFoundError(f"no agent masks for episode {episode}: expected {path}")
    try:
        with np.load(path) as z:
            cams = [k for k in z.files if not k.endswith("__shape")]
            return {
                c: np.unpackbits(z[c], axis=-1, count=int(z[f"{c}__shape"][-1])).astype(bool) for c in cams
            }
    except Exception as err:  # a truncated zip, a missing shape entry, a pickle: one unreadable file
        raise ValueError(
            f"agent masks of episode {episode}: {path} is not readable (expected per camera a bit-packed "
            f"array and its '<camera>__shape', as save_agent_masks writes them: {err})"
        ) from err


def render_goal_images(env: Ag2ManipEnv, output_dir: Path, seed: int) -> list[Path]:
    """Roll the scripted agent out until success and save every camera's view of that solved state, with
    the agent visible and hidden. Raises if the agent does not solve the task for this seed."""
    if not run_expert_episode(env, scripted_agent(env), seed)["success"]:
        raise RuntimeError(
            f"the {env.task} {env.embodiment.name} script did not reach the solved state with seed {seed}"
        )
    return save_goal_images(env, output_dir)


def save_goal_images(env: Ag2ManipEnv, output_dir: Path) -> list[Path]:
    """Every camera's view of the env's current (solved) state, ``<camera>_agent.png`` with the agent
    visible and ``<camera>_agent_hidden.png`` without it."""
    output_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for cam in env.task_spec.cameras:
        for hide, suffix in ((False, "agent"), (True, "agent_hidden")):
            path = output_dir / f"{cam}_{suffix}.png"
            Image.fromarray(env.renderer.rgb(env.data, cam, hide_agent=hide)).save(path)
            written.append(path)
    return written


def _is_suboptimal(episode_seed: int, fraction: float) -> bool:
    return bool(np.random.default_rng(episode_seed).uniform() < fraction)


def record(
    task: str,
    episodes: int,
    output_dir: str | Path,
    cameras: str | Sequence[str] = ("front", "left", "right"),
    image_height: int = 128,
    image_width: int = 128,
    fps: int = 20,
    suboptimal: str | Sequence[str] | None = None,
    suboptimal_fraction: float = 1.0,
    seed: int = 0,
    repo_id: str | None = None,
    masks: bool = True,
    agent_hidden: bool = False,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    embodiment: str = "fr3",
    environment_state: bool = True,
    suboptimal_choice: str = "all",
) -> dict:
    """Record ``episodes`` scripted episodes of ``task`` into ``output_dir``; returns the summary dict.

    A degraded episode (chosen by seed, ``suboptimal_fraction`` of them) gets every mode of ``suboptimal``
    (``suboptimal_choice="all"``) or one of them drawn by its seed among those that apply to the task
    (``"one"``)."""
    quiet_dataset_writes()

    if episodes < 1:
        raise ValueError(f"episodes={episodes}: expected at least 1")
    if fps <= 0 or image_height <= 0 or image_width <= 0:
        raise ValueError(
            f"fps={fps}, image_height={image_height}, image_width={image_width}: expected positive integers"
        )
    if not 0.0 <= suboptimal_fraction <= 1.0:
        raise ValueError(f"suboptimal_fraction={suboptimal_fraction}: expected a value in [0, 1]")
    modes = parse_suboptimal(suboptimal)
    if suboptimal_choice not in ("all", "one"):
        raise ValueError(f"suboptimal_choice={suboptimal_choice!r}: expected 'all' or 'one'")
    cams = parse_cameras(cameras)
    output_dir = Path(output_dir)
    repo_id = repo_id or f"local/ag2manip_{task}" + ("" if embodiment == "fr3" else f"_{embodiment}")
    env = Ag2ManipEnv(
        task,
        cameras=cams,
        image_height=image_height,
        image_width=image_width,
        control_hz=fps,
        embodiment=embodiment,
    )
    try:
        identity = {
            "task": task,
            "embodiment": embodiment,
            "cameras": list(cams),
            "image_height": image_height,
            "image_width": image_width,
            "fps": fps,
        }
        previous = previous_run(
            output_dir,
            resume=resume,
            overwrite=overwrite,
            what="recording",
            summary=SUMMARY,
            identity=identity,
            defaults={"embodiment": "fr3"},  # recordings from before the hand existed
        )
        work = partial_dir(output_dir)
        records = [EpisodeRecord(**r) for r in previous.get("episode_records", [])]
        if len(records) >= episodes:
            raise ValueError(
                f"--resume: {output_dir} already has {len(records)} episodes (asked for {episodes})"
            )
        dataset = open_recording(
            work,
            repo_id,
            fps,
            dataset_features(
                cams,
                image_height,
                image_width,
                env.state_names,
                env.action_names,
                env.environment_state_names if environment_state else (),
            ),
            env.embodiment.robot_type,
            output_dir if previous else None,
        )
        expert = scripted_agent(env, suboptimal=modes)
        applicable = applicable_modes(env.task_spec, modes)
        if modes and not applicable:
            raise ValueError(f"suboptimal={','.join(modes)}: none of these modes applies to {task}")
        start = time.perf_counter()
        todo = range(len(records), episodes)
        for ep in tqdm(todo, desc=f"record {task}", disable=not progress, unit="episode"):
            ep_seed = seed + ep
            ep_modes = modes if modes and _is_suboptimal(ep_seed, suboptimal_fraction) else ()
            if ep_modes and suboptimal_choice == "one":
                ep_modes = (applicable[int(np.random.default_rng([ep_seed, 1]).integers(len(applicable)))],)
            expert.suboptimal = ep_modes
            records.append(record_episode(env, expert, dataset, ep, ep_seed, work, masks, agent_hidden))
        finalize_recording(dataset, work)
        if not (work / GOALS_DIR).is_dir():
            render_goal_images(env, work / GOALS_DIR, seed)
        summary = {
            "task": task,
            "embodiment": embodiment,
            "description": env.task_description,
            "repo_id": repo_id,
            "root": str(output_dir.resolve()),
            "cameras": list(cams),
            "image_height": image_height,
            "image_width": image_width,
            "fps": fps,
            "episodes": episodes,
            "successes": sum(r.success for r in records),
            "success_rate": sum(r.success for r in records) / episodes,
            "frames": sum(r.frames for r in records),
            "suboptimal": list(modes),
            "suboptimal_fraction": suboptimal_fraction,
            "suboptimal_choice": suboptimal_choice,
            "seed": seed,
            "wall_s": previous.get("wall_s", 0.0) + time.perf_counter() - start,
            "episode_records": [asdict(r) for r in records],
        }
        (work / SUMMARY).write_text(json.dumps(summary, indent=2))
        swap_into_place(work, output_dir)
        return summary
    finally:
        env.close()


def open_recording(
    work: Path, repo_id: str, fps: int, features: dict, robot_type: str, resume_from: Path | None = None
):
    """A LeRobotDataset to add episodes to, built at ``work``: a copy of the finished recording
    ``resume_from``, or a new one. A ``work`` left by an interrupted run is discarded first (nothing in it
    was ever moved into place)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if work.exists():
        shutil.rmtree(work)
    if resume_from is not None:
        shutil.copytree(resume_from, work)
        return LeRobotDataset.resume(repo_id, root=work)
    work.parent.mkdir(parents=True, exist_ok=True)
    return LeRobotDataset.create(repo_id, fps=fps, features=features, root=work, robot_type=robot_type)


def finalize_recording(dataset, work: Path) -> None:
    """``dataset.finalize()`` and the removal of LeRobot's frame staging folder once it is empty."""
    finalize(dataset)
    images = work / "images"
    if images.is_dir() and not any(p.is_file() for p in images.rglob("*")):
        shutil.rmtree(images)


def record_episode(
    env: Ag2ManipEnv,
    expert,
    dataset,
    episode: int,
    seed: int,
    root: Path,
    masks_on: bool = True,
    hidden_on: bool = False,
    after_success: bool = False,
) -> EpisodeRecord:
    """Play one episode of a scripted agent (``reset(seed)`` / ``act()``) from ``env.reset(seed)`` into
    ``dataset`` (saved), with its agent masks (and agent-hidden frames) under ``root``.

    The episode ends at the first step where the task's predicate holds, or with ``after_success`` once an
    agent with a ``done`` (a plan) has played all of its actions, for as long as the predicate holds: what
    it does past the success's margin is recorded too (the task's length still bounds it)."""
    obs, _ = env.reset(seed=seed)
    expert.reset(seed)
    masks: dict[str, list[np.ndarray]] = {cam: [] for cam in env.cameras}
    hidden: dict[str, list[np.ndarray]] = {cam: [] for cam in env.cameras}
    success, frames = False, 0
    gives_up = any(m in FAILING_MODES for m in expert.suboptimal)  # the operator stops once the plan ends
    for _ in range(env.task_spec.episode_steps):
        action = expert.act()
        frame = {"observation.state": obs["agent_pos"], "action": action, "task": env.task_description}
        if OBS_ENV_STATE in dataset.features:
            frame[OBS_ENV_STATE] = obs["environment_state"]
        for cam, img in obs["pixels"].items():
            frame[f"observation.images.{cam}"] = img
        dataset.add_frame(frame)
        if masks_on:
            for cam, mask in env.agent_masks().items():
                masks[cam].append(mask)
        if hidden_on:
            for cam, img in env.images(hide_agent=True).items():
                hidden[cam].append(img)
        frames += 1
        obs, _, terminated, _, info = env.step(action)
        success = success or terminated
        if success and not (after_success and terminated and not expert.done):
            break
        if gives_up and expert.done:
            break
    save_episode(dataset)
    if masks_on:
        (root / MASKS_DIR).mkdir(exist_ok=True)
        save_agent_masks(_episode_file(root, MASKS_DIR, episode), {c: np.stack(m) for c, m in masks.items()})
    if hidden_on:
        (root / HIDDEN_DIR).mkdir(exist_ok=True)
        np.savez_compressed(
            _episode_file(root, HIDDEN_DIR, episode), **{c: np.stack(f) for c, f in hidden.items()}
        )
    return EpisodeRecord(episode, seed, success, frames, list(expert.suboptimal))
