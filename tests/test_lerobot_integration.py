"""LeRobot's own CLIs drive the package with no extra flags: plugin discovery, lerobot-train, lerobot-eval."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_ag2manip.datasets.recorder import record

BIN = Path(sys.executable).parent


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "WANDB_MODE": "disabled"}
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{cmd[0]} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def test_lerobot_discovers_the_env_plugin_by_distribution_name(tmp_path):
    code = (
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "assert 'ag2manip' not in EnvConfig.get_known_choices()\n"
        "register_third_party_plugins()\n"
        "from lerobot.envs.factory import make_env_config\n"
        "cfg = make_env_config('ag2manip', task='CloseCabinet', camera='front,right')\n"
        "print(sorted(cfg.features_map.values()))\n"
    )
    out = _run([sys.executable, "-c", code], tmp_path).stdout
    assert "observation.images.right" in out and "observation.state" in out


def test_env_config_builds_vector_envs():
    from lerobot.envs.factory import make_env

    from lerobot_ag2manip.sim.lerobot_env import Ag2ManipEnvConfig

    cfg = Ag2ManipEnvConfig(task="PickBag", camera="left", observation_height=64, observation_width=64)
    envs = make_env(cfg, n_envs=2)
    vec = envs["ag2manip"][0]
    try:
        obs, _ = vec.reset(seed=0)
        assert obs["pixels"]["left"].shape == (2, 64, 64, 3)
        assert list(vec.call("task_description")) == ["pick up the bag by its handle"] * 2
        assert vec.call("_max_episode_steps")[0] == 240
    finally:
        vec.close()
    with pytest.raises(ValueError, match="unknown camera 'top'"):
        Ag2ManipEnvConfig(camera="top")


@pytest.mark.slow
def test_lerobot_train_then_lerobot_eval(tmp_path):
    data = tmp_path / "data"
    record("PushDrawer", 2, data, cameras="front", image_height=64, image_width=64, progress=False)
    train_dir = tmp_path / "train"
    _run(
        [
            str(BIN / "lerobot-train"),
            "--dataset.repo_id=local/ag2manip_PushDrawer",
            f"--dataset.root={data}",
            "--policy.type=act",
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            "--policy.pretrained_backbone_weights=null",
            "--policy.dim_model=64",
            "--policy.n_heads=2",
            "--policy.dim_feedforward=128",
            "--policy.n_encoder_layers=1",
            "--policy.n_decoder_layers=1",
            "--policy.chunk_size=10",
            "--policy.n_action_steps=10",
            "--batch_size=4",
            "--steps=3",
            "--save_freq=3",
            "--num_workers=0",
            "--wandb.enable=false",
            f"--output_dir={train_dir}",
        ],
        tmp_path,
    )
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    assert (checkpoint / "model.safetensors").is_file()
    eval_dir = tmp_path / "eval"
    _run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={checkpoint}",
            "--env.type=ag2manip",
            "--env.task=PushDrawer",
            "--env.camera=front",
            "--env.observation_height=64",
            "--env.observation_width=64",
            "--env.episode_length=40",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={eval_dir}",
        ],
        tmp_path,
    )
    info = json.loads((eval_dir / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
    videos = list((eval_dir / "videos").rglob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000
    shutil.rmtree(tmp_path)
