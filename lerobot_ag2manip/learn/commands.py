"""The command lines that ``ag2manip-learn`` runs (``lerobot-train``, ``lerobot-eval``) and prints for the
arm (``lerobot-rollout``, ``ag2manip-replay-record``); the studies of the policy run the same ones."""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from pathlib import Path

from lerobot_ag2manip.learn.config import EvalStageSettings, PolicyStageSettings
from lerobot_ag2manip.policies.ag2manip_awr.configuration_ag2manip_awr import Ag2ManipAWRConfig

EPISODES_DIR = "episodes"  # eval/episodes/: every evaluation episode's trace, failure cause and key frames


def policy_train_args(
    policy: PolicyStageSettings,
    *,
    dataset: Path,
    repo_id: str,
    encoder: Path,
    progress_root: Path,
    progress_camera: str,
    goal_image: Path,
    device: str,
    output_dir: Path,
    job_name: str,
    log_freq: int,
) -> list[str]:
    """``lerobot-train`` flags for ``ag2manip_awr`` on a retargeted dataset: the learn command's stage 5, and
    what a study of the policy's settings runs (``policy.extra_args`` last, so they win)."""
    return [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={dataset}",
        "--policy.type=ag2manip_awr",
        f"--policy.encoder_path={encoder}",
        f"--policy.progress_root={progress_root}",
        f"--policy.progress_camera={progress_camera}",
        f"--policy.goal_image={goal_image}",
        f"--policy.weighting={policy.weighting}",
        f"--policy.awr_temperature={policy.awr_temperature}",
        f"--policy.advantage_progress={policy.advantage_progress}",
        f"--policy.optimizer_lr={policy.learning_rate}",
        f"--policy.lr_schedule={policy.lr_schedule}",
        f"--policy.chunk_size={policy.chunk_size}",
        f"--policy.n_action_steps={policy.n_action_steps}",
        f"--policy.state_noise={policy.state_noise}",
        f"--policy.absolute_action_dims=[{','.join(map(str, policy.absolute_action_dims))}]",
        "--policy.push_to_hub=false",
        f"--policy.device={device}",
        f"--steps={policy.steps}",
        f"--batch_size={policy.batch_size}",
        f"--save_freq={policy.save_freq}",
        f"--log_freq={log_freq}",
        f"--num_workers={policy.num_workers}",
        f"--seed={policy.seed}",
        "--wandb.enable=false",
        f"--job_name={job_name}",
        f"--output_dir={output_dir}",
        *policy.extra_args.split(),
    ]


def policy_torch_threads(policy: PolicyStageSettings) -> int | None:
    """A frozen backbone leaves a small head to train: one torch thread beside the data-loader workers
    trains it 1.55x faster than one per core; a trained backbone wants them all (BENCHMARKS.md). The
    backbone is frozen unless ``extra_args`` unfreeze it (the last ``--policy.freeze_backbone`` wins)."""
    frozen = Ag2ManipAWRConfig.freeze_backbone
    for arg in shlex.split(policy.extra_args):
        name, _, value = arg.partition("=")
        if name == "--policy.freeze_backbone":
            frozen = value.strip().lower() not in ("false", "0", "no")
    return 1 if frozen else None


def policy_eval_args(
    checkpoint: str | Path,
    *,
    task: str,
    task_file: Path | None,
    cameras: Sequence[str],
    image_size: int,
    ev: EvalStageSettings,
    device: str,
    output_dir: Path,
    job_name: str,
) -> list[str]:
    """``lerobot-eval`` flags for a checkpoint in the simulated task, every episode traced into
    ``output_dir/episodes`` (its failure cause)."""
    return [
        f"--policy.path={checkpoint}",
        "--env.type=ag2manip",
        f"--env.task={task}",
        *([f"--env.task_file={Path(task_file).resolve()}"] if task_file else []),
        f"--env.camera={','.join(cameras)}",
        f"--env.observation_height={image_size}",
        f"--env.observation_width={image_size}",
        f"--eval.n_episodes={ev.episodes}",
        f"--eval.batch_size={min(ev.batch_size, ev.episodes)}",
        f"--seed={ev.seed}",
        f"--policy.device={device}",
        f"--job_name={job_name}",
        f"--output_dir={output_dir}",
        f"--env.diagnosis_dir={output_dir / EPISODES_DIR}",
        *([f"--env.episode_length={ev.episode_length}"] if ev.episode_length else []),
    ]


def _fr3_flags(cameras: Sequence[str], size: int) -> str:
    opencv = ", ".join(
        f"{camera}: {{type: opencv, index_or_path: {index}, width: {size}, height: {size}, fps: 30}}"
        for index, camera in enumerate(cameras)
    )
    return f'--robot.type=franka_fr3 --robot.ip=172.16.0.2 --robot.cameras="{{{opencv}}}"'


def deploy_command(checkpoint: str, cameras: Sequence[str], image_size: int, description: str) -> str:
    """``lerobot-rollout`` of the trained policy on the FR3."""
    return (
        f"lerobot-rollout --strategy.type=base --policy.path={checkpoint} {_fr3_flags(cameras, image_size)} "
        f'--task="{description}" --duration=30'
    )


def replay_record_command(dataset: Path, output_dir: Path, cameras: Sequence[str], image_size: int) -> str:
    """``ag2manip-replay-record`` of the retargeted episodes on the FR3: a dataset of its real cameras."""
    return (
        f"ag2manip-replay-record --dataset_root={dataset} --output_dir={output_dir} "
        f"{_fr3_flags(cameras, image_size)}"
    )
