"""Benchmark of the proxy agent (issue: proxy agent, interactable regions, shaped visual reward, PPO).

Measures, in one run on this machine, per task:
  1. control steps/s of ``ProxyEnv`` without rendering, next to bare ``mj_step`` (same model, same substeps);
  2. a bare ``mujoco.Renderer`` render of the reward camera, and ``ProxyEnv.step`` with its reward image;
  3. the bare encoder (``embed``) on a batch of ``--n_envs`` reward images, fp32 and bf16 autocast;
  4. the full loop PPO sees: ``--n_envs`` envs in a ``DummyVecEnv`` wrapped by ``VisualRewardVecEnv``
     (render all, encode in one forward pass, Eq. 4), in env steps/s, with the encoder in fp32 and bf16,
     every frame rendered and encoded, and (the default) with frames of a still scene reused — under random
     actions, so the reuse share here is not the one of a training run (``frames_encoded`` in summary.json);
  5. grasp detection (fused depth point cloud + antipodal sampling) without the cache.
Each rate is the median of ``--repeats`` runs (these machines are noisy). The wall time to first success per
task comes from the Table I runs (``benchmarks/experiment_proxy.py``).

    MUJOCO_GL=egl python benchmarks/bench_proxy.py --encoder=DIR --output benchmarks/results_proxy.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import lerobot_ag2manip  # noqa: F401  first: it sets MUJOCO_GL=egl before anything imports mujoco

# isort: split
import mujoco
import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.modeling_encoder import load_encoder, random_encoder
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.reward import VisualRewardVecEnv

TASKS = ("PushDrawer", "CloseCabinet", "PickBag", "MoveBasket")


def median_rate(fn, n: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        rates.append(n / (time.perf_counter() - start))
    return statistics.median(rates)


def bench_task(task: str, encoder, args) -> dict:
    rng = np.random.default_rng(0)
    size = encoder.config.image_size
    plain = ProxyEnv(task, args.camera, size, render_reward=False)
    plain.reset(seed=0)
    m, d = plain.model, plain.data
    bare_step = median_rate(lambda: mujoco.mj_step(m, d, nstep=plain.n_substeps), 300, args.repeats)

    def env_step(env):
        def step():
            _, _, _, truncated, _ = env.step(rng.uniform(-1, 1, 3))
            if truncated:
                env.reset(seed=int(rng.integers(1 << 30)))

        return step

    plain.reset(seed=0)
    proxy_step = median_rate(env_step(plain), 300, args.repeats)
    renderer = mujoco.Renderer(m, size, size)
    option = mujoco.MjvOption()

    def bare_render():
        renderer.update_scene(d, camera=args.camera, scene_option=option)
        renderer.render()

    render_rate = median_rate(bare_render, 300, args.repeats)
    renderer.close()
    plain.close()
    rendering = ProxyEnv(task, args.camera, size, reuse_static_frames=False)
    rendering.reset(seed=0)
    proxy_render_step = median_rate(env_step(rendering), 300, args.repeats)
    images = np.stack([rendering.reward_image() for _ in range(args.n_envs)])
    rendering.close()

    encode_fp32 = median_rate(lambda: encoder.embed(images), 20, args.repeats) * args.n_envs

    def encode_bf16():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            encoder.embed(images)

    encode_bf16_rate = median_rate(encode_bf16, 20, args.repeats) * args.n_envs

    grasps = ProxyEnv(task, args.camera, size, render_reward=False).grasps
    full = {}
    for precision, reuse in (("fp32", False), ("bf16", False), ("bf16", True)):
        make = lambda r=reuse: ProxyEnv(task, args.camera, size, grasps=grasps, reuse_static_frames=r)  # noqa: E731
        venv = DummyVecEnv([make] * args.n_envs)
        venv.seed(0)
        wrapped = VisualRewardVecEnv(venv, encoder, venv.envs[0].goal_image(0), "shaped", precision=precision)
        wrapped.reset()
        step = lambda w=wrapped: w.step(rng.uniform(-1, 1, (args.n_envs, 3)))  # noqa: E731
        full[precision, reuse] = median_rate(step, 40, args.repeats) * args.n_envs
        venv.close()
    with tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        detected = ProxyEnv(task, args.camera, size, render_reward=False, cache_dir=cache)
        detect_s = time.perf_counter() - start
        start = time.perf_counter()
        ProxyEnv(task, args.camera, size, render_reward=False, cache_dir=cache)
        cached_s = time.perf_counter() - start
    row = {
        "task": task,
        "n_substeps": plain.n_substeps,
        "bare_mj_step_control_steps_per_s": round(bare_step, 1),
        "proxy_env_steps_per_s": round(proxy_step, 1),
        "proxy_vs_bare_mj_step": round(proxy_step / bare_step, 3),
        "bare_render_per_s": round(render_rate, 1),
        "proxy_env_with_reward_image_steps_per_s": round(proxy_render_step, 1),
        "bare_encoder_frames_per_s_fp32": round(encode_fp32, 1),
        "bare_encoder_frames_per_s_bf16": round(encode_bf16_rate, 1),
        "visual_reward_vec_env_steps_per_s_fp32": round(full["fp32", False], 1),
        "visual_reward_vec_env_steps_per_s_bf16": round(full["bf16", False], 1),
        "visual_reward_vec_env_steps_per_s_bf16_reuse_static": round(full["bf16", True], 1),
        "visual_reward_fp32_vs_bare_encoder_fp32": round(full["fp32", False] / encode_fp32, 3),
        "grasp_detection_s": round(detect_s, 2),
        "grasp_env_build_from_cache_s": round(cached_s, 2),
        "grasps": len(detected.grasps),
    }
    print(json.dumps(row))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--encoder", default=None, help="saved encoder dir (default: random ResNet-18, 64 px)"
    )
    parser.add_argument("--camera", default="front")
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--n_envs", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_proxy.json"))
    args = parser.parse_args()
    if args.encoder:
        encoder = load_encoder(args.encoder)
    else:
        encoder = random_encoder(EncoderConfig(image_size=64, embedding_dim=1024))
    rows = [bench_task(task, encoder, args) for task in args.tasks.split(",")]
    result = {
        "machine": f"{os.cpu_count()} CPUs, torch {torch.__version__}, {torch.get_num_threads()} threads",
        "encoder": args.encoder or "random resnet18 64 px",
        "camera": args.camera,
        "n_envs": args.n_envs,
        "repeats": args.repeats,
        "rows": rows,
    }
    args.output.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
