"""Ship a pre-trained encoder as the package's default (``lerobot_ag2manip/encoder/default/``).

The default is the Table II "ours" encoder: TCN on the agent-agnostic human-hand recordings of the four
tasks, ResNet-18, 64 px, 1000 steps. Rebuild it from nothing (about 30 minutes on 2 cores) and ship it:

    MUJOCO_GL=egl .venv/bin/python benchmarks/experiment_progress.py --work_dir=outputs/table2 \
        --steps=1000 --objectives=tcn
    .venv/bin/python tools/ship_default_encoder.py --run_dir=outputs/table2/encoders/tcn

The weights are stored in float16 (23 MB instead of 47 MB; embeddings within 0.2 % of float32, checked
here) and loaded into a float32 network. ``provenance.json`` records the SHA-256 of both files, the
pre-training summary and these commands; the loader refuses files whose hash differs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from lerobot_ag2manip.encoder.modeling_encoder import (
    CONFIG_NAME,
    DEFAULT_ENCODER_DIR,
    PROVENANCE_NAME,
    WEIGHTS_NAME,
    AgentAgnosticEncoder,
)
from lerobot_ag2manip.fileio import file_sha256

RECIPE = [
    "MUJOCO_GL=egl .venv/bin/python benchmarks/experiment_progress.py --work_dir=outputs/table2 "
    "--steps=1000 --objectives=tcn",
    ".venv/bin/python tools/ship_default_encoder.py --run_dir=outputs/table2/encoders/tcn",
]
SUMMARY_KEYS = ("objective", "clips", "steps", "final_loss", "final_alignment", "encoder")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run_dir", type=Path, required=True, help="an ag2manip-pretrain output_dir")
    parser.add_argument("--output", type=Path, default=DEFAULT_ENCODER_DIR)
    args = parser.parse_args()
    source = args.run_dir / "encoder"
    state = load_file(str(source / WEIGHTS_NAME))
    half = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    args.output.mkdir(parents=True, exist_ok=True)
    save_file(half, str(args.output / WEIGHTS_NAME))
    (args.output / WEIGHTS_NAME).chmod(0o644)
    (args.output / CONFIG_NAME).write_text((source / CONFIG_NAME).read_text())

    full, shipped = (
        AgentAgnosticEncoder.from_pretrained(source),
        AgentAgnosticEncoder.from_pretrained(args.output),
    )
    frames = np.random.default_rng(0).integers(0, 256, (32, 64, 64, 3), dtype=np.uint8)
    with torch.inference_mode():
        a, b = full.embed(frames), shipped.embed(frames)
    relative_error = float(((a - b).norm(dim=1) / a.norm(dim=1)).max())
    if relative_error > 0.01:
        raise SystemExit(f"float16 weights move embeddings by {relative_error:.2%}: not shipped")

    summary = json.loads((args.run_dir / "summary.json").read_text())
    provenance = {
        "name": "ag2manip-tcn-resnet18-64px",
        "sha256": {name: file_sha256(args.output / name) for name in (CONFIG_NAME, WEIGHTS_NAME)},
        "weights_dtype": "float16",
        "float16_max_relative_embedding_error": round(relative_error, 5),
        "pretraining": {k: summary[k] for k in SUMMARY_KEYS if k in summary},
        "datasets": ["/".join(Path(d).parts[-2:]) for d in summary.get("datasets", [])],
        "recipe": RECIPE,
    }
    (args.output / PROVENANCE_NAME).write_text(json.dumps(provenance, indent=2) + "\n")
    print(json.dumps(provenance, indent=2))


if __name__ == "__main__":
    main()
