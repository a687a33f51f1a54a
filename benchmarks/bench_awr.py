"""Speed of the ag2manip_awr policy next to LeRobot's ACT, in one run on the same dataset and machine:

- training samples/s inside ``lerobot-train`` (LeRobot's own ``smp/s`` log, median over the log windows
  after the first), for ag2manip_awr (frozen encoder backbone), ag2manip_awr with a trainable ResNet-18,
  the small ACT of the Table III experiment and ACT at its defaults;
- ``select_action`` latency on the CPU when a new chunk is predicted (queue emptied before every call):
  median and p95 over ``--calls`` calls, batch 1;
- (``--sections=loader``) where a training sample's time goes in LeRobot's data loader: ``dataset[i]``
  samples/s at random indices (one process, the 10-action chunk as ag2manip_awr asks for it) on the
  recording, on a copy without its video (LeRobot's ``remove_feature``: what removing all decoding could
  give at most) and on a copy with the frozen backbone's features in the frame rows instead of the video
  (LeRobot's ``modify_features``).

    MUJOCO_GL=egl python benchmarks/bench_awr.py --dataset=outputs/table3/demos/PushDrawer \
        --encoder=outputs/table2/encoders/tcn/encoder
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import lerobot_ag2manip  # noqa: F401  first: it sets MUJOCO_GL=egl before anything imports mujoco

# isort: split
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata  # noqa: E402
from lerobot.policies.act.configuration_act import ACTConfig  # noqa: E402
from lerobot.policies.factory import make_policy, make_pre_post_processors  # noqa: E402

from lerobot_ag2manip.policies.ag2manip_awr import Ag2ManipAWRConfig  # noqa: E402

BIN = Path(sys.executable).parent
SMALL_ACT = {
    "pretrained_backbone_weights": None,
    "dim_model": 128,
    "n_heads": 4,
    "dim_feedforward": 512,
    "n_encoder_layers": 2,
    "n_decoder_layers": 1,
    "chunk_size": 10,
    "n_action_steps": 5,
}


def variants(encoder: str, cache: str) -> dict[str, tuple[object, list[str]]]:
    """name -> (policy config for the latency test, lerobot-train flags)."""
    awr = {"encoder_path": encoder, "progress_cache_dir": cache, "device": "cpu"}
    small_act_flags = [f"--policy.{k}={'null' if v is None else v}" for k, v in SMALL_ACT.items()]
    return {
        "ag2manip_awr (frozen encoder)": (
            Ag2ManipAWRConfig(**awr),
            ["--policy.type=ag2manip_awr", f"--policy.encoder_path={encoder}",
             f"--policy.progress_cache_dir={cache}"],
        ),
        "ag2manip_awr (trainable ResNet-18)": (
            Ag2ManipAWRConfig(**awr, vision_backbone="resnet18", freeze_backbone=False),
            ["--policy.type=ag2manip_awr", f"--policy.encoder_path={encoder}",
             f"--policy.progress_cache_dir={cache}", "--policy.vision_backbone=resnet18",
             "--policy.freeze_backbone=false"],
        ),
        "ACT (small, as in Table III)": (
            ACTConfig(device="cpu", **SMALL_ACT),
            ["--policy.type=act", *small_act_flags],
        ),
        "ACT (defaults)": (
            ACTConfig(device="cpu", pretrained_backbone_weights=None),
            ["--policy.type=act", "--policy.pretrained_backbone_weights=null"],
        ),
    }  # fmt: skip


def train_rate(
    flags: list[str], dataset: Path, steps: int, batch: int, out: Path, threads: int
) -> dict[str, float]:
    """LeRobot's logged samples/s, and its per-step seconds waiting for data and updating the policy, with
    ``threads`` torch intra-op threads in the training process (its 2 data-loader workers beside it)."""
    env = {**os.environ, "WANDB_MODE": "disabled", "OMP_NUM_THREADS": str(threads)}
    proc = subprocess.run(
        [
            str(BIN / "lerobot-train"), f"--dataset.repo_id=local/{dataset.name}",
            f"--dataset.root={dataset}", *flags, "--policy.push_to_hub=false", "--policy.device=cpu",
            f"--steps={steps}",
            f"--batch_size={batch}", f"--log_freq={max(steps // 5, 1)}", f"--save_freq={steps}",
            "--num_workers=2", "--wandb.enable=false", f"--output_dir={out}",
        ],
        capture_output=True, text=True, env=env,
    )  # fmt: skip
    if proc.returncode != 0:
        raise RuntimeError(f"lerobot-train failed:\n{proc.stderr[-3000:]}")
    log = proc.stdout + proc.stderr

    def logged(field: str) -> float:
        values = [float(v) for v in re.findall(rf"{field}:([0-9.]+)", log)]
        return float(np.median(values[1:] if len(values) > 1 else values))

    return {"samples_per_s": logged("smp/s"), "data_s": logged("data_s"), "update_s": logged("updt_s")}


def latency(config, meta, dataset: Path, calls: int) -> tuple[float, float]:
    policy = make_policy(config, ds_meta=meta)
    pre, _ = make_pre_post_processors(config, dataset_stats=meta.stats)
    frame = LeRobotDataset(f"local/{dataset.name}", root=dataset)[0]
    observation = pre({k: v for k, v in frame.items() if k.startswith("observation.")})
    policy.eval()
    times = []
    with torch.inference_mode():
        for i in range(calls + 3):
            policy.reset()  # a new chunk every call: the latency a control loop sees at a chunk boundary
            start = time.perf_counter()
            policy.select_action(observation)
            if i >= 3:  # warm-up
                times.append(time.perf_counter() - start)
    ms = 1e3 * np.array(times)
    return float(np.median(ms)), float(np.percentile(ms, 95))


def loader_rates(dataset: Path, encoder: str, samples: int, work: Path) -> dict:
    """samples/s of ``LeRobotDataset[i]`` on the recording and on two copies without its video."""
    from lerobot.datasets.dataset_tools import modify_features, remove_feature

    from lerobot_ag2manip.policies.ag2manip_awr.modeling_ag2manip_awr import (
        EncoderBackbone,
        dataset_backbone_features,
        load_saved_encoder,
    )

    source = LeRobotDataset(f"local/{dataset.name}", root=dataset)
    cameras = list(source.meta.camera_keys)
    no_video = work / "no_video"
    remove_feature(source, cameras, no_video, repo_id=source.repo_id)
    backbone = EncoderBackbone(load_saved_encoder(encoder, "encoder")).eval()
    with torch.no_grad():
        features = dataset_backbone_features(backbone, source, cameras)
    in_rows = work / "features_in_rows"
    added = {
        f"{key}.features": (values.numpy(), {"dtype": "float32", "shape": [backbone.out_dim], "names": None})
        for key, values in features.items()
    }
    modify_features(source, add_features=added, remove_features=cameras, output_dir=in_rows, repo_id="x/y")
    chunk = {"action": [i / source.fps for i in range(10)]}
    indices = np.random.default_rng(0).integers(0, source.num_frames, samples)
    rows = {}
    for name, root in [
        ("recording (AV1 video)", dataset),
        ("copy without the video", no_video),
        ("copy with backbone features in the rows", in_rows),
    ]:
        reader = LeRobotDataset(f"local/{root.name}", root=root, delta_timestamps=chunk, return_uint8=True)
        reader[0]
        start = time.perf_counter()
        for i in indices:
            reader[int(i)]
        rows[name] = samples / (time.perf_counter() - start)
        print(f"{name:45s} {rows[name]:7.0f} samples/s")
    return {"samples": samples, "samples_per_s": rows}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--encoder", required=True)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--batch_size", type=int, default=32)
    parser.add_argument("--calls", type=int, default=50)
    parser.add_argument("--only", help="comma-separated substrings of the variant names to run")
    parser.add_argument("--sections", default="train,loader", help="'ratios' alone recomputes the ratios")
    parser.add_argument("--samples", type=int, default=400, help="dataset reads per loader measurement")
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_awr.json"))
    args = parser.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    sections = args.sections.split(",")
    results = json.loads(args.output.read_text()) if args.output.is_file() else {}
    results.update({"dataset": str(args.dataset), "batch_size": args.batch_size})
    with tempfile.TemporaryDirectory() as tmp:
        if "loader" in sections:
            results["loader"] = loader_rates(args.dataset, args.encoder, args.samples, Path(tmp))
        if "train" in sections:
            results["rows"] = train_rows(args, Path(tmp))
    add_ratios(results.get("rows", []))
    args.output.write_text(json.dumps(results, indent=2))


def add_ratios(rows: list[dict]) -> None:
    """Each row against the small ACT as LeRobot runs it (one torch thread per core: its faster setting)."""
    small = [r for r in rows if r["policy"].startswith("ACT (small") and r["torch_threads"] == 2]
    for row in rows if small else []:
        row["train_vs_small_act"] = row["train_samples_per_s"] / small[0]["train_samples_per_s"]
        row["select_vs_small_act"] = row["select_ms_median"] / small[0]["select_ms_median"]


def train_rows(args, tmp: Path) -> list[dict]:
    meta = LeRobotDatasetMetadata(f"local/{args.dataset.name}", root=args.dataset)
    rows = []
    for i, (name, (config, flags)) in enumerate(variants(args.encoder, f"{tmp}/cache").items()):
        if args.only and not any(s in name for s in args.only.split(",")):
            continue
        median, p95 = latency(config, meta, args.dataset, args.calls)
        steps = min(args.steps, 20) if "defaults" in name else args.steps  # 3-6 s per step
        # LeRobot's default (one thread per core) next to ours (1), for the two policies of Table III
        for threads in (1, 2) if "frozen" in name or "small" in name else (1,):
            rate = train_rate(flags, args.dataset, steps, args.batch_size, tmp / f"run{i}_{threads}", threads)
            rows.append({"policy": name, "torch_threads": threads,
                         "train_samples_per_s": rate["samples_per_s"], "train_data_s": rate["data_s"],
                         "train_update_s": rate["update_s"], "select_ms_median": median,
                         "select_ms_p95": p95})  # fmt: skip
            print(f"{name:36s} {threads} thread(s): train {rate['samples_per_s']:7.1f} samples/s "
                  f"({rate['data_s']:.3f} s data, {rate['update_s']:.3f} s update per step)   "
                  f"select_action {median:6.1f} ms (p95 {p95:.1f})")  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
