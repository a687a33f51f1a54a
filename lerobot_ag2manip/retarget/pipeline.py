"""``ag2manip-retarget``: proxy trajectories -> checked FR3 episodes -> a LeRobotDataset.

For every attempt: a proxy trajectory (a rollout of the trained proxy policy from a fresh reset seed, or the
one file given), a plan (``planner.Retargeter``), the execution check in the FR3 env started from the same
seed (the same object state as the proxy's), and, for a success (or every attempt with
``keep_failures``), the episode recorded exactly like ``ag2manip-record`` records the scripted expert.

Layout of ``output_dir``: the LeRobotDataset (``meta/ data/ videos/``), ``agent_masks/``, ``goal_images/``,
``proxy_trajectories/attempt_XXXXXX.npz`` (every attempt's proxy rollout), ``summary.json``,
``retarget.mp4`` (one episode: the proxy and the FR3 side by side) and ``object_path.png``.
Everything is built beside ``output_dir`` and moved into place when finished, and every
``CHECKPOINT_EVERY`` attempts on the way (once there is an episode); ``resume`` continues an interrupted run
from there, attempt by attempt (attempt ``i`` always uses the same seed).
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_ag2manip.datasets.recorder import (
    dataset_features,
    finalize_recording,
    open_recording,
    record_episode,
    save_goal_images,
)
from lerobot_ag2manip.errors import Ag2ManipError
from lerobot_ag2manip.fileio import (
    file_sha256,
    partial_dir,
    previous_run,
    quiet_dataset_writes,
    swap_into_place,
)
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory
from lerobot_ag2manip.retarget.execute import (
    FAILURE_REASONS,
    ExecutionCheck,
    JointTrajectoryPlayer,
    plan_and_check,
)
from lerobot_ag2manip.retarget.planner import HoldRecord, Retargeter, RetargetPlan, RetargetSettings
from lerobot_ag2manip.sim.env import Ag2ManipEnv, parse_cameras

log = logging.getLogger(__name__)
SUMMARY = "summary.json"
TRAJECTORIES_DIR = "proxy_trajectories"
# Rollout seeds no proxy training or evaluation episode uses (those start at 0 and 100,000).
ROLLOUT_SEED_OFFSET = 200_000
CHECKPOINT_EVERY = 10  # attempts between finished datasets moved into place


class NoSuccessfulEpisodeError(Ag2ManipError):
    """Every attempt failed (in the proxy or on the FR3): there is no dataset to write."""


@dataclass
class RetargetConfig:
    """Flags of ``ag2manip-retarget``.

    Attributes:
        input: a proxy run directory (``ag2manip-train-proxy``'s ``output_dir``) or one trajectory file.
        output_dir: the dataset root; must not exist unless ``resume`` or ``overwrite``.
        episodes: proxy rollouts from fresh reset seeds (a run directory only); every successful one is
            retargeted. Default: 20 for a run directory; a trajectory file is one attempt.
        task: the expected task; a trajectory of another task is refused (default: the input's).
        seed: rollout ``i`` starts from seed ``200000 + 1000 * seed + i``.
        cameras: comma-separated cameras recorded as ``observation.images.<camera>``.
        image_height, image_width: image size in pixels.
        fps: control and recording rate of the FR3 env.
        keep_failures: also record the episodes whose execution failed (marked in summary.json).
        masks: also store the per-frame agent masks.
        environment_state: also store the objects' joints and poses (``observation.environment_state``,
            see ``ag2manip-record``); plain ACT would take it as an input the real arm cannot give.
        repo_id: dataset repo id stored in its metadata (default ``local/ag2manip_<Task>_retargeted``).
        resume: continue an interrupted run in ``output_dir``.
        overwrite: replace an existing ``output_dir`` (swapped in only once the new one is done).
        video: write ``retarget.mp4`` and ``object_path.png`` for the first successful episode.
        video_size: side of the video frames (px).
        retarget: how trajectories become FR3 motion (``--retarget.pregrasp_distance``, ...).
    """

    input: Path = Path("outputs/proxy")
    output_dir: Path = Path("outputs/retarget")
    episodes: int | None = None
    task: str | None = None
    seed: int = 0
    cameras: str = "front,left,right"
    image_height: int = 128
    image_width: int = 128
    fps: int = 20
    keep_failures: bool = False
    masks: bool = True
    environment_state: bool = True
    repo_id: str | None = None
    resume: bool = False
    overwrite: bool = False
    video: bool = True
    video_size: int = 256
    retarget: RetargetSettings = field(default_factory=RetargetSettings)

    def __post_init__(self):
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes={self.episodes}: expected at least 1")
        if self.fps <= 0:
            raise ValueError(f"--fps={self.fps}: expected a positive rate")
        if self.resume and self.overwrite:
            raise ValueError("--resume and --overwrite contradict each other: pass one")


@dataclass
class Attempt:
    """One attempt: its proxy rollout, and what the FR3 made of it."""

    attempt: int
    seed: int
    proxy_success: bool
    retargeted: bool = False  # planned and executed (the proxy succeeded)
    success: bool = False  # the FR3 execution satisfied the task predicate
    reason: str | None = None
    episode: int | None = None  # index in the dataset, when recorded
    frames: int | None = None  # recorded (with ``record_after_success``, past the check's first success)
    plan: dict = field(default_factory=dict)
    execution: dict = field(default_factory=dict)
    wall_s: dict = field(default_factory=dict)


class _Source:
    """Where trajectories come from: a trained proxy run (rollouts) or a single file."""

    def __init__(self, cfg: RetargetConfig):
        path = self.path = Path(cfg.input)
        self.run = None
        if path.is_dir():
            from lerobot_ag2manip.proxy.run import ProxyRun

            self.run = ProxyRun(path)
            self.task = self.run.task
            self.attempts = 20 if cfg.episodes is None else cfg.episodes
            trajectory = path / "proxy_trajectory.npz"
            grasps = ProxyTrajectory.load(trajectory).grasps if trajectory.is_file() else None
            self.env = self.run.make_env(grasps)
        elif path.is_file():
            if cfg.episodes not in (None, 1):
                raise ValueError(
                    f"--episodes={cfg.episodes} needs a proxy run directory to roll out: {path} is one "
                    "trajectory file"
                )
            self.trajectory = ProxyTrajectory.load(path)
            self.task, self.attempts, self.env = self.trajectory.task, 1, None
        else:
            raise FileNotFoundError(f"--input={path} does not exist: expected a proxy run directory or .npz")
        if cfg.task is not None and cfg.task != self.task:
            raise ValueError(f"--input={path} is a {self.task} trajectory: expected --task={cfg.task}")
        self.seed = cfg.seed

    def fingerprint(self) -> str:
        """SHA-256 of what the attempts come from (a run's policy and its observation statistics, or the one
        trajectory file): a copied or moved proxy run resumes its dataset, a retrained one does not."""
        path = self.path
        files = [path / "policy.zip", path / "vecnormalize.pkl"] if self.run is not None else [path]
        return hashlib.sha256("".join(file_sha256(f) for f in files).encode()).hexdigest()

    def trajectory_for(self, attempt: int) -> ProxyTrajectory:
        if self.run is None:
            return self.trajectory
        return self.run.roll_out(self.env, ROLLOUT_SEED_OFFSET + 1000 * self.seed + attempt)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()


def retarget(cfg: RetargetConfig) -> dict:
    """Run every attempt, write the dataset and its summary; returns the summary."""
    quiet_dataset_writes()
    started = time.perf_counter()
    source = _Source(cfg)
    task, cams, out = source.task, parse_cameras(cfg.cameras), Path(cfg.output_dir)
    repo_id = cfg.repo_id or f"local/ag2manip_{task}_retargeted"
    identity = {
        "task": task,
        "input_sha256": source.fingerprint(),
        "seed": cfg.seed,
        "cameras": list(cams),
        "image_height": cfg.image_height,
        "image_width": cfg.image_width,
        "fps": cfg.fps,
        "keep_failures": cfg.keep_failures,
        "environment_state": cfg.environment_state,
        "retarget": asdict(cfg.retarget),
    }
    identity = json.loads(json.dumps(identity))  # as summary.json holds it (tuples become lists)
    with_input = identity | {"input": str(source.path.resolve())}  # the summary also says where it came from
    check_env = Ag2ManipEnv(task, obs_type="agent_pos", control_hz=cfg.fps, action_bounds="clip")
    record_env = Ag2ManipEnv(task, cams, cfg.image_height, cfg.image_width, control_hz=cfg.fps)
    work = partial_dir(out)
    try:
        previous = previous_run(
            out,
            resume=cfg.resume,
            overwrite=cfg.overwrite,
            what="retargeted dataset",
            summary=SUMMARY,
            identity=identity,
            # A settings field added since an older dataset was made has the default that kept its behaviour.
            # (Datasets made before input_sha256 was recorded were keyed by the input's path alone.)
            defaults=json.loads(
                json.dumps({"retarget": asdict(RetargetSettings()), "input_sha256": identity["input_sha256"]})
            ),
        )
        attempts = [Attempt(**a) for a in previous.get("attempts", [])]
        if len(attempts) >= source.attempts:
            raise ValueError(
                f"--resume: {out} already has {len(attempts)} attempts (asked for {source.attempts})"
            )
        dataset = _open(work, out if previous else None, repo_id, cfg, cams, record_env)
        retargeter = Retargeter(check_env, cfg.retarget)
        checker = ExecutionCheck(check_env)
        episodes = sum(a.episode is not None for a in attempts)
        since_checkpoint = 0
        for i in tqdm(range(len(attempts), source.attempts), desc=f"retarget {task}", unit="attempt"):
            retargeter.history = _hold_record(attempts)
            attempt, plan = _attempt(i, source, retargeter, checker, work)
            if plan is not None and (attempt.success or cfg.keep_failures):
                t0 = time.perf_counter()
                player = JointTrajectoryPlayer(plan.actions)
                recorded = record_episode(
                    record_env,
                    player,
                    dataset,
                    episodes,
                    attempt.seed,
                    work,
                    cfg.masks,
                    after_success=cfg.retarget.record_after_success,
                )
                if recorded.success != attempt.success:  # physics is deterministic: a mismatch is a bug
                    raise RuntimeError(
                        f"attempt {i}: the recorded replay {'succeeded' if recorded.success else 'failed'} "
                        "where the execution check did not"
                    )
                attempt.episode, attempt.frames, episodes = episodes, recorded.frames, episodes + 1
                if attempt.success and not (work / "goal_images").is_dir():
                    # The FR3's own solved state: no scripted expert needed, so a task of one's own works.
                    save_goal_images(record_env, work / "goal_images")
                attempt.wall_s["record"] = round(time.perf_counter() - t0, 3)
                if attempt.success and cfg.video and not (work / "retarget.mp4").is_file():
                    from lerobot_ag2manip.retarget.pictures import write_pictures

                    trajectory = ProxyTrajectory.load(work / TRAJECTORIES_DIR / f"attempt_{i:06d}.npz")
                    write_pictures(work, trajectory, plan, cams[0], cfg.video_size, cfg.fps)
            attempts.append(attempt)
            since_checkpoint += 1
            last = len(attempts) == source.attempts
            if episodes and (last or since_checkpoint >= CHECKPOINT_EVERY):
                # A finished dataset in place: a killed run resumes from here, at most a chunk later.
                elapsed = time.perf_counter() - started
                summary = _finish(
                    work,
                    out,
                    dataset,
                    record_env,
                    with_input,
                    repo_id,
                    attempts,
                    previous,
                    elapsed,
                )
                previous, started, since_checkpoint = summary, time.perf_counter(), 0
                if not last:
                    dataset = _open(work, out, repo_id, cfg, cams, record_env)
        if episodes == 0:
            proxy = sum(a.proxy_success for a in attempts)
            reasons = dict(Counter(a.reason for a in attempts if a.retargeted))
            raise NoSuccessfulEpisodeError(
                f"no attempt of {task} became a successful FR3 episode: the proxy succeeded in {proxy} of "
                f"{len(attempts)} rollouts (FR3 failure reasons: {reasons}); nothing was written"
            )
        return summary
    finally:
        if work.exists():
            shutil.rmtree(work)  # nothing half-written stays behind; finished chunks are in place
        source.close()
        check_env.close()
        record_env.close()


def _open(work: Path, previous: Path | None, repo_id: str, cfg: RetargetConfig, cams, record_env):
    """The dataset to add episodes to (``open_recording``), with the folder of the proxy rollouts."""
    names = record_env.environment_state_names if cfg.environment_state else ()
    features = dataset_features(cams, cfg.image_height, cfg.image_width, environment_state_names=names)
    dataset = open_recording(work, repo_id, cfg.fps, features, record_env.embodiment.robot_type, previous)
    (work / TRAJECTORIES_DIR).mkdir(exist_ok=True)
    return dataset


def _finish(work, out, dataset, record_env, identity, repo_id, attempts, previous, elapsed) -> dict:
    """Finalize the dataset in ``work``, write its summary and move it into place at ``out``."""
    finalize_recording(dataset, work)
    summary = _summary(identity, repo_id, out, attempts, previous, elapsed)
    (work / SUMMARY).write_text(json.dumps(summary, indent=2))
    swap_into_place(work, out)
    return summary


def _hold_record(attempts: list[Attempt]) -> HoldRecord:
    """What the attempts so far did with each ``Candidate.hold``; plans written before grasps were turned
    have no ``turn_deg``, before slips were replanned no ``slipped``."""
    record = HoldRecord()
    for a in attempts:
        if a.plan.get("steps"):
            hold = (a.plan["grasp"], a.plan["flipped"], a.plan["mode"], a.plan.get("turn_deg", 0.0))
            record.add(hold, a.plan.get("slipped", []), a.success, a.reason)
    return record


def _attempt(i: int, source: _Source, retargeter: Retargeter, checker: ExecutionCheck, work: Path):
    t0 = time.perf_counter()
    trajectory = source.trajectory_for(i)
    trajectory.save(work / TRAJECTORIES_DIR / f"attempt_{i:06d}.npz")
    attempt = Attempt(i, trajectory.seed, bool(trajectory.success))
    attempt.wall_s["proxy"] = round(time.perf_counter() - t0, 3)
    if not trajectory.success:
        return attempt, None
    retargeter.env.reset(seed=trajectory.seed)
    try:
        plan, report = plan_and_check(retargeter, checker, trajectory, attempt.wall_s)
    except ValueError as err:  # no reachable grasp: an attempt that fails, and says why
        if source.run is None:
            raise
        attempt.retargeted, attempt.reason = True, "unreachable"
        attempt.plan = {"error": str(err)}
        return attempt, None
    attempt.retargeted, attempt.success, attempt.reason = True, report.success, report.reason
    attempt.plan = plan.summary()
    attempt.plan["unreachable"] = plan.unreachable[:20]
    attempt.plan["unreachable_steps"] = len(plan.unreachable)
    attempt.plan["candidates"] = attempt.plan["candidates"][:8]
    attempt.execution = {k: v for k, v in asdict(report).items() if k not in ("object_path", "tcp_path")}
    return attempt, plan


def _summary(identity: dict, repo_id: str, out: Path, attempts: list[Attempt], previous: dict, wall: float):
    n = len(attempts)
    proxy = sum(a.proxy_success for a in attempts)
    fr3 = sum(a.success for a in attempts)
    planned = [a for a in attempts if a.plan.get("steps")]
    reasons = Counter(a.reason for a in attempts if a.retargeted and not a.success)
    stage_s = Counter()
    for a in attempts:
        stage_s.update(a.wall_s)
    errors = [a.plan["ik_position_error_median_m"] for a in planned]
    return {
        **identity,
        "repo_id": repo_id,
        "root": str(out.resolve()),
        "attempts_total": n,
        "proxy_successes": proxy,
        "proxy_success_rate": proxy / n,
        "retargeted_successes": fr3,
        "retargeted_success_rate": fr3 / n,
        "retargeted_success_given_proxy": fr3 / proxy if proxy else None,
        "loss_points": round(100 * (proxy - fr3) / n, 2),
        "failure_reasons": {r: reasons.get(r, 0) for r in FAILURE_REASONS},
        # planned again to set the body down where the proxy left it (RetargetSettings.place_corrections)
        "place_corrected": sum(any(a.plan.get("place_offset_m", ())) for a in planned),
        # planned again without a hold that slipped (RetargetSettings.slip_replans)
        "slip_replanned": sum(bool(a.plan.get("slipped")) for a in planned),
        "episodes": sum(a.episode is not None for a in attempts),
        "ik": {
            "position_error_median_m": float(np.median(errors)) if errors else None,
            "position_error_p95_max_m": max(
                (a.plan["ik_position_error_p95_m"] for a in planned), default=None
            ),
            "rotation_error_max_rad": max(
                (a.plan["ik_rotation_error_max_rad"] for a in planned), default=None
            ),
            "unreachable_steps": sum(a.plan.get("unreachable_steps", 0) for a in planned),
        },
        "grasps_chosen": [
            {
                "attempt": a.attempt,
                "grasp": a.plan["grasp"],
                "mode": a.plan["mode"],
                "turn_deg": a.plan.get("turn_deg", 0.0),
                "proxy_grasp": a.plan["proxy_grasp"],
            }
            for a in planned
        ],
        "wall_s": {
            "total": round(previous.get("wall_s", {}).get("total", 0.0) + wall, 2),
            **{k: round(v, 2) for k, v in stage_s.items()},
        },
        # Like ag2manip-record's summary: what each dataset episode is.
        "episode_records": [
            {
                "episode": a.episode,
                "seed": a.seed,
                "success": a.success,
                "frames": a.execution.get("steps") if a.frames is None else a.frames,
                "suboptimal": [],
            }
            for a in attempts
            if a.episode is not None
        ],
        "attempts": [asdict(a) for a in attempts],
    }


def plan_for(
    trajectory: ProxyTrajectory, settings: RetargetSettings | None = None
) -> tuple[RetargetPlan, dict]:
    """Plan and check one trajectory in a fresh FR3 env (no dataset): (plan, execution report as a dict)."""
    env = Ag2ManipEnv(trajectory.task, obs_type="agent_pos", action_bounds="clip")
    try:
        env.reset(seed=trajectory.seed)
        plan, report = plan_and_check(Retargeter(env, settings), ExecutionCheck(env), trajectory)
        return plan, asdict(report)
    finally:
        env.close()
