"""``ag2manip-learn``: from one goal image to a trained, evaluated LeRobot policy, in six stages.

1. goal      the goal image at the encoder's and the policy's sizes (a user's centre-cropped and resized,
             or the task's agent-free render of its solved state)
2. proxy     PPO on the proxy agent rewarded by the encoder's progress toward it (``train_proxy``)
3. retarget  rollouts of that skill turned into checked FR3 episodes, a LeRobotDataset (``retarget``)
4. mask      its agent-agnostic copy, on which the encoder measures progress (``make_agent_agnostic``)
5. train     ``ag2manip_awr`` by LeRobot's ``lerobot-train``, weighted by progress toward the goal image
6. eval      LeRobot's ``lerobot-eval --env.type=ag2manip`` on seeds no stage used

then ``summary.json`` and ``report.html``. Layout of ``output_dir``: ``goal/ proxy/ dataset/
dataset_agnostic/ train/ eval/ logs/ report/ state/``. Every stage is skipped when done with the same
settings and continued from its own checkpoint when interrupted (``stages.StageBook``).
"""

from __future__ import annotations

import json
import logging
import math
import shlex
import shutil
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from lerobot_ag2manip.encoder.modeling_encoder import (
    DEFAULT_ENCODER,
    WEIGHTS_NAME,
    AgentAgnosticEncoder,
    encoder_directory,
)
from lerobot_ag2manip.fileio import InUseError, exclusive, file_sha256, quiet_dataset_writes, write_file
from lerobot_ag2manip.images import read_goal_image
from lerobot_ag2manip.learn.config import (
    STAGES,
    EvalStageSettings,
    LearnConfig,
    PolicyStageSettings,
    learn_command,
)
from lerobot_ag2manip.learn.lerobot_jobs import lerobot_eval, lerobot_train
from lerobot_ag2manip.learn.stages import Stage, StageBook, StageError
from lerobot_ag2manip.learn.task_check import check_task_file
from lerobot_ag2manip.policies.ag2manip_awr.configuration_ag2manip_awr import Ag2ManipAWRConfig
from lerobot_ag2manip.sim import register_envs
from lerobot_ag2manip.sim.tasks import TaskSpec, get_task, register_task_file

log = logging.getLogger(__name__)
SUMMARY = "summary.json"
REPORT = "report.html"
EPISODES_DIR = "episodes"  # eval/episodes/: every evaluation episode's trace, failure cause and key frames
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
            self.spec.check_camera(cfg.camera)
            self.encoder_dir, self.encoder = self._encoder()
            # Read here so that a bad file fails before any work (and is warned about once per size).
            self.user_goal = {}
            if cfg.goal_image is not None:
                size = (cfg.image_size, cfg.image_size, 3)
                self.user_goal[cfg.image_size] = read_goal_image(cfg.goal_image, size, crop=True)
        except (OSError, ValueError) as err:
            raise LearnInputError(str(err)) from None
        self.encoder_sha256 = file_sha256(self.encoder_dir / WEIGHTS_NAME)
        paths = ("goal", "proxy", "dataset", "dataset_agnostic", "train", "eval", "logs", "report")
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
        failure = next((check for check in check_task_file(path) if not check.ok), None) if fresh else None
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


def learn(cfg: LearnConfig) -> dict:
    """Run (or continue) every stage, then write ``summary.json`` and ``report.html``; returns the
    summary. A stage whose result cannot feed the next raises ``StageError`` after the report is written."""
    quiet_dataset_writes()
    started = time.perf_counter()
    run = LearnRun(cfg)
    try:  # two runs writing one output_dir would corrupt each other's datasets
        with exclusive(run.out / "state" / ".lock", f"output_dir={run.out}"):
            return _learn(run, started)
    except InUseError as err:
        raise LearnInputError(f"{err}: wait for it to finish, or choose another output_dir") from None


def _learn(run: LearnRun, started: float) -> dict:
    cfg = run.cfg
    _print_plan(run)
    by_name = {
        "goal": _goal,
        "proxy": _proxy,
        "retarget": _retarget,
        "mask": _mask,
        "train": _train,
        "eval": _eval,
    }  # STAGES gives the order
    failure = None
    try:
        for number, name in enumerate(STAGES[: STAGES.index(cfg.stop_after) + 1], start=1):
            by_name[name](run, number)
    except StageError as err:
        failure = str(err)
    finally:
        from lerobot_ag2manip.learn.report import write_report

        summary = _summary(run, time.perf_counter() - started, failure)
        write_report(run, summary)
        _write_json(run.out / SUMMARY, summary)
    if failure is None and cfg.stop_after != STAGES[-1]:
        tqdm.write(f"stopped after stage {cfg.stop_after}, as asked (--stop_after)")
    tqdm.write(f"summary: {run.out / SUMMARY}\nreport:  {run.out / REPORT}")
    if failure:
        raise StageError(failure)
    return summary


# -- the stages ---------------------------------------------------------------------------------------------


def _goal(run: LearnRun, number: int) -> None:
    cfg = run.cfg
    sizes = {"policy": cfg.image_size, "proxy": run.encoder.config.image_size}
    source = None if cfg.goal_image is None else file_sha256(cfg.goal_image)
    settings = {
        "task": run.task,
        "camera": cfg.camera,
        "seed": cfg.seed,
        "sizes": sizes,
        "goal_sha256": source,
    }
    stage = run.open("goal", settings, ["goal"])

    def work(resume: bool) -> dict:
        goal_dir = run.dirs["goal"]
        goal_dir.mkdir(parents=True, exist_ok=True)
        for name, size in sizes.items():
            if size in run.user_goal:
                image = run.user_goal[size]
            elif cfg.goal_image is not None:
                image = read_goal_image(cfg.goal_image, (size, size, 3), crop=True)
            else:
                image = _rendered_goal(run, size)
            Image.fromarray(image).save(goal_dir / f"{name}.png")
        return {"source": str(cfg.goal_image) if cfg.goal_image else "rendered", "sizes": sizes}

    _run_stage(run, stage, number, "goal image", work)


def _rendered_goal(run: LearnRun, size: int) -> np.ndarray:
    from lerobot_ag2manip.proxy.env import ProxyEnv

    env = ProxyEnv(run.task, run.cfg.camera, size, run.cfg.proxy.agent, grasp_seed=run.cfg.seed)
    try:
        return env.goal_image(run.cfg.seed)
    finally:
        env.close()


def _proxy(run: LearnRun, number: int) -> None:
    from lerobot_ag2manip.proxy.config import EncoderSettings, TrainProxyConfig
    from lerobot_ag2manip.proxy.train import train_proxy

    cfg = run.cfg
    settings = {"encoder_sha256": run.encoder_sha256, "seed": cfg.seed, **asdict(cfg.proxy)}
    # More minutes or steps continue PPO from its checkpoint instead of starting over.
    budgets = (
        "max_minutes",
        "total_steps",
        "learning_factor",
        "stop_success_rate",
        "confirm_success_rate",
        "check_every",
    )
    stage = run.open("proxy", settings, ["proxy"], budgets=budgets)

    def work(resume: bool) -> dict:
        summary = train_proxy(
            TrainProxyConfig(
                task=run.task,
                camera=cfg.camera,
                seed=cfg.seed,
                encoder=EncoderSettings(str(run.encoder_dir)),
                reward=cfg.proxy.reward,
                goal_image=run.dirs["goal"] / "proxy.png",
                output_dir=run.dirs["proxy"],
                total_steps=cfg.proxy.total_steps,
                learning_factor=cfg.proxy.learning_factor,
                reward_precision=cfg.proxy.reward_precision,
                max_minutes=cfg.proxy.max_minutes,
                stop_success_rate=cfg.proxy.stop_success_rate,
                confirm_success_rate=cfg.proxy.confirm_success_rate,
                check_every=cfg.proxy.check_every,
                eval_episodes=cfg.proxy.eval_episodes,
                resume=True,
                proxy=cfg.proxy.agent,
                ppo=cfg.proxy.ppo,
                device=cfg.device,
            )
        )
        keys = (
            "eval_success_rate",
            "eval_episodes",
            "steps",
            "steps_per_s",
            "stopped_by",
            "reward_precision",
            "torch_threads",
            "first_training_success",
            "grasps",
            "iterations",
            "last_reach_iteration",
        )
        return {**{k: summary[k] for k in keys}, "train_wall_s": summary["wall_s"]}

    budget = f"at most {cfg.proxy.total_steps:,} steps or {cfg.proxy.max_minutes:g} min"
    result = _run_stage(run, stage, number, f"proxy skill (PPO, {budget})", work)
    if result["eval_success_rate"] == 0:
        raise StageError(proxy_failure(cfg, result))


def proxy_failure(cfg: LearnConfig, result: dict) -> str:
    """Why a proxy whose evaluation never succeeded stops the run, and the command that trains it longer.
    A policy that stopped reaching the object sees only zero rewards, so the line says when that began
    (PullTray's came back after 12 such iterations, TurnLever's never did in 44)."""
    last, iterations = result.get("last_reach_iteration"), result.get("iterations")
    reached = ""
    if last is None:
        reached = "; no training episode ever reached the object"
    elif last != iterations:
        reached = f"; no training episode reached the object after iteration {last} of {iterations}"
    return (
        f"proxy: none of {result['eval_episodes']} evaluation episodes succeeded after {result['steps']} PPO "
        f"steps{reached}: the skill was not learned from this goal image; to train it longer: "
        f"{longer_proxy_command(cfg)} (or another --camera or --seed)"
    )


def _retarget(run: LearnRun, number: int) -> None:
    cfg = run.cfg
    settings = {
        "episodes": cfg.episodes,
        "max_attempts": cfg.max_attempts,
        "image_size": cfg.image_size,
        "retarget": asdict(cfg.retarget),
    }
    stage = run.open("retarget", settings, ["dataset"], budgets=("episodes", "max_attempts"))

    def work(resume: bool) -> dict:
        summary = _retarget_until_enough(run)
        keys = ("attempts_total", "proxy_success_rate", "retargeted_success_rate", "loss_points")
        keys += ("retargeted_success_given_proxy", "failure_reasons", "episodes", "repo_id")
        result = {k: summary[k] for k in keys}
        result["frames"] = sum(e["frames"] for e in summary["episode_records"])
        result["retarget_wall_s"] = summary["wall_s"]
        if summary["episodes"] < cfg.episodes:
            log.warning(
                "retarget: %d of the %d episodes asked for after %d attempts (--max_attempts)",
                summary["episodes"],
                cfg.episodes,
                summary["attempts_total"],
            )
        return result

    result = _run_stage(run, stage, number, f"retarget to the FR3 ({cfg.episodes} episodes)", work)
    check_enough_episodes(cfg, result)


def longer_proxy_command(cfg: LearnConfig) -> str:
    """The command that continues PPO from its checkpoint with twice the budget (steps and minutes)."""
    proxy = cfg.proxy
    return learn_command(
        cfg, proxy__total_steps=2 * proxy.total_steps, proxy__max_minutes=2 * proxy.max_minutes
    )


def check_enough_episodes(cfg: LearnConfig, retargeted: dict) -> None:
    """The gate before the policy: fewer FR3 episodes than ``--min_episodes`` raise ``StageError`` with the
    three commands that continue the run (more rollouts, a better proxy, or these episodes)."""
    done = retargeted["episodes"]
    if done >= cfg.min_episodes:
        return
    more_rollouts = learn_command(cfg, max_attempts=2 * cfg.max_attempts)
    better_proxy = longer_proxy_command(cfg)
    raise StageError(
        f"retarget: {done} of the {cfg.episodes} FR3 episodes asked for after {retargeted['attempts_total']} "
        f"proxy rollouts (proxy success {retargeted['proxy_success_rate']:.0%}, FR3 "
        f"{retargeted['retargeted_success_rate']:.0%}), fewer than --min_episodes={cfg.min_episodes} to "
        f"train a policy on; more rollouts: {more_rollouts}; a better proxy: {better_proxy}; or go on with "
        f"these: {learn_command(cfg, min_episodes=done)}"
    )


def _retarget_until_enough(run: LearnRun) -> dict:
    """``retarget`` from the proxy run, extended attempt by attempt (resumed) until the dataset has
    ``episodes`` episodes or ``max_attempts`` rollouts were tried."""
    from lerobot_ag2manip.retarget.pipeline import NoSuccessfulEpisodeError, RetargetConfig, retarget

    cfg, dataset = run.cfg, run.dirs["dataset"]
    summary_file = dataset / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.is_file() else None
    attempts = cfg.episodes
    while True:
        if summary is not None:
            done, tried = summary["episodes"], summary["attempts_total"]
            if done >= cfg.episodes or tried >= cfg.max_attempts:
                return summary
            rate = max(summary["retargeted_success_rate"], 1 / cfg.max_attempts)
            attempts = min(cfg.max_attempts, tried + max(1, math.ceil((cfg.episodes - done) / rate)))
        config = RetargetConfig(
            input=run.dirs["proxy"],
            output_dir=dataset,
            episodes=attempts,
            task=run.task,
            seed=cfg.seed,
            cameras=cfg.camera,
            image_height=cfg.image_size,
            image_width=cfg.image_size,
            resume=summary is not None,
            retarget=cfg.retarget,
        )
        try:
            summary = retarget(config)
        except NoSuccessfulEpisodeError as err:
            if attempts >= cfg.max_attempts:
                raise StageError(f"retarget: {err}") from None
            attempts = cfg.max_attempts  # nothing was written: try the whole budget at once


def _mask(run: LearnRun, number: int) -> None:
    from lerobot_ag2manip.datasets.agent_agnostic import make_agent_agnostic

    settings = {"masker": "simulation", "dilation_px": 2, "inpainter": "temporal"}
    stage = run.open("mask", settings, ["dataset_agnostic"])

    def work(resume: bool) -> dict:
        out = run.dirs["dataset_agnostic"]
        if resume and (out / "summary.json").is_file():  # finished, but not yet recorded as done
            summary = json.loads((out / "summary.json").read_text())
        else:
            summary = make_agent_agnostic(
                run.dirs["dataset"],
                out,
                repo_id=run.stages["retarget"].result["repo_id"],
                resume=resume,
                **settings,
            )
        return {k: summary[k] for k in ("episodes", "frames", "mean_masked_fraction")}

    _run_stage(run, stage, number, "agent-agnostic copy (mask + inpaint)", work)


def _train(run: LearnRun, number: int) -> None:
    cfg, policy = run.cfg, run.cfg.policy
    settings = {"encoder_sha256": run.encoder_sha256, **asdict(policy)}
    stage = run.open("train", settings, ["train"])
    train_dir = run.dirs["train"]
    last = train_dir / "checkpoints" / "last"

    def work(resume: bool) -> dict:
        log_freq = max(1, min(50, policy.steps // 20))
        first_step = _checkpoint_step(last) if resume else None
        if first_step is None and train_dir.exists():
            shutil.rmtree(train_dir)  # an interrupted start with no checkpoint: begin again
        if first_step is None:
            args = policy_train_args(
                policy,
                dataset=run.dirs["dataset"],
                repo_id=run.stages["retarget"].result["repo_id"],
                encoder=run.encoder_dir,
                progress_root=run.dirs["dataset_agnostic"],
                goal_image=run.dirs["goal"] / "policy.png",
                device=cfg.device,
                output_dir=train_dir,
                job_name=f"ag2manip_learn_{run.task}",
                log_freq=log_freq,
            )
        else:
            args = [f"--config_path={last / 'pretrained_model' / 'train_config.json'}", "--resume=true"]
        if first_step != policy.steps:
            lerobot_train(
                args,
                run.dirs["logs"] / "lerobot_train.log",
                policy.steps,
                log_freq,
                first_step or 0,
                torch_threads=policy_torch_threads(policy),
            )
        step = _checkpoint_step(last)
        if step != policy.steps:
            raise RuntimeError(
                f"lerobot-train ended at step {step}, not {policy.steps}: see {run.dirs['logs']}"
            )
        return {
            "checkpoint": str((last / "pretrained_model").absolute()),
            "steps": step,
            "resumed_from": first_step,
        }

    _run_stage(run, stage, number, f"ag2manip_awr with lerobot-train ({policy.steps} steps)", work)


def _checkpoint_step(last: Path) -> int | None:
    state = last / "training_state" / "training_step.json"
    if not (state.is_file() and (last / "pretrained_model" / "model.safetensors").is_file()):
        return None
    return int(json.loads(state.read_text())["step"])


def _eval(run: LearnRun, number: int) -> None:
    cfg, ev = run.cfg, run.cfg.eval
    stage = run.open("eval", {**asdict(ev), "image_size": cfg.image_size}, ["eval"])

    def work(resume: bool) -> dict:
        eval_dir = run.dirs["eval"]
        if eval_dir.exists():
            shutil.rmtree(eval_dir)  # an evaluation is never continued: its numbers come from one run
        args = policy_eval_args(
            run.stages["train"].result["checkpoint"],
            task=run.task,
            task_file=cfg.task_file,
            camera=cfg.camera,
            image_size=cfg.image_size,
            ev=ev,
            device=cfg.device,
            output_dir=eval_dir,
            job_name=f"ag2manip_learn_{run.task}",
        )
        lerobot_eval(
            args, run.dirs["logs"] / "lerobot_eval.log", ev.episodes, min(ev.batch_size, ev.episodes)
        )
        eval_info = json.loads((eval_dir / "eval_info.json").read_text())
        info = eval_info["overall"]
        return {
            "failures": failure_causes(eval_dir / EPISODES_DIR, eval_info, ev.seed),
            "pc_success": info["pc_success"],
            "success_rate": info["pc_success"] / 100,
            "n_episodes": info["n_episodes"],
            "seeds": [ev.seed, ev.seed + ev.episodes - 1],
            "avg_sum_reward": info.get("avg_sum_reward"),
            "eval_info": str((eval_dir / "eval_info.json").resolve()),
            "videos": [str(Path(p).resolve()) for p in info.get("video_paths", [])],
        }

    _run_stage(run, stage, number, f"lerobot-eval ({ev.episodes} episodes)", work)


def policy_train_args(
    policy: PolicyStageSettings,
    *,
    dataset: Path,
    repo_id: str,
    encoder: Path,
    progress_root: Path,
    goal_image: Path,
    device: str,
    output_dir: Path,
    job_name: str,
    log_freq: int,
) -> list[str]:
    """``lerobot-train`` flags for ``ag2manip_awr`` on a retargeted dataset: the learn command's stage 5, and
    what a study of the policy's settings runs (``policy.extra_args`` last, so they win)."""
    return [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={dataset}",
        "--policy.type=ag2manip_awr",
        f"--policy.encoder_path={encoder}",
        f"--policy.progress_root={progress_root}",
        f"--policy.goal_image={goal_image}",
        f"--policy.weighting={policy.weighting}",
        f"--policy.awr_temperature={policy.awr_temperature}",
        f"--policy.optimizer_lr={policy.learning_rate}",
        f"--policy.lr_schedule={policy.lr_schedule}",
        f"--policy.chunk_size={policy.chunk_size}",
        f"--policy.n_action_steps={policy.n_action_steps}",
        f"--policy.state_noise={policy.state_noise}",
        "--policy.push_to_hub=false",
        f"--policy.device={device}",
        f"--steps={policy.steps}",
        f"--batch_size={policy.batch_size}",
        f"--save_freq={policy.save_freq}",
        f"--log_freq={log_freq}",
        f"--num_workers={policy.num_workers}",
        f"--seed={policy.seed}",
        "--wandb.enable=false",
        f"--job_name={job_name}",
        f"--output_dir={output_dir}",
        *policy.extra_args.split(),
    ]


def policy_torch_threads(policy: PolicyStageSettings) -> int | None:
    """A frozen backbone leaves a small head to train: one torch thread beside the data-loader workers
    trains it 1.55x faster than one per core; a trained backbone wants them all (BENCHMARKS.md). The
    backbone is frozen unless ``extra_args`` unfreeze it (the last ``--policy.freeze_backbone`` wins)."""
    frozen = Ag2ManipAWRConfig.freeze_backbone
    for arg in shlex.split(policy.extra_args):
        name, _, value = arg.partition("=")
        if name == "--policy.freeze_backbone":
            frozen = value.strip().lower() not in ("false", "0", "no")
    return 1 if frozen else None


def policy_eval_args(
    checkpoint: str | Path,
    *,
    task: str,
    task_file: Path | None,
    camera: str,
    image_size: int,
    ev: EvalStageSettings,
    device: str,
    output_dir: Path,
    job_name: str,
) -> list[str]:
    """``lerobot-eval`` flags for a checkpoint in the simulated task, every episode traced into
    ``output_dir/episodes`` (its failure cause)."""
    return [
        f"--policy.path={checkpoint}",
        "--env.type=ag2manip",
        f"--env.task={task}",
        *([f"--env.task_file={Path(task_file).resolve()}"] if task_file else []),
        f"--env.camera={camera}",
        f"--env.observation_height={image_size}",
        f"--env.observation_width={image_size}",
        f"--eval.n_episodes={ev.episodes}",
        f"--eval.batch_size={min(ev.batch_size, ev.episodes)}",
        f"--seed={ev.seed}",
        f"--policy.device={device}",
        f"--job_name={job_name}",
        f"--output_dir={output_dir}",
        f"--env.diagnosis_dir={output_dir / EPISODES_DIR}",
        *([f"--env.episode_length={ev.episode_length}"] if ev.episode_length else []),
    ]


def failure_causes(directory: Path, eval_info: dict, start_seed: int) -> dict:
    """``summarize_failures`` over the episodes ``lerobot-eval`` counted (episode i was reset with seed
    ``start_seed + i``), with whether every record's success agrees with LeRobot's."""
    from lerobot_ag2manip.sim.diagnosis import summarize_failures

    successes = [s for task in eval_info["per_task"] for s in task["metrics"]["successes"]]
    failures = summarize_failures(directory, [start_seed + i for i in range(len(successes))])
    failures["agrees_with_lerobot"] = failures["successes"] == sum(map(bool, successes))
    if not failures["agrees_with_lerobot"]:
        log.warning(
            "eval: the episode records count %d successes, lerobot-eval %d (its number is the one reported)",
            failures["successes"],
            sum(map(bool, successes)),
        )
    return failures


# -- helpers ------------------------------------------------------------------------------------------------


def _run_stage(run: LearnRun, stage: Stage, number: int, title: str, work) -> dict:
    head = f"[{number}/{len(STAGES)}] {stage.name}: {title}"
    if stage.status == "done":
        tqdm.write(f"{head}: done before with the same settings, skipped")
        return stage.result
    tqdm.write(f"{head}{' (continuing)' if stage.status == 'running' else ''}")
    started = time.perf_counter()
    result = run.book.run(stage, work)
    tqdm.write(f"{head}: finished in {time.perf_counter() - started:.0f} s {_headline(stage.name, result)}")
    return result


def _headline(name: str, result: dict) -> str:
    if name == "proxy":
        return f"(evaluation success {result['eval_success_rate']:.0%}, {result['steps']} steps)"
    if name == "retarget":
        return (
            f"({result['episodes']} FR3 episodes from {result['attempts_total']} rollouts: proxy "
            f"{result['proxy_success_rate']:.0%}, FR3 {result['retargeted_success_rate']:.0%})"
        )
    if name == "eval":
        causes = ", ".join(f"{n} {c}" for c, n in result["failures"]["causes"].items() if n)
        failed = f"; failed: {causes}" if causes else ""
        return f"(success {result['pc_success']:.1f} % over {result['n_episodes']} episodes{failed})"
    return ""


def _print_plan(run: LearnRun) -> None:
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


def _fr3_flags(run: LearnRun) -> str:
    size = run.cfg.image_size
    return (
        f'--robot.type=franka_fr3 --robot.ip=172.16.0.2 --robot.cameras="{{{run.cfg.camera}: {{type: opencv, '
        f'index_or_path: 0, width: {size}, height: {size}, fps: 30}}}}"'
    )


def deploy_command(run: LearnRun, checkpoint: str) -> str:
    """``lerobot-rollout`` of the trained policy on the FR3."""
    return (
        f"lerobot-rollout --strategy.type=base --policy.path={checkpoint} {_fr3_flags(run)} "
        f'--task="{run.spec.description}" --duration=30'
    )


def replay_record_command(run: LearnRun) -> str:
    """``ag2manip-replay-record`` of the retargeted episodes on the FR3: a dataset of its real cameras."""
    return (
        f"ag2manip-replay-record --dataset_root={run.dirs['dataset']} "
        f"--output_dir={run.out / 'fr3_recorded'} {_fr3_flags(run)}"
    )


def _summary(run: LearnRun, wall_s: float, failure: str | None) -> dict:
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
        "deploy_command": deploy_command(run, checkpoint) if checkpoint else None,
        "replay_record_command": replay_record_command(run)
        if retarget is not None and retarget.status == "done"
        else None,
        "wall_s": {"this_run": round(wall_s, 2), **{n: s["wall_s"] for n, s in stages.items()}},
        "stages": stages,
        "config": json.loads(json.dumps(asdict(cfg), default=str)),
    }


def _write_json(path: Path, payload: dict) -> None:
    write_file(path, lambda tmp: tmp.write_text(json.dumps(payload, indent=2, default=str)))
