"""``ag2manip-learn``: the stage records (skip / continue / redo), its input checks, the shipped default
encoder, and (slow) the whole command on a task of one's own, killed during training and rerun."""

import json
import os
import pickle
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from importlib.metadata import entry_points
from pathlib import Path

import draccus
import gymnasium as gym
import numpy as np
import pytest
import yaml
from cli import BIN, run_cli
from PIL import Image

from lerobot_ag2manip.encoder import modeling_encoder
from lerobot_ag2manip.encoder.modeling_encoder import default_encoder_dir, load_encoder
from lerobot_ag2manip.fileio import quiet_dataset_writes
from lerobot_ag2manip.images import read_goal_image
from lerobot_ag2manip.learn.commands import deploy_command, policy_eval_args, policy_torch_threads
from lerobot_ag2manip.learn.config import (
    STAGES,
    EvalStageSettings,
    LearnConfig,
    PolicyStageSettings,
    ProxyStageSettings,
    learn_command,
)
from lerobot_ag2manip.learn.gates import check_enough_episodes, proxy_failure
from lerobot_ag2manip.learn.lerobot_jobs import child_env
from lerobot_ag2manip.learn.pipeline import learn
from lerobot_ag2manip.learn.run import LearnInputError, LearnRun
from lerobot_ag2manip.learn.stages import StageBook, StageError
from lerobot_ag2manip.policies.ag2manip_awr.configuration_ag2manip_awr import Ag2ManipAWRConfig
from lerobot_ag2manip.proxy.config import EncoderSettings, PPOSettings
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.sim import tasks
from lerobot_ag2manip.sim.diagnosis import CAUSES
from lerobot_ag2manip.sim.lerobot_env import Ag2ManipEnvConfig


def test_stage_records_skip_continue_and_redo_downstream(tmp_path):
    book = StageBook(tmp_path)
    (tmp_path / "a").mkdir()
    calls = []

    def work(resume):
        calls.append(resume)
        return {"value": len(calls)}

    first = book.open("a", {"x": 1}, [tmp_path / "a"])
    assert first.status == "fresh" and not (tmp_path / "a").exists()  # no record: an output of unknown origin
    assert book.run(first, work) == {"value": 1}
    again = book.open("a", {"x": 1}, [tmp_path / "a"])
    assert again.status == "done" and again.result == {"value": 1} and again.runs == 1

    def killed(resume):
        calls.append(resume)
        raise KeyboardInterrupt

    downstream = book.open("b", {"upstream": again.key}, [])
    with pytest.raises(KeyboardInterrupt):
        book.run(downstream, killed)
    interrupted = book.open("b", {"upstream": again.key}, [])
    assert interrupted.status == "running" and interrupted.runs == 1
    book.run(interrupted, work)
    assert calls[-1] is True  # the interrupted stage is continued, not restarted

    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "old_output").write_text("x")
    changed = book.open("a", {"x": 2}, [tmp_path / "a"])
    assert changed.status == "fresh" and not (tmp_path / "a").exists()  # other settings: output removed
    assert changed.key != again.key  # so every stage keyed on it is redone as well
    assert book.open("b", {"upstream": changed.key}, []).status == "fresh"

    budgeted = book.open("c", {"x": 1, "minutes": 1}, [], budgets=("minutes",))
    book.run(budgeted, work)
    more = book.open("c", {"x": 1, "minutes": 5}, [], budgets=("minutes",))
    assert more.status == "running" and more.key != budgeted.key  # continued; what follows is redone
    assert book.open("c", {"x": 2, "minutes": 5}, [], budgets=("minutes",)).status == "fresh"


def test_goal_images_of_another_aspect_are_centre_cropped_with_a_warning(tmp_path, caplog):
    image = np.zeros((80, 120, 3), np.uint8)
    image[:, 20:100] = 200  # the centre square
    Image.fromarray(image).save(tmp_path / "wide.png")
    with pytest.raises(ValueError, match="is 120x80 px"):
        read_goal_image(tmp_path / "wide.png", (64, 64, 3), resize=True)
    out = read_goal_image(tmp_path / "wide.png", (64, 64, 3), crop=True)
    assert out.shape == (64, 64, 3) and out.min() == 200
    assert "centre-cropped and resized to 64x64" in caplog.text
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="broken.png cannot be read as an image"):
        read_goal_image(tmp_path / "broken.png", (64, 64, 3), crop=True)


def test_bad_inputs_are_refused_before_any_stage(tmp_path):
    def refused(match, **flags):
        existed = (tmp_path / "out").exists()
        with pytest.raises(LearnInputError, match=match):
            LearnRun(LearnConfig(output_dir=tmp_path / "out", **flags))
        assert (tmp_path / "out").exists() == existed  # nothing written

    refused("unknown task 'OpenFridge'", task="OpenFridge")
    refused("task_file=.*missing.yaml does not exist", task_file=tmp_path / "missing.yaml")
    refused("unknown camera 'top' for task PushDrawer: expected one of", camera="top")
    refused("unknown camera 'top' for task PushDrawer: expected one of", policy_cameras="left,top")
    refused("goal image .*nothing.png does not exist", goal_image=tmp_path / "nothing.png")
    (tmp_path / "text.png").write_text("hello")
    refused("text.png cannot be read as an image", goal_image=tmp_path / "text.png")
    (tmp_path / "enc").mkdir()
    (tmp_path / "enc" / "config.json").write_text("{}")
    refused(
        "--encoder.path=.*enc does not load as an encoder", encoder=EncoderSettings(str(tmp_path / "enc"))
    )
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "dataset").mkdir()  # somebody else's folder: never removed by a stage
    refused("output_dir=.*out exists and is not an ag2manip-learn run")
    assert (tmp_path / "out" / "dataset").is_dir()
    with pytest.raises(ValueError, match="max_attempts=1: expected at least episodes=2"):
        LearnConfig(episodes=2, max_attempts=1)
    with pytest.raises(ValueError, match="policy_cameras='right': expected the reward camera 'left' among"):
        LearnConfig(policy_cameras="right")
    with pytest.raises(ValueError, match="stop_after='deploy': expected one of"):
        LearnConfig(stop_after="deploy")
    for wrong in (0, 21):
        with pytest.raises(ValueError, match=f"min_episodes={wrong}: expected 1 to episodes=20"):
            LearnConfig(episodes=20, min_episodes=wrong)
    with pytest.raises(ValueError, match="proxy.check_every=-1: expected >= 0"):
        ProxyStageSettings(check_every=-1)
    with pytest.raises(ValueError, match="proxy.reward_precision='fp16': expected one of"):
        ProxyStageSettings(reward_precision="fp16")
    with pytest.raises(ValueError, match="policy.state_noise=2.0: expected 0"):
        PolicyStageSettings(state_noise=2.0)
    with pytest.raises(ValueError, match="policy.lr_schedule='linear': expected one of"):
        PolicyStageSettings(lr_schedule="linear")
    with pytest.raises(ValueError, match="policy.advantage_progress='max': expected one of"):
        PolicyStageSettings(advantage_progress="max")
    with pytest.raises(ValueError, match="policy.n_action_steps=10: expected 1 to policy.chunk_size=5"):
        PolicyStageSettings(chunk_size=5)  # the default executes 10: a smaller chunk needs its own count
    with pytest.raises(ValueError, match="eval.episode_length=0: expected a positive step count"):
        EvalStageSettings(episode_length=0)


def test_a_second_run_on_the_same_output_dir_is_refused_while_the_first_runs(tmp_path):
    """Two runs writing one dataset corrupted each other (LeRobot's image staging folder removed under the
    other's feet); the lock is the kernel's, so a killed run leaves none behind."""
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pathlib import Path; "
         "from lerobot_ag2manip.fileio import exclusive\n"
         "with exclusive(Path(sys.argv[1]), 'x'):\n    print('held', flush=True); time.sleep(60)",
         str(out / "state" / ".lock")],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(
            LearnInputError, match=rf"output_dir=.*run is in use by another process \(pid {holder.pid}\)"
        ):
            learn(LearnConfig(output_dir=out, stop_after="goal"))
    finally:
        holder.kill()
        holder.wait()
    assert learn(LearnConfig(output_dir=out, stop_after="goal"))["stages"]["goal"]["status"] == "done"


def _parsed(command: str) -> LearnConfig:
    words = shlex.split(command)
    assert words[0] == "ag2manip-learn"
    return draccus.parse(LearnConfig, args=words[1:])


def test_too_few_retargeted_episodes_stop_before_the_policy_with_the_commands_that_continue(tmp_path):
    cfg = LearnConfig(task="PickBag", output_dir=tmp_path / "my run", seed=3)
    assert cfg.min_episodes == 20  # half of --episodes=40
    retargeted = {"episodes": 1, "attempts_total": 120}
    retargeted |= {"proxy_success_rate": 0.1, "retargeted_success_rate": 0.02}
    with pytest.raises(StageError) as caught:
        check_enough_episodes(cfg, retargeted)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(
        "retarget: 1 of the 40 FR3 episodes asked for after 120 proxy rollouts (proxy success 10%, FR3 2%), "
        "fewer than --min_episodes=20"
    )
    more, better, these = (_parsed(c) for c in re.findall(r"ag2manip-learn [^;]+", message))
    for parsed in (more, better, these):  # the same run otherwise: its folder, task and seed
        assert (parsed.output_dir, parsed.task, parsed.seed) == (cfg.output_dir, "PickBag", 3)
    assert (more.max_attempts, more.proxy.total_steps, more.min_episodes) == (240, 54_000, 20)
    assert (better.max_attempts, better.proxy.total_steps, better.proxy.max_minutes) == (120, 108_000, 40)
    assert (these.max_attempts, these.min_episodes) == (120, 1)
    check_enough_episodes(these, retargeted)  # the third command goes on with the one episode
    check_enough_episodes(cfg, {**retargeted, "episodes": 20})


def test_the_policy_trains_on_one_torch_thread_unless_its_flags_unfreeze_the_backbone():
    def threads(extra_args: str) -> int | None:
        return policy_torch_threads(PolicyStageSettings(extra_args=extra_args))

    assert threads("") == 1 and threads("--policy.hidden_dim=64") == 1
    assert threads("--policy.freeze_backbone=false") is None
    assert threads("--policy.vision_backbone=resnet18 --policy.freeze_backbone=False") is None
    assert threads("--policy.freeze_backbone=false --policy.freeze_backbone=true") == 1  # the last wins
    assert threads("--policy.vision_backbone=resnet18") == 1  # frozen, whatever the backbone


def test_the_command_of_a_config_parses_back_to_it(tmp_path):
    proxy = ProxyStageSettings(
        reward="oracle", max_minutes=7.5, reward_precision="fp32", ppo=PPOSettings(n_envs=4)
    )
    cfg = LearnConfig(
        task_file=tmp_path / "my task.yaml",
        episodes=50,
        max_attempts=80,
        proxy=proxy,
        policy=PolicyStageSettings(steps=100, extra_args="--policy.hidden_dim=64"),
    )
    command = learn_command(cfg)
    assert "--task=" not in command and "--episodes=50" in command and "--seed=" not in command
    assert vars(_parsed(command)) == vars(cfg)
    assert "--max_attempts" not in learn_command(LearnConfig(episodes=50))  # 3 x episodes by default


def test_policy_cameras_reach_the_recording_the_evaluation_and_the_arm(tmp_path):
    assert LearnConfig().policy_camera_names == ("left",)
    cfg = LearnConfig(policy_cameras="right, left")
    assert cfg.policy_camera_names == ("left", "right")  # the reward camera first: it gives the progress
    args = policy_eval_args(
        "ckpt", task="PushDrawer", task_file=None, cameras=cfg.policy_camera_names, image_size=96,
        ev=EvalStageSettings(), device="cpu", output_dir=tmp_path, job_name="j",
    )  # fmt: skip
    assert "--env.camera=left,right" in args
    flags = shlex.split(deploy_command("ckpt", cfg.policy_camera_names, 96, "open it"))
    cameras = next(f for f in flags if f.startswith("--robot.cameras=")).split("=", 1)[1]
    opened = yaml.safe_load(cameras)  # the mapping lerobot-rollout's --robot.cameras parses
    assert list(opened) == ["left", "right"] and [c["index_or_path"] for c in opened.values()] == [0, 1]


def test_stop_after_runs_the_stages_up_to_it(tmp_path, capsys):
    summary = learn(LearnConfig(task="PushDrawer", output_dir=tmp_path / "run", stop_after="goal"))
    assert list(summary["stages"]) == ["goal"] and summary["failure"] is None and not summary["completed"]
    assert (tmp_path / "run" / "goal" / "policy.png").is_file() and not (tmp_path / "run" / "proxy").exists()
    assert "stopped after stage goal, as asked (--stop_after)" in capsys.readouterr().out
    assert "(no evaluation yet)" in (tmp_path / "run" / "report.html").read_text()


def test_cli_names_a_bad_input_in_one_line(tmp_path, monkeypatch, capsys):
    # The console script's own entry point (tests/test_scripts.py runs such scripts as processes too).
    learn_script = next(
        ep for ep in entry_points(group="console_scripts") if ep.name == "ag2manip-learn"
    ).load()

    def run(*flags: str) -> list[str]:
        monkeypatch.setattr(sys, "argv", ["ag2manip-learn", *flags, f"--output_dir={tmp_path / 'x'}"])
        with pytest.raises(SystemExit) as exit_info:
            learn_script()
        assert exit_info.value.code == 2
        return capsys.readouterr().err.strip().splitlines()

    assert run("--task=OpenFridge") == [
        f"ag2manip-learn: unknown task 'OpenFridge': expected one of {tasks.task_names()}"
    ]
    # a value the config refuses: one line too, not draccus' traceback
    assert run("--stop_after=deploy") == [f"ag2manip-learn: stop_after='deploy': expected one of {STAGES}"]


def test_a_stage_that_cannot_feed_the_next_stops_the_run_with_its_reason_and_a_report(
    tmp_path, monkeypatch, run_cache
):
    monkeypatch.setenv("AG2MANIP_CACHE", str(run_cache))
    # The gate, not the longer budget of a run still learning (an oracle iteration may succeed).
    proxy = ProxyStageSettings(
        reward="oracle",
        total_steps=300,
        learning_factor=1.0,
        eval_episodes=1,
        reward_precision="bf16",  # not the default: the flag must reach PPO
        ppo=PPOSettings(n_envs=4),
    )
    out = tmp_path / "run"
    with pytest.raises(
        StageError, match="proxy: none of 1 evaluation episodes succeeded after 300 PPO steps"
    ):
        learn(LearnConfig(task="PickBag", output_dir=out, proxy=proxy))
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["completed"] and summary["failure"].startswith("proxy: none of 1")
    assert "(the last of 2 runs from fresh PPO seeds)" in summary["failure"]
    # One restart by default, from a fresh PPO seed; the failed run is kept beside.
    assert summary["stages"]["proxy"]["tries"] == 2 and summary["stages"]["proxy"]["ppo_seed"] == 1000
    assert summary["stages"]["proxy"]["failed_tries"] == [{"seed": 0, "steps": 300, "eval_success_rate": 0.0}]
    assert (out / "proxy_tries" / "try_0" / "policy.zip").is_file()
    assert list(summary["stages"]) == ["goal", "proxy"] and summary["success"]["proxy"] == 0.0
    assert summary["success"]["policy"] is None and summary["checkpoint"] is None
    page = (out / "report.html").read_text()
    assert "stopped: proxy: none of 1" in page and "(no trained checkpoint yet)" in page
    assert not (out / "dataset").exists() and not (out / "train").exists()
    # A bigger budget continues PPO from its checkpoint (the message's advice), it does not start over.
    proxy.total_steps = 600
    with pytest.raises(StageError, match="after 600 PPO steps"):
        learn(LearnConfig(task="PickBag", output_dir=out, proxy=proxy))
    stages = json.loads((out / "summary.json").read_text())["stages"]
    assert stages["proxy"]["runs"] == 2 and stages["goal"]["runs"] == 1
    assert stages["proxy"]["reward_precision"] == "bf16"
    history = json.loads((out / "proxy" / "history.json").read_text())
    assert len(history) == 2  # one more PPO iteration
    reached = [row["iteration"] for row in history if row["reach_rate"] > 0]
    assert stages["proxy"]["iterations"] == 2
    assert stages["proxy"]["last_reach_iteration"] == (reached[-1] if reached else None)
    # More restarts given to a failed proxy go on with the next PPO seed; the runs before are kept.
    proxy.restarts = 2
    with pytest.raises(StageError, match="the last of 3 runs"):
        learn(LearnConfig(task="PickBag", output_dir=out, proxy=proxy))
    stages = json.loads((out / "summary.json").read_text())["stages"]
    assert stages["proxy"]["ppo_seed"] == 2000 and [t["seed"] for t in stages["proxy"]["failed_tries"]] == [
        0,
        1000,
    ]
    assert stages["proxy"]["failed_tries"][1]["steps"] == 600
    with pytest.raises(ValueError, match="proxy.restarts=-1: expected >= 0"):
        ProxyStageSettings(restarts=-1)


def test_a_proxy_that_stopped_reaching_the_object_says_since_when():
    cfg = LearnConfig(task="PickBag")
    result = {"eval_episodes": 10, "steps": 54000, "iterations": 45}
    fled = proxy_failure(cfg, result | {"last_reach_iteration": 1})
    assert fled.startswith(
        "proxy: none of 10 evaluation episodes succeeded after 54000 PPO steps; no training episode reached "
        "the object after iteration 1 of 45: the skill was not learned"
    )
    assert "--proxy.total_steps=108000" in fled  # training longer stays the advice: PullTray's came back
    assert "ever reached the object" in proxy_failure(cfg, result | {"last_reach_iteration": None})
    assert "reached" not in proxy_failure(cfg, result | {"last_reach_iteration": 45})


def test_the_default_encoder_is_shipped_checked_and_loads(tmp_path, monkeypatch):
    directory = default_encoder_dir()
    provenance = json.loads((directory / "provenance.json").read_text())
    assert provenance["recipe"] and provenance["pretraining"]["objective"] == "tcn"
    encoder = load_encoder("default")
    assert encoder.config.image_size == 64 and next(encoder.parameters()).dtype.is_floating_point
    frames = np.random.default_rng(0).integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    assert np.isfinite(encoder.embed(frames).numpy()).all()
    copy = tmp_path / "default"
    shutil.copytree(directory, copy)
    with open(copy / "model.safetensors", "r+b") as f:  # one flipped byte, as a broken download would
        f.seek(-1, os.SEEK_END)
        last = f.read(1)
        f.seek(-1, os.SEEK_END)
        f.write(bytes([last[0] ^ 1]))
    monkeypatch.setattr(modeling_encoder, "DEFAULT_ENCODER_DIR", copy)
    with pytest.raises(ValueError, match="model.safetensors is missing or altered"):
        load_encoder("default")


def test_dataset_progress_bars_stay_off_after_lerobots_parquet_reads():
    from datasets.utils.logging import is_progress_bar_enabled
    from lerobot.utils.utils import SuppressProgressBars

    quiet_dataset_writes()
    with SuppressProgressBars():  # what LeRobot wraps every parquet read in; its exit turned the bars on
        pass
    assert not is_progress_bar_enabled()


def test_env_config_registers_a_task_file(own_task, monkeypatch):
    tasks.task_names()
    monkeypatch.setattr(tasks, "_REGISTRY", dict(tasks._REGISTRY))
    spec = own_task
    config = Ag2ManipEnvConfig(task_file=str(spec), observation_height=64, observation_width=64)
    assert config.task == "MyDrawer" and config.gym_id == "Ag2Manip/MyDrawer-v0"
    # lerobot-eval's AsyncVectorEnv workers (forkserver) get the config by pickle into a process where only
    # the built-in tasks exist (an end-to-end run: test_learn_on_an_own_task_...).
    blob = pickle.dumps(config)
    tasks._REGISTRY.pop("MyDrawer")
    gym.registry.pop(config.gym_id)
    env = gym.make(pickle.loads(blob).gym_id, **config.gym_kwargs)
    try:
        assert env.unwrapped.task_description == "close my drawer"
    finally:
        env.close()


@pytest.mark.slow
def test_learn_on_an_own_task_killed_during_training_continues_to_an_evaluated_policy(
    own_task, own_task_cache, tmp_path, monkeypatch
):
    """The whole command as a user runs it: a task of one's own, a goal image of another aspect, the oracle
    proxy reward (the visual one is tested with ag2manip-train-proxy) and few steps everywhere; killed once
    lerobot-train has checkpointed, then rerun."""
    task_file = own_task
    monkeypatch.setenv("AG2MANIP_CACHE", str(own_task_cache))  # the grasps found here serve the run too
    env = ProxyEnv(tasks.register_task_file(task_file).name, "left", 128, render_reward=False)
    goal = env.goal_image(0)
    env.close()
    Image.fromarray(np.pad(goal, ((0, 0), (32, 32), (0, 0)))).save(tmp_path / "goal.png")  # 192x128
    out = tmp_path / "run"
    command = [
        "ag2manip-learn", f"--task_file={task_file}", f"--goal_image={tmp_path / 'goal.png'}",
        f"--output_dir={out}", "--image_size=64", "--episodes=2", "--proxy.reward=oracle",
        "--proxy.total_steps=14400", "--proxy.eval_episodes=2", "--policy.steps=50", "--policy.save_freq=10",
        "--policy.batch_size=8", "--policy.num_workers=0", "--policy.extra_args=--policy.hidden_dim=64",
        "--policy.weighting=awr", "--policy.advantage_progress=running_max",  # the progress path, wired
        "--eval.episodes=2", "--eval.batch_size=2", "--eval.episode_length=30",
    ]  # fmt: skip
    first = subprocess.Popen(
        [str(BIN / command[0]), *command[1:]], cwd=tmp_path, env=child_env(), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    checkpoint = out / "train" / "checkpoints" / "last"
    deadline = time.monotonic() + 400
    while not checkpoint.exists() and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    os.killpg(first.pid, signal.SIGKILL)  # the whole group: ag2manip-learn and its lerobot-train
    log = first.communicate()[0].decode(errors="replace")
    assert checkpoint.exists(), log[-3000:]
    state = {p.stem: json.loads(p.read_text()) for p in (out / "state").glob("*.json")}
    assert [state[s]["status"] for s in ("goal", "proxy", "retarget", "mask", "train")] == ["done"] * 4 + [
        "running"
    ]
    assert not (out / "summary.json").exists() and "eval" not in state

    proc = run_cli(command, tmp_path)
    lines = proc.stdout.splitlines()
    for number, stage in enumerate(("goal", "proxy", "retarget", "mask"), start=1):
        assert any(line.startswith(f"[{number}/6] {stage}:") and line.endswith("skipped") for line in lines)
    assert any(line.startswith("[5/6] train:") and line.endswith("(continuing)") for line in lines)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["task"] == summary["config"]["task"] == "MyDrawer"
    stages = summary["stages"]
    assert stages["train"]["resumed_from"] >= 10 and stages["train"]["steps"] == 50
    assert stages["train"]["runs"] == 2 and stages["proxy"]["runs"] == 1
    info = json.loads((out / "eval" / "eval_info.json").read_text())["overall"]
    assert summary["policy_pc_success"] == info["pc_success"] and stages["eval"]["n_episodes"] == 2
    failures = stages["eval"]["failures"]  # both evaluation episodes, traced in their AsyncVectorEnv workers
    assert list(summary["failure_causes"]) == list(CAUSES) and failures["agrees_with_lerobot"]
    failed = round(2 - info["pc_success"] / 50)
    assert sum(summary["failure_causes"].values()) == failures["failures"] == failed
    for seed in (300000, 300001):
        record = json.loads((out / "eval" / "episodes" / f"episode_seed{seed}.json").read_text())
        assert record["steps"] <= 30  # --eval.episode_length
    assert summary["success"]["policy"] == info["pc_success"] / 100
    assert summary["success"]["proxy"] > 0 and stages["retarget"]["episodes"] == 2
    assert set(summary["wall_s"]) >= {"this_run", "goal", "proxy", "retarget", "mask", "train", "eval"}

    # Every stage's artifact.
    assert Image.open(out / "goal" / "policy.png").size == (64, 64)
    assert np.abs(read_goal_image(out / "goal" / "policy.png", (64, 64, 3)).astype(int)
                  - read_goal_image(tmp_path / "goal.png", (64, 64, 3), crop=True)).max() == 0  # fmt: skip
    for name in ("policy.zip", "proxy_trajectory.npz", "reward_curve.png", "rollout.mp4"):
        assert (out / "proxy" / name).is_file()
    dataset_info = json.loads((out / "dataset" / "meta" / "info.json").read_text())
    assert dataset_info["total_episodes"] == 2 and "observation.images.left" in dataset_info["features"]
    assert (out / "dataset" / "goal_images" / "left_agent_hidden.png").is_file()  # no expert plan needed
    assert json.loads((out / "dataset_agnostic" / "meta" / "info.json").read_text())["total_episodes"] == 2
    policy = json.loads((Path(summary["checkpoint"]) / "config.json").read_text())
    assert policy["type"] == "ag2manip_awr" and policy["encoder_config"]["image_size"] == 64
    assert (
        policy["state_noise"] == PolicyStageSettings().state_noise > 0
    )  # the learn defaults reach the policy
    assert (
        policy["lr_schedule"] == PolicyStageSettings().lr_schedule == "cosine"
    )  # not the policy config's constant
    assert policy["n_action_steps"] == PolicyStageSettings().n_action_steps == policy["chunk_size"] == 10
    assert policy["absolute_action_dims"] == PolicyStageSettings().absolute_action_dims == [-1]  # the gripper
    assert PolicyStageSettings().weighting == "uniform" != Ag2ManipAWRConfig.weighting
    assert (policy["weighting"], policy["advantage_progress"]) == ("awr", "running_max")
    assert Path(policy["goal_image"]).resolve() == (out / "goal" / "policy.png").resolve()
    assert Path(policy["progress_root"]).resolve() == (out / "dataset_agnostic").resolve()
    assert list((out / "eval" / "videos").rglob("*.mp4"))
    page = (out / "report.html").read_text()
    assert "lerobot-rollout" in page and "--robot.type=franka_fr3" in page and summary["checkpoint"] in page
    assert f"ag2manip-replay-record --dataset_root={out / 'dataset'}" in summary["replay_record_command"]
    assert "ag2manip-replay-record" in page and "resemble the training renders" in page
    assert "Why policy episodes failed" in page
    for picture in ("stages.png", "proxy_frames.png", "retarget_frames.png", "policy_frames.png"):
        assert (out / "report" / picture).is_file() and f"report/{picture}" in page
    assert json.loads(proc.stdout.strip().splitlines()[-1])["policy_pc_success"] == info["pc_success"]
