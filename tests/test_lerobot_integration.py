"""LeRobot's own CLIs drive the package with no extra flags: plugin discovery, lerobot-train, lerobot-eval."""

import json
import shutil
import sys

import pytest
from cli import run_cli, train_tiny

from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.learn.pipeline import failure_causes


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
    out = run_cli([sys.executable, "-c", code], tmp_path).stdout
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
    checkpoint, _ = train_tiny(data, "local/ag2manip_PushDrawer", tmp_path / "train", tmp_path)
    eval_dir = tmp_path / "eval"
    run_cli(
        [
            "lerobot-eval",
            f"--policy.path={checkpoint}",
            "--env.type=ag2manip",
            "--env.task=PushDrawer",
            "--env.camera=front",
            "--env.observation_height=64",
            "--env.observation_width=64",
            "--env.episode_length=40",
            "--eval.n_episodes=3",
            "--eval.batch_size=2",
            "--seed=7",
            "--policy.device=cpu",
            f"--output_dir={eval_dir}",
            f"--env.diagnosis_dir={eval_dir / 'episodes'}",
        ],
        tmp_path,
    )
    info = json.loads((eval_dir / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 3
    # Every episode traced in its AsyncVectorEnv worker, by reset seed (the last batch runs a 4th).
    failures = failure_causes(eval_dir / "episodes", info, start_seed=7)
    assert failures["episodes"] == 3 and failures["agrees_with_lerobot"]
    assert sum(failures["causes"].values()) == failures["failures"]
    assert {p.name for p in (eval_dir / "episodes").glob("*.json")} >= {
        f"episode_seed{s}.json" for s in (7, 8, 9)
    }
    videos = list((eval_dir / "videos").rglob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000
    shutil.rmtree(tmp_path)
