"""Learn a skill from one goal image with the proxy agent: stable-baselines3 PPO on ``ProxyEnv``s rewarded by
the agent-agnostic encoder (``VisualRewardVecEnv``), then a deterministic evaluation whose best successful
rollout becomes the proxy trajectory file.

Its flags are in ``proxy.config``; a finished run is loaded back as a policy by ``proxy.run.ProxyRun``.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize
from tqdm import tqdm

from lerobot_ag2manip.encoder.modeling_encoder import AgentAgnosticEncoder, encoder_fingerprint, load_encoder
from lerobot_ag2manip.encoder.objectives import check_goal_differs, visual_reward
from lerobot_ag2manip.fileio import partial_dir, swap_into_place, with_defaults, write_file
from lerobot_ag2manip.images import read_goal_image, write_video
from lerobot_ag2manip.proxy.config import PPOSettings, TrainProxyConfig, not_an_encoder
from lerobot_ag2manip.proxy.env import EXPLORATION, ProxyEnv, ProxySettings
from lerobot_ag2manip.proxy.grasps import draw_grasps
from lerobot_ag2manip.proxy.reward import (
    VisualRewardVecEnv,
    effort_rewards,
    embed,
    oracle_rewards,
    reach_rewards,
    score_out_of_bounds,
)
from lerobot_ag2manip.proxy.trajectory import TrajectoryRecorder
from lerobot_ag2manip.sim.render import CameraRenderer, RenderSettings

log = logging.getLogger(__name__)
CHECKPOINT = "checkpoint"
# PPO iterations after a deterministic evaluation that did not confirm the training success, before the next
CONFIRM_GAP = 3
# Iterations a training success counts as "still learning" at the step budget (``learning_factor``).
LEARNING_WINDOW = 6
RUN_IDENTITY = "run.json"
EVAL_SEED_OFFSET = 100_000  # evaluation episodes start from seeds no training env uses


def _load(cfg: TrainProxyConfig) -> AgentAgnosticEncoder | None:
    if cfg.reward == "oracle":
        return None
    try:
        encoder = load_encoder(cfg.encoder.path, cfg.device)
    except Exception as err:  # every loader failure reaches the user as one line naming the path
        raise not_an_encoder(cfg.encoder.path, err) from err
    return encoder.eval()


class TrainingProgress(BaseCallback):
    """Per-iteration metrics, the progress bar, checkpoints and the stopping rules."""

    def __init__(self, cfg: TrainProxyConfig, out: Path, started: float, history: list[dict], identity: dict):
        super().__init__()
        self.cfg, self.out, self.started, self.history = cfg, out, started, history
        self.identity = identity
        self.bar = tqdm(total=cfg.total_steps, desc=f"PPO {cfg.task}/{cfg.camera}", unit="step")
        self.episodes: list[dict] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                self.episodes.append(
                    {
                        "return": info["episode"]["r"],
                        "success": bool(info.get("is_success")),
                        "reached": info.get("phase") != EXPLORATION,  # the phase never switches back
                    }
                )
        return True

    def _on_rollout_end(self) -> None:
        steps = self.model.num_timesteps
        # Wall time accumulates over iterations (and over resumed runs, from the checkpoint's history).
        elapsed = time.perf_counter() - self.started + (self.history[-1]["wall_s"] if self.history else 0.0)
        done, self.episodes = self.episodes, []
        row = {
            "iteration": len(self.history) + 1,
            "steps": steps,
            "wall_s": round(elapsed, 2),
            "episodes": len(done),
            "mean_return": float(np.mean([e["return"] for e in done])) if done else float("nan"),
            "success_rate": float(np.mean([e["success"] for e in done])) if done else float("nan"),
            "reach_rate": float(np.mean([e["reached"] for e in done])) if done else float("nan"),
        }
        self.history.append(row)
        self.started = time.perf_counter()
        if steps >= self.bar.total and self.stop_reason(steps) is None:  # still learning: a longer budget
            self.bar.total = max(self.learning_budget, steps + 1)
        self.bar.update(steps - self.bar.n)
        self.bar.set_postfix(ret=f"{row['mean_return']:.1f}", success=f"{row['success_rate']:.2f}")
        if row["iteration"] % self.cfg.checkpoint_every == 0:
            save_checkpoint(self.model, self.out, self.history, self.identity)

    def wants_check(self) -> bool:
        """Whether the deterministic evaluation runs after the last iteration: its training success reached
        ``stop_success_rate`` (and ``CONFIRM_GAP`` iterations passed since the last check), or
        ``check_every`` iterations passed since the last check (or since the first training success)."""
        if not self.history:
            return False
        last = self.history[-1]["iteration"]
        checked = [row["iteration"] for row in self.history if "eval_success_rate" in row]
        if self.history[-1]["success_rate"] >= self.cfg.stop_success_rate:
            return not checked or last - checked[-1] >= CONFIRM_GAP
        succeeded = [row["iteration"] for row in self.history if row["success_rate"] > 0]
        since = checked[-1] if checked else (succeeded[0] if succeeded else None)
        return bool(self.cfg.check_every) and since is not None and last - since >= self.cfg.check_every

    @property
    def learning_budget(self) -> int:
        """The steps a run still learning at ``total_steps`` may go on to."""
        return round(self.cfg.learning_factor * self.cfg.total_steps)

    def record_check(self, eval_success_rate: float) -> None:
        self.history[-1]["eval_success_rate"] = eval_success_rate

    def stop_reason(self, steps: int | None = None) -> str | None:
        """Why training stops after the last iteration: ``success`` (the deterministic evaluation after it
        confirmed its training success), ``time`` (``max_minutes``: a machine-dependent number of steps),
        ``steps`` (``total_steps``, or ``learning_factor`` times it for a run still learning), or None."""
        row = self.history[-1] if self.history else None
        if row is not None and row.get("eval_success_rate", -1.0) >= self.cfg.confirm_success_rate:
            return "success"
        if row is not None and row["wall_s"] >= 60 * self.cfg.max_minutes:
            return "time"
        if steps is not None and steps >= self.cfg.total_steps:
            learning = any(r["success_rate"] > 0 for r in self.history[-LEARNING_WINDOW:])
            if not learning or steps >= self.learning_budget:
                return "steps"
        return None


LEGACY_IDENTITY = {"out_of_bounds": "image", "reach_shaping": 0.0, "effort_cost": 0.0}
# A proxy or PPO setting added since a checkpoint was written (proxy.carry_gravcomp) is read at its default,
# which is what the older run ran.
SETTINGS_DEFAULTS = {
    "proxy": json.loads(json.dumps(asdict(ProxySettings()), default=str)),
    "ppo": json.loads(json.dumps(asdict(PPOSettings()), default=str)),
}


def save_checkpoint(model: PPO, out: Path, history: list[dict], identity: dict) -> None:
    tmp, final = partial_dir(out / CHECKPOINT), out / CHECKPOINT
    tmp.mkdir(parents=True, exist_ok=True)
    model.save(tmp / "policy.zip")
    model.get_vec_normalize_env().save(str(tmp / "vecnormalize.pkl"))
    (tmp / "history.json").write_text(json.dumps(history))
    (tmp / RUN_IDENTITY).write_text(json.dumps(identity, indent=2))
    swap_into_place(tmp, final)


def check_resumable(checkpoint: Path, identity: dict) -> None:
    """Refuse to continue a checkpoint of another task, reward, encoder, goal or learner."""
    file = checkpoint / RUN_IDENTITY
    if not file.is_file():
        raise ValueError(
            f"--resume: {checkpoint} has no {RUN_IDENTITY} (a run from before it was recorded): its task and "
            "reward cannot be checked; pass --resume=false or another --output_dir"
        )
    # Fields recorded since, at the values that kept the older runs' behaviour.
    previous = with_defaults(json.loads(file.read_text()), {**LEGACY_IDENTITY, **SETTINGS_DEFAULTS})
    previous["encoder"] = _fingerprint_of_recorded(previous)
    changed = sorted(k for k in identity if previous.get(k) != identity[k])
    if changed:
        was = ", ".join(f"{k}={previous.get(k)!r}" for k in changed)
        raise ValueError(
            f"--resume: {checkpoint} is a run with {was}; this one changes {changed}: pass another "
            "--output_dir, or --resume=false to start over there"
        )


def _fingerprint_of_recorded(identity: dict) -> str | None:
    """A checkpoint's encoder as ``encoder_fingerprint`` names it: until 2026-12-24 a checkpoint recorded the
    folder (an oracle run's too), which is fingerprinted here where it still loads."""
    recorded = identity.get("encoder")
    if identity.get("reward") == "oracle" or recorded is None:
        return None
    if recorded.startswith("sha256:"):
        return recorded
    try:
        return encoder_fingerprint(recorded)
    except (OSError, ValueError):  # gone: it cannot be shown to be the same encoder
        return recorded


def make_envs(cfg: TrainProxyConfig, image_size: int, grasps) -> DummyVecEnv:
    def make(rank: int):
        def build():
            return ProxyEnv(
                cfg.task,
                cfg.camera,
                image_size,
                cfg.proxy,
                grasps=grasps,
                render_reward=cfg.reward != "oracle",
            )

        return build

    venv = DummyVecEnv([make(i) for i in range(cfg.ppo.n_envs)])
    venv.seed(cfg.seed)
    return venv


def train_proxy(cfg: TrainProxyConfig) -> dict:
    """Train, evaluate and write every output; returns the summary."""
    previous = torch.get_num_threads()
    if cfg.torch_threads is not None:
        torch.set_num_threads(cfg.torch_threads)
    try:
        return _train_proxy(cfg)
    finally:
        torch.set_num_threads(previous)


def _train_proxy(cfg: TrainProxyConfig) -> dict:
    out = Path(cfg.output_dir)
    identity = cfg.run_identity()  # hashes the goal image once per run
    if cfg.resume and (out / CHECKPOINT / "policy.zip").is_file():
        check_resumable(out / CHECKPOINT, identity)  # before anything here is overwritten
    torch.manual_seed(cfg.seed)
    encoder = _load(cfg)  # an encoder that does not load is refused before the output dir is made
    out.mkdir(parents=True, exist_ok=True)
    image_size = encoder.config.image_size if encoder is not None else 64
    # One env up front: it detects (or loads) the grasps and checks the goal before any training starts.
    probe = ProxyEnv(cfg.task, cfg.camera, image_size, cfg.proxy, grasp_seed=cfg.seed)
    grasps = probe.grasps
    if cfg.goal_image:
        goal = read_goal_image(cfg.goal_image, (image_size, image_size, 3), resize=True)
    else:
        goal = probe.goal_image(cfg.seed)
    if encoder is not None:
        probe.reset(seed=cfg.seed)
        z_start, z_goal = embed(encoder, np.stack([probe.start_image(), goal]), "fp32")
        check_goal_differs(z_start[None], z_goal[None], encoder.config.similarity)
    Image.fromarray(goal).save(out / "goal.png")
    _save_grasp_picture(probe, cfg, out / "grasps.png")
    probe.close()

    venv = VisualRewardVecEnv(
        make_envs(cfg, image_size, grasps),
        encoder,
        goal,
        cfg.reward,
        cfg.alpha,
        cfg.reward_precision,
        cfg.out_of_bounds,
        cfg.reach_shaping,
        cfg.ppo.gamma,
        cfg.effort_cost,
    )
    venv = VecMonitor(venv, info_keywords=("is_success",))
    history: list[dict] = []
    checkpoint = out / CHECKPOINT
    rollout = cfg.ppo.n_envs * cfg.proxy.episode_steps
    if cfg.resume and (checkpoint / "policy.zip").is_file():
        venv = VecNormalize.load(str(checkpoint / "vecnormalize.pkl"), venv)
        model = PPO.load(checkpoint / "policy.zip", env=venv, device="cpu")
        history = json.loads((checkpoint / "history.json").read_text())
        log.info("resuming from %s at %d steps", checkpoint, model.num_timesteps)
    else:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=cfg.ppo.gamma)
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=cfg.proxy.episode_steps,
            batch_size=max(1, rollout // cfg.ppo.minibatches),
            n_epochs=cfg.ppo.n_epochs,
            learning_rate=cfg.ppo.learning_rate,
            gamma=cfg.ppo.gamma,
            gae_lambda=cfg.ppo.gae_lambda,
            clip_range=cfg.ppo.clip_range,
            ent_coef=cfg.ppo.ent_coef,
            policy_kwargs={"net_arch": list(cfg.ppo.hidden), "activation_fn": torch.nn.ELU},
            seed=cfg.seed,
            device="cpu",
            verbose=0,
        )
    # SB3's default logger makes an empty /tmp/SB3-<time> folder at every learn() call; ours has no outputs.
    model.set_logger(Logger(folder=None, output_formats=[]))
    callback = TrainingProgress(cfg, out, time.perf_counter(), history, identity)
    reward_env = venv.venv.venv  # VecNormalize -> VecMonitor -> VisualRewardVecEnv
    evaluation = None
    while callback.stop_reason(model.num_timesteps) is None:
        model.learn(rollout, callback=callback, reset_num_timesteps=False, progress_bar=False)
        evaluation = None  # an evaluation of the model before this iteration
        if callback.wants_check():
            evaluation = evaluate(model, venv, cfg, image_size, grasps, encoder, goal, out)
            callback.record_check(evaluation["success_rate"])
    callback.bar.close()
    save_checkpoint(model, out, history, identity)
    train_wall = history[-1]["wall_s"] if history else 0.0
    model.save(out / "policy.zip")
    venv.save(str(out / "vecnormalize.pkl"))

    venv.close()  # the envs' renderers hold GL contexts
    if evaluation is None:
        evaluation = evaluate(model, venv, cfg, image_size, grasps, encoder, goal, out)
    first = next((row for row in history if row["success_rate"] > 0), None)
    reached = [row["iteration"] for row in history if row.get("reach_rate", 1.0) > 0]
    summary = {
        "task": cfg.task,
        "camera": cfg.camera,
        "seed": cfg.seed,
        "reward": cfg.reward,
        "encoder": cfg.encoder.path,
        "reward_precision": reward_env.precision,
        "torch_threads": torch.get_num_threads(),
        "stopped_by": callback.stop_reason(model.num_timesteps),
        "eval_success_rate": evaluation["success_rate"],
        "eval_successes": evaluation["successes"],
        "eval_episodes": cfg.eval_episodes,
        "eval_returns": evaluation["returns"],
        "steps": int(model.num_timesteps),
        "wall_s": train_wall,
        "steps_per_s": round(model.num_timesteps / train_wall, 1) if train_wall else None,
        "frames_encoded": reward_env.frames_encoded,
        "first_training_success": None
        if first is None
        else {"steps": first["steps"], "wall_s": first["wall_s"]},
        "grasps": len(grasps),
        "iterations": len(history),
        "last_reach_iteration": reached[-1] if reached else None,
        "grasp_taken": evaluation["grasp_taken"],
        "trajectory": evaluation["trajectory"],
        "config": json.loads(json.dumps(asdict(cfg), default=str)),
    }
    _plot_history(
        history, out / "reward_curve.png", f"{cfg.task} / {cfg.camera} / seed {cfg.seed} ({cfg.reward})"
    )
    (out / "history.json").write_text(json.dumps(history, indent=1))
    write_file(out / "summary.json", lambda tmp: tmp.write_text(json.dumps(summary, indent=1)))
    return summary


def evaluate(model: PPO, venv: VecNormalize, cfg, image_size, grasps, encoder, goal, out: Path) -> dict:
    """Deterministic episodes on fresh seeds; the best successful one (highest return) is written out."""
    env = ProxyEnv(
        cfg.task, cfg.camera, image_size, cfg.proxy, grasps=grasps, render_reward=cfg.reward != "oracle"
    )
    viewer = CameraRenderer(env.model, [cfg.camera], RenderSettings(cfg.video_size, cfg.video_size), [])
    z_goal = None if encoder is None else embed(encoder, goal[None], cfg.reward_precision)
    best, returns, successes, grasp_taken = None, [], [], []
    try:
        for k in tqdm(range(cfg.eval_episodes), desc="evaluation", unit="episode"):
            seed = EVAL_SEED_OFFSET + 1000 * cfg.seed + k
            obs, _ = env.reset(seed=seed)
            recorder, frames, images, infos = TrajectoryRecorder(), [viewer.rgb(env.data, cfg.camera)], [], []
            recorder.record(env)
            for _ in range(cfg.proxy.episode_steps):
                action, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
                obs, _, _, truncated, info = env.step(action[0])
                recorder.record(env, action[0])
                frames.append(viewer.rgb(env.data, cfg.camera))
                if cfg.reward != "oracle":  # None: the objects did not move since the last image
                    image = info["reward_image"]
                    images.append(image if image is not None else images[-1] if images else env.start_image())
                infos.append(info)
                if truncated:
                    break
            rewards = _episode_rewards(cfg, encoder, env, z_goal, images, infos)
            trajectory = recorder.finish(env, seed, rewards, {"reward": cfg.reward})
            returns.append(float(rewards.sum()))
            successes.append(trajectory.success)
            grasp_taken.append(int(trajectory.grasp[-1]))
            if trajectory.success and (best is None or returns[-1] > best[0]):
                best = (returns[-1], trajectory, frames, k)
    finally:
        viewer.close()
        env.close()
    written = None
    if best is None:  # nothing of an earlier evaluation's model stays
        for name in ("proxy_trajectory.npz", "rollout.mp4"):
            (out / name).unlink(missing_ok=True)
    else:
        best[1].save(out / "proxy_trajectory.npz")
        write_video(best[2], out / "rollout.mp4", fps=cfg.proxy.control_hz)
        written = {
            "file": "proxy_trajectory.npz",
            "seed": best[1].seed,
            "return": round(best[0], 3),
            "eval_episode": best[3],  # the successful evaluation episode of highest return
            "success_step": best[1].success_step,
        }
    return {
        "success_rate": float(np.mean(successes)),
        "successes": int(np.sum(successes)),
        "returns": [round(r, 3) for r in returns],
        "grasp_taken": grasp_taken,
        "trajectory": written,
    }


def _episode_rewards(cfg, encoder, env: ProxyEnv, z_goal, images, infos) -> np.ndarray:
    reach = reach_rewards(infos, cfg.reach_shaping, cfg.ppo.gamma) + effort_rewards(infos, cfg.effort_cost)
    if cfg.reward == "oracle":
        return oracle_rewards(infos, cfg.alpha) + reach
    z = embed(encoder, np.stack(images), cfg.reward_precision)
    z0 = embed(encoder, env.start_image()[None], cfg.reward_precision).expand_as(z)
    kind = encoder.config.similarity
    rewards = visual_reward(z, z0, z_goal.expand_as(z), cfg.reward, cfg.alpha, kind).numpy()
    return score_out_of_bounds(rewards, infos, cfg.reward, cfg.out_of_bounds) + reach


def _save_grasp_picture(env: ProxyEnv, cfg: TrainProxyConfig, path: Path) -> None:
    env.reset(seed=cfg.seed)
    viewer = CameraRenderer(env.model, [cfg.camera], RenderSettings(cfg.video_size, cfg.video_size), [])
    try:
        image = viewer.rgb(env.data, cfg.camera, hide_agent=True)
    finally:
        viewer.close()
    Image.fromarray(draw_grasps(image, env.model, env.data, cfg.camera, env.grasps)).save(path)


def _plot_history(history: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [row["steps"] for row in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, [row["mean_return"] for row in history], color="tab:blue")
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean episode return (visual reward)", color="tab:blue")
    twin = ax.twinx()
    twin.plot(steps, [row["success_rate"] for row in history], color="tab:green", label="success")
    if all("reach_rate" in row for row in history):  # histories before it was recorded lack it
        reach = [row["reach_rate"] for row in history]
        twin.plot(steps, reach, color="tab:orange", linestyle="--", label="reached the object")
        twin.legend(loc="center right", fontsize=8)
    twin.set_ylabel("share of training episodes")
    twin.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
