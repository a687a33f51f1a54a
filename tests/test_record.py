"""Recording: real LeRobotDatasets that load back, agent masks, goal images, resume, no partial output."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from PIL import Image

from lerobot_ag2manip.datasets.recorder import load_agent_masks, record
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted.plan import FAILING_MODES

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
from bench_scheduling import encode_av1  # noqa: E402  the bare encode the benchmark times


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec") / "pick_bag"
    summary = record(
        "PickBag", 2, root, cameras="front,left", image_height=64, image_width=64, progress=False
    )
    return root, summary


def test_recording_leaves_this_thread_on_the_normal_scheduler(recording, tmp_path):
    """Run as root, SVT-AV1 (LeRobot's video encoder) leaves the thread that encoded in SCHED_FIFO at
    priority 99, and every process started afterwards (lerobot-train, lerobot-eval) inherits it: the bare
    encode, in a thread of its own, shows it; the recording (in this thread) put the thread back."""
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    policies = []
    thread = threading.Thread(target=lambda: (encode_av1(tmp_path / "a.mp4"), policies.append(
        os.sched_getscheduler(0))))  # fmt: skip
    thread.start()
    thread.join()
    # Without the privilege (not root) the encoder cannot raise its thread's priority.
    assert policies == [os.SCHED_FIFO if os.geteuid() == 0 else os.SCHED_OTHER]


def test_recording_round_trips_through_lerobot_dataset(recording):
    root, summary = recording
    assert summary["episodes"] == 2 and summary["successes"] == 2
    assert json.loads((root / "summary.json").read_text())["successes"] == 2
    ds = LeRobotDataset("local/ag2manip_PickBag", root=root)
    assert ds.num_episodes == 2 and ds.num_frames == summary["frames"]
    assert ds.fps == 20
    item = ds[5]
    assert item["observation.images.front"].shape == (3, 64, 64)
    assert item["observation.state"].shape == (8,) and item["action"].shape == (8,)
    assert item["task"] == "pick up the bag by its handle"
    # Actions are joint targets the state follows: the gripper closes over the episode.
    first = ds.meta.episodes[0]
    widths = [
        ds[i]["observation.state"][7].item()
        for i in range(first["dataset_from_index"], first["dataset_to_index"])
    ]
    assert widths[0] > 0.07 and min(widths) < 0.03
    # The object state round-trips: frame 0 is the env's state at that seed's reset, and the bag's centre
    # of mass ends lifted by what the success predicate asks (0.10 m).
    names = ds.meta.features["observation.environment_state"]["names"]
    assert names == [
        "bag_free.x",
        "bag_free.y",
        "bag_free.z",
        "bag_free.qw",
        "bag_free.qx",
        "bag_free.qy",
        "bag_free.qz",
    ]
    env = Ag2ManipEnv("PickBag", obs_type="agent_pos")
    obs, _ = env.reset(seed=summary["episode_records"][0]["seed"])
    env.close()
    start, last = (ds[i]["observation.environment_state"].numpy() for i in (0, first["dataset_to_index"] - 1))
    np.testing.assert_array_equal(start, obs["environment_state"])
    assert last[2] - start[2] >= 0.10


def test_agent_masks_match_frames_and_goal_images_exist(recording):
    root, summary = recording
    for record_ in summary["episode_records"]:
        masks = load_agent_masks(root, record_["episode"])
        assert set(masks) == {"front", "left"}
        assert masks["front"].shape == (record_["frames"], 64, 64)
        assert 0.0 < masks["left"].mean() < 0.5
    for cam in ("front", "left", "right"):
        visible = np.asarray(Image.open(root / "goal_images" / f"{cam}_agent.png"))
        hidden = np.asarray(Image.open(root / "goal_images" / f"{cam}_agent_hidden.png"))
        assert visible.shape == (64, 64, 3) and np.any(visible != hidden)


def test_existing_output_needs_resume_and_resume_extends(recording, tmp_path):
    root, _ = recording
    with pytest.raises(FileExistsError, match="pass --resume"):
        record("PickBag", 3, root, cameras="front,left", image_height=64, image_width=64, progress=False)
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(root), str(copy)], check=True)
    with pytest.raises(ValueError, match="image_height=64, not 96"):
        record("PickBag", 3, copy, cameras="front,left", image_height=96, image_width=64, resume=True)
    # Resumed with a failing degradation, as a clean-then-poor recording is made: the new episode fails,
    # ends when its plan ends, and says so in the summary; the first two are untouched.
    size = {"cameras": "front,left", "image_height": 64, "image_width": 64}
    summary = record(
        "PickBag", 3, copy, **size, resume=True, progress=False, suboptimal="failing", suboptimal_choice="one"
    )
    assert summary["episodes"] == 3 and [r["seed"] for r in summary["episode_records"]] == [0, 1, 2]
    first, last = summary["episode_records"][0], summary["episode_records"][2]
    assert first == json.loads((root / "summary.json").read_text())["episode_records"][0]
    assert not last["success"] and len(last["suboptimal"]) == 1 and last["suboptimal"][0] in FAILING_MODES
    assert last["frames"] < Ag2ManipEnv("PickBag", obs_type="agent_pos").task_spec.episode_steps
    assert summary["successes"] == 2
    assert LeRobotDataset("local/ag2manip_PickBag", root=copy).num_episodes == 3
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_failed_recording_leaves_nothing_behind(tmp_path):
    with pytest.raises(ValueError, match="unknown camera 'top'"):
        record("PickBag", 1, tmp_path / "out", cameras="top")
    assert list(tmp_path.iterdir()) == []


def test_cli_records_every_task_with_no_display_settings(tmp_path):
    """``--task=all`` through the console script, with no MUJOCO_GL / DISPLAY set (it picks offscreen GL)."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    proc = subprocess.run(
        [
            sys.executable, "-m", "lerobot_ag2manip.scripts.record", "--task=all", "--episodes=1",
            "--cameras=front", "--image_height=32", "--image_width=32", "--masks=false",
            f"--output_dir={tmp_path}",
        ],
        capture_output=True,
        text=True,
        env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    for task in ("CloseCabinet", "MoveBasket", "PickBag", "PushDrawer"):
        assert f"| {task} | 1 | 1 | 100 % |" in proc.stdout
    tasks = json.loads((tmp_path / "summary.json").read_text())["tasks"]
    assert [t["task"] for t in tasks] == ["CloseCabinet", "MoveBasket", "PickBag", "PushDrawer"]
    assert all(t["successes"] == 1 for t in tasks)


@pytest.mark.parametrize("flags", [{"fps": 0}, {"fps": -20}, {"image_height": 0}])
def test_non_positive_rates_and_sizes_are_refused_before_anything_is_written(tmp_path, flags):
    with pytest.raises(ValueError, match=f"{next(iter(flags))}=-?0?\\d*.*expected positive integers"):
        record("PushDrawer", 1, tmp_path / "x", progress=False, **flags)
    assert list(tmp_path.iterdir()) == []


def test_the_shipped_encoder_follows_the_bag_better_than_an_untrained_one(recording):
    # Judged against the recorded object state: the Pearson correlation of the similarity to the goal frame
    # with the bag's ground-truth progress. Measured 0.76 for the shipped encoder, 0.52-0.62 for the same
    # network untrained (seeds 0-4).
    from lerobot_ag2manip.datasets.frames import load_clips
    from lerobot_ag2manip.encoder.modeling_encoder import load_encoder, random_encoder
    from lerobot_ag2manip.progress.consistency import evaluate_progress, summarize

    root, _ = recording
    ours = load_encoder("default")
    clips, _ = load_clips([root], "all", ours.config.image_size, progress=False)
    encoders = {"ours": ours, "untrained": random_encoder(ours.config, seed=0)}
    overall = {
        r["encoder"]: r for r in summarize(evaluate_progress(encoders, clips)) if r["task"] == "overall"
    }
    assert overall["ours"]["ground_truth_clips"] == 4
    assert overall["ours"]["pearson_mean"] >= overall["untrained"]["pearson_mean"] + 0.1
