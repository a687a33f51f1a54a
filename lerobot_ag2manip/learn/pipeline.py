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
import shutil
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from lerobot_ag2manip.fileio import InUseError, exclusive, file_sha256, quiet_dataset_writes, write_file
from lerobot_ag2manip.images import read_goal_image
from lerobot_ag2manip.learn.commands import (
    EPISODES_DIR,
    policy_eval_args,
    policy_torch_threads,
    policy_train_args,
)
from lerobot_ag2manip.learn.config import STAGES, LearnConfig
from lerobot_ag2manip.learn.gates import check_enough_episodes, proxy_failure
from lerobot_ag2manip.learn.lerobot_jobs import lerobot_eval, lerobot_train
from lerobot_ag2manip.learn.run import REPORT, SUMMARY, LearnInputError, LearnRun, print_plan, run_summary
from lerobot_ag2manip.learn.stages import Stage, StageError

# The PPO seed of the proxy's k-th restart is --seed + k x this: far from the seeds other runs use.
RESTART_SEED_STRIDE = 1000

log = logging.getLogger(__name__)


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
    print_plan(run)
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

        summary = run_summary(run, time.perf_counter() - started, failure)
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
    # A proxy that learned on its first run is the same whatever the number of restarts allowed.
    restarts = cfg.proxy.restarts
    proxy_settings = {k: v for k, v in asdict(cfg.proxy).items() if k != "restarts"}
    settings = {"encoder_sha256": run.encoder_sha256, "seed": cfg.seed, **proxy_settings}
    # More minutes or steps continue PPO from its checkpoint instead of starting over.
    budgets = (
        "max_minutes",
        "total_steps",
        "learning_factor",
        "stop_success_rate",
        "confirm_success_rate",
        "check_every",
    )
    stage = run.open("proxy", settings, ["proxy", "proxy_tries"], budgets=budgets)
    failed_before = stage.status == "done" and stage.result["eval_success_rate"] == 0
    if failed_before and stage.result.get("tries", 1) <= restarts:
        stage.status = "running"  # a failed proxy given more restarts goes on with the next one

    def work(resume: bool) -> dict:
        tries_dir = run.dirs["proxy_tries"]
        failed = sorted(tries_dir.glob("try_*")) if tries_dir.is_dir() else []
        while True:
            # an interrupted run continues its own try: the tries before it were moved aside when they failed
            ppo_seed = cfg.seed + RESTART_SEED_STRIDE * len(failed)
            summary = train_proxy(
                TrainProxyConfig(
                    task=run.task,
                    camera=cfg.camera,
                    seed=ppo_seed,
                    encoder=EncoderSettings(str(run.encoder_dir)),
                    goal_image=run.dirs["goal"] / "proxy.png",
                    output_dir=run.dirs["proxy"],
                    resume=True,
                    device=cfg.device,
                    **cfg.proxy.train_proxy_fields(),
                )
            )
            if summary["eval_success_rate"] > 0 or len(failed) >= restarts:
                break
            tries_dir.mkdir(exist_ok=True)
            failed.append(run.dirs["proxy"].rename(tries_dir / f"try_{len(failed)}"))
            tqdm.write(
                f"  proxy: none of {summary['eval_episodes']} evaluation episodes succeeded at PPO seed "
                f"{ppo_seed} after {summary['steps']} steps; starting over at PPO seed "
                f"{cfg.seed + RESTART_SEED_STRIDE * len(failed)} (restart {len(failed)} of {restarts})"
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
        earlier = [json.loads((d / "summary.json").read_text()) for d in failed]
        return {
            **{k: summary[k] for k in keys},
            "train_wall_s": summary["wall_s"],
            "tries": len(failed) + 1,
            "ppo_seed": ppo_seed,
            "failed_tries": [{k: t[k] for k in ("seed", "steps", "eval_success_rate")} for t in earlier],
        }

    budget = f"at most {cfg.proxy.total_steps:,} steps or {cfg.proxy.max_minutes:g} min"
    result = _run_stage(run, stage, number, f"proxy skill (PPO, {budget})", work)
    if result["eval_success_rate"] == 0:
        raise StageError(proxy_failure(cfg, result))


def _retarget(run: LearnRun, number: int) -> None:
    cfg = run.cfg
    settings = {
        "episodes": cfg.episodes,
        "max_attempts": cfg.max_attempts,
        "image_size": cfg.image_size,
        "retarget": asdict(cfg.retarget),
    }
    if cfg.policy_camera_names != (cfg.camera,):  # keyed only when set, so that older runs still resume
        settings["cameras"] = list(cfg.policy_camera_names)
    stage = run.open("retarget", settings, ["dataset"], budgets=("episodes", "max_attempts"))

    def work(resume: bool) -> dict:
        summary = _retarget_until_enough(run)
        keys = ("attempts_total", "proxy_success_rate", "retargeted_success_rate", "loss_points")
        keys += ("retargeted_success_given_proxy", "failure_reasons", "episodes", "repo_id")
        result = {k: summary[k] for k in keys}
        result["place_corrected"] = summary.get("place_corrected", 0)  # a dataset from before has none
        result["slip_replanned"] = summary.get("slip_replanned", 0)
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
            cameras=",".join(cfg.policy_camera_names),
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
                cameras=[run.cfg.camera],  # only the progress is read from the agent-agnostic copy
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
                progress_camera=cfg.camera,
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
            cameras=cfg.policy_camera_names,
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
        tries = result.get("tries", 1)
        tries = f", restart {tries - 1}: PPO seed {result['ppo_seed']}" if tries > 1 else ""
        return f"(evaluation success {result['eval_success_rate']:.0%}, {result['steps']} steps{tries})"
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


def _write_json(path: Path, payload: dict) -> None:
    write_file(path, lambda tmp: tmp.write_text(json.dumps(payload, indent=2, default=str)))
