"""Which way the visual reward points at the start, per task and camera.

The objects are put on the straight line from a reset's start state to the task's solved state (joint
values and free-body positions interpolated, ``f`` = 0 the start, 1 solved) and beyond the start the other
way (``f`` < 0, joints clipped to their range), rendered agent-free from each camera and scored by the
shipped encoder's progress toward the goal image (0 at the start, 1 at the goal; what Eq. 4 transforms).
``slope`` = progress(+0.1) - progress(-0.15): below zero, a step away from the goal scores above the first
step toward it, and the reward points PPO the wrong way where it starts. Three reset seeds, means.
``--signals`` scores the same images by other features, progress computed alike (L2): ``layer3`` /
``layer4``, the encoder trunk's feature map after that stage (no pooling: where things are is kept), and
``pixels``, the images themselves.

    MUJOCO_GL=egl .venv/bin/python benchmarks/reward_start_slope.py  # benchmarks/results_start_slope.json
    MUJOCO_GL=egl .venv/bin/python benchmarks/reward_start_slope.py --signals=embedding,layer4,layer3,pixels \
      --output=benchmarks/results_start_slope_signals.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import mujoco
import numpy as np
import torch

from lerobot_ag2manip.encoder.modeling_encoder import load_encoder
from lerobot_ag2manip.encoder.objectives import progress_fraction
from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.policies.ag2manip_awr.modeling_ag2manip_awr import EncoderBackbone
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.reward import embed
from lerobot_ag2manip.sim.tasks import apply_solved_state, register_task_file

ROOT = Path(__file__).parent.parent
FRACTIONS = (-0.3, -0.15, 0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)
TASKS = "PushDrawer,CloseCabinet,PickBag,MoveBasket," + ",".join(
    str(p.relative_to(ROOT)) for p in sorted((ROOT / "examples" / "tasks").glob("*.yaml"))
)


def joint_limits(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(nq,) lower and upper bounds of the limited hinge and slide joints' qpos, +-inf elsewhere."""
    low, high = np.full(model.nq, -np.inf), np.full(model.nq, np.inf)
    for j in range(model.njnt):
        one_dof = model.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
        if model.jnt_limited[j] and one_dof:
            low[model.jnt_qposadr[j]], high[model.jnt_qposadr[j]] = model.jnt_range[j]
    return low, high


def features(encoder, images: np.ndarray, signal: str) -> torch.Tensor:
    """(N, D) what ``signal`` scores uint8 images (N, S, S, 3) by."""
    if signal == "embedding":
        return embed(encoder, images, "fp32")
    if signal == "pixels":
        return torch.as_tensor(images).flatten(1).float() / 255.0
    backbone = EncoderBackbone(encoder, spatial_layer=int(signal[-1])).eval()
    with torch.no_grad():
        return backbone(encoder.preprocess(images))


SIGNALS = ("embedding", "layer3", "layer4", "pixels")


def progress_along_path(env: ProxyEnv, encoder, seed: int, signals: list[str]) -> dict[str, np.ndarray]:
    """Per signal, (len(FRACTIONS),) the progress at each point of reset ``seed``'s start -> solved line."""
    m, d = env.model, env.data
    env.reset(seed=seed)
    start = d.qpos.copy()
    scratch = mujoco.MjData(m)
    scratch.qpos[:] = start
    apply_solved_state(m, scratch, env.task_spec)
    low, high = joint_limits(m)
    images = []
    for f in FRACTIONS:
        d.qpos[:] = np.clip(start + f * (scratch.qpos - start), low, high)
        mujoco.mj_forward(m, d)
        images.append(env.reward_image())
    out = {}
    for signal in signals:
        z = features(encoder, np.stack(images), signal)
        z_goal = features(encoder, env.goal_image(seed)[None], signal).expand_as(z)
        z_start = z[FRACTIONS.index(0.0)][None].expand_as(z)
        kind = encoder.config.similarity if signal == "embedding" else "l2"
        out[signal] = progress_fraction(z, z_start, z_goal, kind).numpy().ravel()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--tasks", default=TASKS, help="built-in task names or task YAML files, comma-separated"
    )
    parser.add_argument("--cameras", default="left,front,right")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--signals", default="embedding", help=f"comma-separated, of {SIGNALS}")
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_start_slope.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoder = load_encoder("default")
    seeds = [int(s) for s in args.seeds.split(",")]
    signals = args.signals.split(",")
    if unknown := sorted(set(signals) - set(SIGNALS)):
        raise SystemExit(f"--signals: unknown {unknown}: expected some of {list(SIGNALS)}")
    rows = []
    for task in args.tasks.split(","):
        name = register_task_file(task).name if task.endswith(".yaml") else task
        for camera in args.cameras.split(","):
            env = ProxyEnv(name, camera, encoder.config.image_size, grasp_seed=0)
            try:
                paths = [progress_along_path(env, encoder, seed, signals) for seed in seeds]
            finally:
                env.close()
            for signal in signals:
                progress = np.mean([path[signal] for path in paths], axis=0)
                at = dict(zip(FRACTIONS, progress.tolist(), strict=True))
                slope = at[0.1] - at[-0.15]
                row = {
                    "task": name,
                    "camera": camera,
                    "signal": signal,
                    "progress": at,
                    "slope": round(slope, 3),
                }
                rows.append(row)
                print(
                    f"{name:13s} {camera:6s} {signal:9s} slope {slope:+.3f}  "
                    + "  ".join(f"{f:+.2f}:{p:+.2f}" for f, p in at.items())
                )
    results = {
        "fractions": FRACTIONS,
        "seeds": seeds,
        "rows": rows,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))
    cameras = args.cameras.split(",")
    lines = [
        "| task | signal | " + " | ".join(f"slope from {c}" for c in cameras) + " |",
        "|---" * (2 + len(cameras)) + "|",
    ]
    for task in dict.fromkeys(r["task"] for r in rows):
        for signal in signals:
            slopes = {r["camera"]: r["slope"] for r in rows if r["task"] == task and r["signal"] == signal}
            lines.append(f"| {task} | {signal} | " + " | ".join(f"{slopes[c]:+.2f}" for c in cameras) + " |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
