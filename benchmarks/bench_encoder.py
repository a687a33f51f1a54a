"""Benchmark of the encoder: embedding throughput per architecture and input size, next to the bare
torchvision forward of the same network on the same (already float, normalised) batch in the same run; and
pre-training steps/s (TCN, batch 16 tuples = 48 images, forward + backward + Adam).

    python benchmarks/bench_encoder.py --output benchmarks/results_encoder.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import torchvision

from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.modeling_encoder import AgentAgnosticEncoder
from lerobot_ag2manip.encoder.objectives import embedding_penalty, tcn_loss


def _median_rate(fn, items: int, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return items / statistics.median(times)


def bench_embedding(arch: str, size: int, frames: int, repeats: int) -> dict:
    model = AgentAgnosticEncoder(EncoderConfig(architecture=arch, image_size=size)).eval()
    bare = getattr(torchvision.models, arch)(weights=None).eval()
    uint8 = np.random.default_rng(0).integers(0, 255, (frames, size, size, 3), dtype=np.uint8)
    ready = torch.rand(frames, 3, size, size)

    def bare_forward():
        with torch.no_grad():
            for i in range(0, frames, 32):
                bare(ready[i : i + 32])

    ours = _median_rate(lambda: model.embed(uint8, batch_size=32), frames, repeats)
    reference = _median_rate(bare_forward, frames, repeats)
    return {
        "arch": arch,
        "px": size,
        "frames_s": ours,
        "bare_torchvision_frames_s": reference,
        "ratio": ours / reference,
    }


def bench_training(arch: str, size: int, steps: int) -> dict:
    torch.manual_seed(0)
    model = AgentAgnosticEncoder(EncoderConfig(architecture=arch, image_size=size)).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    frames = torch.randint(0, 255, (16 * 3, size, size, 3), dtype=torch.uint8)
    episode = torch.arange(16)

    def step():
        z = model(model.preprocess(frames)).view(16, 3, -1)
        loss = tcn_loss(*z.unbind(1), episode)[0] + 1e-5 * embedding_penalty(z.flatten(0, 1))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    return {"arch": arch, "px": size, "batch_tuples": 16, "steps_s": _median_rate(step, 1, steps)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--archs", default="resnet18,resnet34,resnet50")
    parser.add_argument("--sizes", default="64,128,224")
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_encoder.json"))
    args = parser.parse_args()
    rows = {
        "machine": {"cpus": torch.get_num_threads(), "torch": torch.__version__},
        "embedding": [],
        "training": [],
    }
    for arch in args.archs.split(","):
        for size in map(int, args.sizes.split(",")):
            rows["embedding"].append(bench_embedding(arch, size, args.frames, args.repeats))
            print(rows["embedding"][-1], flush=True)
    for arch, size in (("resnet18", 64), ("resnet18", 128), ("resnet50", 128)):
        rows["training"].append(bench_training(arch, size, args.repeats))
        print(rows["training"][-1], flush=True)
    args.output.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
