"""Gates between the stages of ``ag2manip-learn``: a result too small to feed the next stage stops the run
with one line that says why and gives the commands that continue it."""

from __future__ import annotations

from lerobot_ag2manip.learn.config import LearnConfig, learn_command
from lerobot_ag2manip.learn.stages import StageError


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
    tries = result.get("tries", 1)
    restarts = f" (the last of {tries} runs from fresh PPO seeds)" if tries > 1 else ""
    return (
        f"proxy: none of {result['eval_episodes']} evaluation episodes succeeded after {result['steps']} PPO "
        f"steps{restarts}{reached}: the skill was not learned from this goal image; to train it longer: "
        f"{longer_proxy_command(cfg)} (or another --camera or --seed)"
    )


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
