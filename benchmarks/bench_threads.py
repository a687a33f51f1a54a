"""Torch threads in the proxy's PPO loop: one PPO iteration (16 envs x 75 steps rendered and encoded by the
shipped encoder, then PPO's update) at torch intra-op threads 1 and 2, on an otherwise idle machine and
beside another torch job (a process multiplying matrices on 2 threads, as a second experiment or a
``lerobot-eval`` would load the cores). Repeats interleaved, medians, env steps/s.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_threads.py --output benchmarks/results_threads.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from lerobot_ag2manip.encoder.modeling_encoder import load_encoder
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.reward import VisualRewardVecEnv

BUSY = "import torch\ntorch.set_num_threads(2)\na = torch.randn(768, 768)\nwhile True:\n    a @ a\n"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="PushDrawer")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--n_envs", type=int, default=16)
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_threads.json"))
    args = parser.parse_args()
    encoder = load_encoder("default")
    size = encoder.config.image_size
    grasps = ProxyEnv(args.task, "left", size, render_reward=False).grasps
    venv = DummyVecEnv([lambda: ProxyEnv(args.task, "left", size, grasps=grasps)] * args.n_envs)
    venv.seed(0)
    reward = VisualRewardVecEnv(venv, encoder, venv.envs[0].goal_image(0), "shaped", precision="fp32")
    model = PPO(
        "MlpPolicy", VecNormalize(reward), n_steps=75, batch_size=300, n_epochs=10, seed=0, device="cpu"
    )
    rollout = 75 * args.n_envs
    model.learn(rollout)  # warm-up
    rows = []
    for load in ("idle", "beside another job"):
        busy = subprocess.Popen([sys.executable, "-c", BUSY]) if load != "idle" else None
        try:
            rates: dict[int, list[float]] = {1: [], 2: []}
            for _ in range(args.repeats):
                for threads in rates:
                    torch.set_num_threads(threads)
                    start = time.perf_counter()
                    model.learn(rollout, reset_num_timesteps=False)
                    rates[threads].append(rollout / (time.perf_counter() - start))
        finally:
            if busy is not None:
                busy.kill()
                busy.wait()
        one, two = statistics.median(rates[1]), statistics.median(rates[2])
        rows.append(
            {
                "load": load,
                "env_steps_per_s_1_thread": round(one, 1),
                "env_steps_per_s_2_threads": round(two, 1),
                "one_vs_two": round(one / two, 2),
                "all_rates": {str(k): [round(r, 1) for r in v] for k, v in rates.items()},
            }
        )
        print(rows[-1], flush=True)
    venv.close()
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if "model name" in line
        ),
        "unknown",
    )
    args.output.write_text(
        json.dumps({"cpu": cpu, "task": args.task, "repeats": args.repeats, "rows": rows}, indent=2)
    )


if __name__ == "__main__":
    main()
