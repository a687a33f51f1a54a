"""Pictures of one retargeted episode: the proxy rollout and the FR3 execution side by side as a video, and
the held object's path under both."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from lerobot_ag2manip.images import write_video
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory
from lerobot_ag2manip.retarget.execute import JointTrajectoryPlayer
from lerobot_ag2manip.retarget.planner import RetargetPlan
from lerobot_ag2manip.sim.env import Ag2ManipEnv


def proxy_frames(trajectory: ProxyTrajectory, camera: str, size: int) -> list[np.ndarray]:
    """The trajectory replayed kinematically (sphere visible) from ``camera``, one frame per state."""
    env = ProxyEnv(trajectory.task, camera, size, grasps=trajectory.grasps, render_reward=False)
    try:
        env.reset(seed=trajectory.seed)
        m, d = env.model, env.data
        adr = [int(m.joint(name).qposadr[0]) for name in trajectory.joint_names]
        frames = []
        for row in range(trajectory.steps + 1):
            d.qpos[env.proxy_qpos] = trajectory.sphere_pos[row]
            column = 0
            for a, width in zip(adr, trajectory.joint_qpos_width, strict=True):
                d.qpos[a : a + width] = trajectory.joint_qpos[row, column : column + width]
                column += width
            mujoco.mj_kinematics(m, d)
            frames.append(env.render())
        return frames
    finally:
        env.close()


def fr3_episode(
    trajectory: ProxyTrajectory, plan: RetargetPlan, camera: str, size: int, fps: int, body: str
) -> tuple[list[np.ndarray], np.ndarray]:
    """The plan played in the FR3 env: frames from ``camera`` and the held body's positions (T+1, 3)."""
    env = Ag2ManipEnv(trajectory.task, [camera], size, size, control_hz=fps)
    try:
        obs, _ = env.reset(seed=trajectory.seed)
        held = env.model.body(body).id
        frames, path = [obs["pixels"][camera]], [env.data.xpos[held].copy()]
        player = JointTrajectoryPlayer(plan.actions)
        for _ in range(env.task_spec.episode_steps):
            obs, _, terminated, _, _ = env.step(player.act())
            frames.append(obs["pixels"][camera])
            path.append(env.data.xpos[held].copy())
            if terminated:
                break
        return frames, np.asarray(path)
    finally:
        env.close()


def write_pictures(
    out: Path, trajectory: ProxyTrajectory, plan: RetargetPlan, camera: str, size: int, fps: int
) -> None:
    """``retarget.mp4`` (proxy | FR3, at the FR3's rate) and ``object_path.png`` in ``out``."""
    proxy = proxy_frames(trajectory, camera, size)
    fr3, fr3_path = fr3_episode(trajectory, plan, camera, size, fps, plan.held_body)
    dt = 1.0 / fps
    frames = []
    for k in range(max(len(fr3), round(len(proxy) * trajectory.control_dt / dt))):
        left = proxy[min(len(proxy) - 1, int(k * dt / trajectory.control_dt))]
        frames.append(np.concatenate([left, fr3[min(len(fr3) - 1, k)]], axis=1))
    write_video(frames, out / "retarget.mp4", fps=fps)
    index = trajectory.body_names.index(plan.held_body)
    _plot_paths(
        trajectory.body_pos[:, index],
        trajectory.control_dt,
        fr3_path,
        dt,
        out / "object_path.png",
        trajectory,
    )


def _plot_paths(proxy: np.ndarray, proxy_dt: float, fr3: np.ndarray, fr3_dt: float, path: Path, trajectory):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
    axes[0].plot(proxy[:, 0], proxy[:, 1], color="tab:pink", label="proxy")
    axes[0].plot(fr3[:, 0], fr3[:, 1], color="tab:blue", label="FR3 (retargeted)")
    axes[0].set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=8)
    axes[0].set_title("held body, seen from above", fontsize=9)
    for axis, style in zip("xyz", ("-", "--", ":"), strict=True):
        k = "xyz".index(axis)
        axes[1].plot(np.arange(len(proxy)) * proxy_dt, proxy[:, k] - proxy[0, k], style, color="tab:pink")
        axes[1].plot(np.arange(len(fr3)) * fr3_dt, fr3[:, k] - fr3[0, k], style, color="tab:blue", label=axis)
    axes[1].legend(fontsize=8, title="axis", title_fontsize=8)
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("displacement x, y, z (m)")
    axes[1].set_title(f"{trajectory.task}, seed {trajectory.seed}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
