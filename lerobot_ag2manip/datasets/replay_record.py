"""Replay a dataset's joint-target episodes on the FR3 while recording its cameras and state: a real
LeRobotDataset from retargeted skills, with no teleoperation (issue 29's replay-and-record).

Every episode is checked against the arm's limits before anything moves (the pre-flight check); each
episode starts with a ``move_to`` its first recorded state, then streams its actions at the dataset's fps on
the arm's clock, recording, each tick, the observation read before the action and the action actually sent (as
``lerobot-record`` does). A fault (a reflex, a lost link, a runaway) ends the run cleanly: the episode it
cut short is dropped, the finished ones are written, and the fault is raised in one line. The output is
built beside its target and moved into place only then.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_ag2manip.datasets.recorder import dataset_features, finalize_recording, open_recording
from lerobot_ag2manip.errors import Ag2ManipError
from lerobot_ag2manip.fileio import (
    partial_dir,
    quiet_dataset_writes,
    save_episode,
    swap_into_place,
    write_file,
)
from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Error
from lerobot_ag2manip.sim.env import ACTION_NAMES, STATE_NAMES
from lerobot_ag2manip.sim.scene import fr3_arm_limits

SUMMARY_FILE = "replay_record.json"
LIMIT_ROUNDING = 1e-4  # rad: float32 targets planned at a joint limit land this far past it (then clamped)


class ReplayFaultError(Ag2ManipError):
    """The arm or its link failed mid-run; the episodes finished before it were kept."""


@dataclass
class SourceEpisodes:
    """The joint-target episodes to replay, read from a LeRobotDataset (no video is decoded)."""

    root: Path
    repo_id: str
    fps: int
    episodes: list[int]
    actions: list[np.ndarray]  # per episode (T, 8): fr3_joint1..7.pos, gripper.pos
    start_states: list[np.ndarray]  # per episode (8,): the first recorded observation.state
    tasks: list[str]


def read_source(
    root: str | Path, episodes: list[int] | None = None, repo_id: str = "local/replay_source"
) -> SourceEpisodes:
    """The actions, first states and tasks of ``episodes`` (default: all) of the dataset at ``root``;
    raises ``ValueError`` naming what is missing when it is not an FR3 joint-target dataset."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise ValueError(f"dataset_root={root}: expected a LeRobotDataset (no meta/info.json there)")
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    for key, names in (("action", ACTION_NAMES), ("observation.state", STATE_NAMES)):
        got = meta.features.get(key, {}).get("names")
        if list(got or []) != list(names):
            raise ValueError(f"dataset_root={root}: feature {key!r} has names {got}, expected {list(names)}")
    total = meta.total_episodes
    chosen = list(range(total)) if episodes is None else list(episodes)
    bad = [e for e in chosen if not 0 <= e < total]
    if bad or not chosen:
        raise ValueError(f"episodes={episodes}: expected indices in 0..{total - 1} of the {total} in {root}")
    dataset = LeRobotDataset(repo_id, root=root, download_videos=False)
    table = dataset.hf_dataset.with_format("numpy").select_columns(["action", "observation.state"])
    actions, starts, tasks = [], [], []
    for episode in chosen:
        record = meta.episodes[episode]
        rows = table[int(record["dataset_from_index"]) : int(record["dataset_to_index"])]
        actions.append(np.asarray(rows["action"], dtype=np.float64))
        starts.append(np.asarray(rows["observation.state"][0], dtype=np.float64))
        tasks.append(record["tasks"][0])
    return SourceEpisodes(root, repo_id, int(meta.fps), chosen, actions, starts, tasks)


def preflight(source: SourceEpisodes, lower: np.ndarray, upper: np.ndarray, max_joint_speed: float) -> None:
    """Refuse (``ValueError``, one line naming the episode, frame and joint) an episode with a non-finite
    action, a start state or joint target outside the FR3's joint limits [lower, upper], or a change between
    frames above ``max_joint_speed``. (Targets inside the limits but within the plugin's
    ``joint_limit_margin`` of them are clamped by the plugin, and counted.)"""
    max_step = max_joint_speed / source.fps
    for episode, actions, start in zip(source.episodes, source.actions, source.start_states, strict=True):
        where = f"{source.root} episode {episode}"
        bad = np.argwhere(~np.isfinite(actions))
        if bad.size:
            frame, joint = bad[0]
            raise ValueError(f"{where} frame {frame}: {ACTION_NAMES[joint]} is {actions[frame, joint]}")
        for name, q, at in (
            (STATE_NAMES, start[None, :7], "its start state"),
            (ACTION_NAMES, actions[:, :7], ""),
        ):
            outside = np.argwhere((q < lower - LIMIT_ROUNDING) | (q > upper + LIMIT_ROUNDING))
            if outside.size:
                frame, joint = outside[0]
                raise ValueError(
                    f"{where} {at or f'frame {frame}'}: {name[joint]}={q[frame, joint]:.4f} rad is outside "
                    f"the FR3's [{lower[joint]:.4f}, {upper[joint]:.4f}] (--episodes can leave it out)"
                )
        steps = np.abs(np.diff(actions[:, :7], axis=0))
        if steps.size and steps.max() > max_step + 1e-9:
            frame, joint = np.unravel_index(int(steps.argmax()), steps.shape)
            raise ValueError(
                f"{where} frame {frame + 1}: {ACTION_NAMES[joint]} moves {steps[frame, joint]:.4f} rad in a "
                f"frame, above robot.max_joint_speed={max_joint_speed} rad/s at {source.fps} fps"
            )


def replay_and_record(
    robot: FrankaFR3,
    source: SourceEpisodes,
    output_dir: str | Path,
    repo_id: str | None = None,
    progress: bool = True,
) -> dict:
    """Play ``source``'s episodes on ``robot`` (connected here) and record them into ``output_dir``; returns
    the summary also written there. Raises ``ReplayFaultError`` after keeping the finished episodes."""
    from tqdm import tqdm

    quiet_dataset_writes()
    output_dir = Path(output_dir)
    if output_dir.exists():
        raise ValueError(f"output_dir={output_dir}: already exists (choose a new directory)")
    preflight(source, *fr3_arm_limits(), robot.config.max_joint_speed)
    cameras = {name: (cfg.height, cfg.width) for name, cfg in robot.config.cameras.items()}
    if any(h is None or w is None for h, w in cameras.values()):
        raise ValueError(f"robot.cameras: give every camera a width and a height (got {cameras})")
    features = dataset_features((), 0, 0)
    for name, (height, width) in cameras.items():
        features.update(dataset_features([name], height, width))
    work = partial_dir(output_dir)
    repo_id = repo_id or f"{source.repo_id}_fr3_replay"
    kept, fault = [], None
    frames = sum(len(a) for a in source.actions)
    robot.connect()  # before anything is written: a wrong address leaves nothing behind
    bar = tqdm(total=frames, desc="replay-record", unit="frame", disable=not progress)
    try:
        dataset = open_recording(work, repo_id, source.fps, features, robot_type="franka_fr3")
        for episode, actions, start, task in zip(
            source.episodes, source.actions, source.start_states, source.tasks, strict=True
        ):
            frame, clamps_before = -1, robot.clamp_count
            try:
                robot.move_to(start[:7])
                measured, commanded = [], []
                previous_sent = None
                clock_start = robot.controller_time_s
                for frame in range(len(actions)):
                    action = actions[frame]
                    obs = robot.get_observation()
                    state = np.array([obs[n] for n in STATE_NAMES], dtype=np.float32)
                    if previous_sent is not None:  # tracking: against the target sent one tick earlier
                        measured.append(float(np.abs(state[:7] - previous_sent[:7]).max()))
                        q_d = robot.commanded_joint_positions()
                        commanded.append(float(np.abs(q_d - previous_sent[:7]).max()))
                    sent = robot.send_action(dict(zip(ACTION_NAMES, action.tolist(), strict=True)))
                    previous_sent = np.array([sent[n] for n in ACTION_NAMES], dtype=np.float32)
                    row = {"observation.state": state, "action": previous_sent, "task": task}
                    row.update({f"observation.images.{name}": obs[name] for name in cameras})
                    dataset.add_frame(row)
                    bar.update()
                    # Paced on the arm's clock: the recorded frames are 1 / fps apart in the arm's time, also
                    # where the arm's loop runs slower than the wall clock (franky-sim on a busy machine).
                    while robot.controller_time_s < clock_start + (frame + 1) / source.fps:
                        time.sleep(0.0005)
            except (FrankaFR3Error, ConnectionError, TimeoutError, KeyboardInterrupt) as err:
                dataset.clear_episode_buffer()  # Ctrl-C too: the finished episodes are kept
                at = f"frame {frame}" if frame >= 0 else "the move to its start state"
                fault = f"episode {episode} {at}: {str(err) or type(err).__name__}"
                break
            save_episode(dataset)
            kept.append(
                {
                    "source_episode": episode,
                    "frames": len(actions),
                    "tracking_error_rad": _stats(measured),
                    "commanded_error_rad": _stats(commanded),
                    "ticks_clamped": robot.clamp_count - clamps_before,
                }
            )
    finally:
        bar.close()
        try:
            robot.disconnect()
        except FrankaFR3Error as err:  # the gripper's last command: a fault like any other
            fault = fault or str(err)
    summary = {
        "source": str(source.root),
        "output_dir": str(output_dir),
        "source_episodes": source.episodes,
        "episodes_kept": len(kept),
        "episodes": kept,
        "fps": source.fps,
        "robot": {"ip": robot.config.ip, "cameras": sorted(cameras)},
        "fault": fault,
    }
    if kept:
        finalize_recording(dataset, work)
        write_file(work / SUMMARY_FILE, lambda tmp: tmp.write_text(json.dumps(summary, indent=2)))
        swap_into_place(work, output_dir)
    else:
        shutil.rmtree(work, ignore_errors=True)
    if fault is not None:
        where = f"kept {len(kept)} finished episodes in {output_dir}" if kept else "nothing was written"
        raise ReplayFaultError(f"replay-record stopped at {fault} ({where})")
    return summary


def _stats(values: list[float]) -> dict:
    if not values:
        return {"median": None, "p95": None, "max": None}
    return {
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "max": float(np.max(values)),
    }
