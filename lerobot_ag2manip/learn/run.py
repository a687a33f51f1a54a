"""One ``ag2manip-learn`` run: its inputs (resolved and checked before any stage starts), its paths, the
plan it prints first and the summary it writes last."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from lerobot_ag2manip.encoder.modeling_encoder import (
    DEFAULT_ENCODER,
    WEIGHTS_NAME,
    AgentAgnosticEncoder,
    encoder_directory,
)
from lerobot_ag2manip.fileio import file_sha256
from lerobot_ag2manip.images import read_goal_image
from lerobot_ag2manip.learn.commands import deploy_command, replay_record_command
from lerobot_ag2manip.learn.config import STAGES, LearnConfig
from lerobot_ag2manip.learn.stages import Stage, StageBook
from lerobot_ag2manip.learn.task_check import check_task_file
from lerobot_ag2manip.sim import register_envs
from lerobot_ag2manip.sim.tasks import TaskSpec, get_task, register_task_file

SUMMARY = "summary.json"
REPORT = "report.html"
# Seconds per unit on 2 cores of the slower machine kind measured, an AMD EPYC (AVX2), for the plan printed
# at the start, so that its "at most" holds on both (BENCHMARKS.md, "The whole loop in one command": PPO
# with its checks at 96-171 steps/s there).
ESTIMATE_S = {
    "proxy_step": 1 / 100,
    "proxy_eval": 15.0,
    "retarget_episode": 6.5,
    "mask_episode": 1.0,
    "train_start": 40.0,
    "train_step": 0.085,
    "eval_start": 20.0,
    "eval_episode": 4.5,
}


class LearnInputError(ValueError):
    """A flag names something that does not exist or cannot be used (checked before any stage runs)."""


class LearnRun:
    """One ``ag2manip-learn`` run: the resolved inputs (checked before any stage starts) and its paths."""

    def __init__(self, cfg: LearnConfig):
        self.cfg = cfg
        self.out = Path(cfg.output_dir)
        try:
            if self.out.is_file() or (
                self.out.is_dir() and any(self.out.iterdir()) and not (self.out / "state").is_dir()
            ):
                raise FileExistsError(
                    f"output_dir={self.out} exists and is not an ag2manip-learn run (no state/): "
                    "choose another"
                )
            self.spec = self._task()
            for camera in cfg.policy_camera_names:
                self.spec.check_camera(camera)
            self.encoder_dir, self.encoder = self._encoder()
            # Read here so that a bad file fails before any work (and is warned about once per size).
            self.user_goal = {}
            if cfg.goal_image is not None:
                size = (cfg.image_size, cfg.image_size, 3)
                self.user_goal[cfg.image_size] = read_goal_image(cfg.goal_image, size, crop=True)
        except (OSError, ValueError) as err:
            raise LearnInputError(str(err)) from None
        self.encoder_sha256 = file_sha256(self.encoder_dir / WEIGHTS_NAME)
        paths = (
            "goal",
            "proxy",
            "proxy_tries",
            "dataset",
            "dataset_agnostic",
            "train",
            "eval",
            "logs",
            "report",
        )
        self.dirs = {name: self.out / name for name in paths}
        self.book = StageBook(self.out)
        self.stages: dict[str, Stage] = {}

    @property
    def task(self) -> str:
        return self.spec.name

    def _task(self) -> TaskSpec:
        if self.cfg.task_file is None:
            return get_task(self.cfg.task)
        path = Path(self.cfg.task_file)
        if not path.is_file():
            raise FileNotFoundError(f"task_file={path} does not exist: expected a task YAML")
        # Checked before any work; a rerun of a started run (state/ exists) has its stages to compare.
        fresh = not any((self.out / "state").glob("*.json"))
        checks = check_task_file(path, proxy_settings=self.cfg.proxy.agent) if fresh else []
        failure = next((check for check in checks if not check.ok), None)
        if failure is not None:
            raise ValueError(
                f"task_file={path} fails the check '{failure.name}': {failure.detail} "
                f"(every check: ag2manip-check-task --task_file={path})"
            )
        spec = register_task_file(path)
        register_envs()
        return spec

    def _encoder(self) -> tuple[Path, AgentAgnosticEncoder]:
        spec = self.cfg.encoder.path or DEFAULT_ENCODER
        try:
            directory = encoder_directory(spec)  # a Hub id: its downloaded folder from here on
            encoder = AgentAgnosticEncoder.from_pretrained(directory)
        except (OSError, ValueError) as err:
            raise ValueError(f"--encoder.path={spec} does not load as an encoder: {err}") from None
        return directory, encoder

    def open(self, name: str, settings: dict, outputs: list[str], budgets: tuple[str, ...] = ()) -> Stage:
        """A stage's record; its settings carry the previous stage's key (see ``stages``)."""
        previous = STAGES[STAGES.index(name) - 1] if name != STAGES[0] else None
        upstream = self.stages[previous].key if previous else None
        settings = {**settings, "upstream": upstream}
        stage = self.book.open(name, settings, [self.dirs[o] for o in outputs], budgets)
        self.stages[name] = stage
        return stage


def print_plan(run: LearnRun) -> None:
    """The plan printed at the start: inputs, and the minutes each stage is expected to take at most."""
    cfg, e = run.cfg, ESTIMATE_S
    estimate = {
        "proxy": min(60 * cfg.proxy.max_minutes, e["proxy_step"] * cfg.proxy.total_steps) + e["proxy_eval"],
        "retarget": e["retarget_episode"] * cfg.episodes,
        "mask": e["mask_episode"] * cfg.episodes,
        "train": e["train_start"] + e["train_step"] * cfg.policy.steps,
        "eval": e["eval_start"] + e["eval_episode"] * cfg.eval.episodes,
    }
    encoder = "the shipped default" if cfg.encoder.path in (None, DEFAULT_ENCODER) else str(run.encoder_dir)
    goal = str(cfg.goal_image) if cfg.goal_image else f"the rendered agent-free goal of {run.task}"
    tqdm.write(
        f"ag2manip-learn {run.task} / camera {cfg.camera} -> {run.out}\n"
        f"  goal image: {goal}\n  encoder: {encoder} ({run.encoder.config.architecture}, "
        f"{run.encoder.config.image_size} px)\n  expected on 2 CPU cores: at most about "
        f"{sum(estimate.values()) / 60:.0f} min ("
        + ", ".join(f"{name} {seconds / 60:.1f}" for name, seconds in estimate.items())
        + " min; the proxy stops early once it succeeds); finished stages are skipped on a rerun"
    )


def run_summary(run: LearnRun, wall_s: float, failure: str | None) -> dict:
    """``summary.json``: inputs, success per stage, failure causes, commands, timings, the stages' records."""
    cfg = run.cfg
    stages = {
        name: {**s.result, "status": s.status, "wall_s": round(s.wall_s, 2), "runs": s.runs}
        for name, s in run.stages.items()
    }
    proxy, retarget, evaluation = (run.stages.get(n) for n in ("proxy", "retarget", "eval"))
    checkpoint = run.stages["train"].result.get("checkpoint") if "train" in run.stages else None
    return {
        "task": run.task,
        "task_file": str(cfg.task_file) if cfg.task_file else None,
        "camera": cfg.camera,
        "policy_cameras": list(cfg.policy_camera_names),
        "goal_image": str(cfg.goal_image) if cfg.goal_image else "rendered",
        "encoder": {
            "path": str(run.encoder_dir),
            "sha256": run.encoder_sha256,
            **run.encoder.config.to_dict(),
        },
        "completed": failure is None and evaluation is not None and evaluation.status == "done",
        "failure": failure,
        "success": {
            "proxy": proxy.result.get("eval_success_rate") if proxy else None,
            "retargeted": retarget.result.get("retargeted_success_rate") if retarget else None,
            "policy": evaluation.result.get("success_rate") if evaluation else None,
        },
        "policy_pc_success": evaluation.result.get("pc_success") if evaluation else None,
        "failure_causes": (evaluation.result.get("failures") or {}).get("causes") if evaluation else None,
        "eval_info": evaluation.result.get("eval_info") if evaluation else None,
        "checkpoint": checkpoint,
        "deploy_command": deploy_command(
            checkpoint, cfg.policy_camera_names, cfg.image_size, run.spec.description
        )
        if checkpoint
        else None,
        "replay_record_command": replay_record_command(
            run.dirs["dataset"], run.out / "fr3_recorded", cfg.policy_camera_names, cfg.image_size
        )
        if retarget is not None and retarget.status == "done"
        else None,
        "wall_s": {"this_run": round(wall_s, 2), **{n: s["wall_s"] for n, s in stages.items()}},
        "stages": stages,
        # The task that ran: a --task_file run's --task is the unused default.
        "config": json.loads(json.dumps(asdict(cfg) | {"task": run.task}, default=str)),
    }
