"""Running LeRobot's own console scripts from tests (real processes, offline)."""

import os
import subprocess
import sys
from pathlib import Path

from lerobot_ag2manip.fileio import normal_scheduling

BIN = Path(sys.executable).parent


def run_cli(
    cmd: list[str], cwd: Path, timeout: float = 600, check: bool = True
) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "WANDB_MODE": "disabled"}
    normal_scheduling()  # a video encoded in this process must not make the child real-time
    proc = subprocess.run(
        [str(BIN / cmd[0]), *cmd[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0 or not check, (
        f"{cmd[0]} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    )
    return proc


TINY_ACT = [
    "--policy.type=act",
    "--policy.pretrained_backbone_weights=null",
    "--policy.dim_model=64",
    "--policy.n_heads=2",
    "--policy.dim_feedforward=128",
    "--policy.n_encoder_layers=1",
    "--policy.n_decoder_layers=1",
    "--policy.chunk_size=10",
    "--policy.n_action_steps=10",
]


def train_tiny(
    dataset_root: Path, repo_id: str, output_dir: Path, cwd: Path, policy_flags: list[str] = TINY_ACT
) -> tuple[Path, subprocess.CompletedProcess]:
    """A few steps of a very small policy (in-tree ACT by default) with lerobot-train; returns the
    checkpoint directory and the finished process (its log)."""
    proc = run_cli(
        [
            "lerobot-train",
            f"--dataset.repo_id={repo_id}",
            f"--dataset.root={dataset_root}",
            *policy_flags,
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            "--batch_size=4",
            "--steps=3",
            "--save_freq=3",
            "--num_workers=0",
            "--wandb.enable=false",
            f"--output_dir={output_dir}",
        ],
        cwd,
    )
    checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
    assert (checkpoint / "model.safetensors").is_file()
    return checkpoint, proc
