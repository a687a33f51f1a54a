"""Agent removal on real renders: masks dilate, the temporal fill beats the masked input and the spatial
baseline against the renderer's agent-hidden ground truth, and bad clips are refused."""

import json

import numpy as np
import pytest

from lerobot_ag2manip.datasets.inpaint import (
    check_clip,
    dilate_masks,
    inpaint_spatial,
    inpaint_temporal,
    psnr_in_mask,
    ssim_in_mask,
)
from lerobot_ag2manip.datasets.recorder import load_agent_hidden, record
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.expert import ScriptedExpert


@pytest.fixture(scope="module")
def clip():
    """60 frames of the PushDrawer expert from the left camera: frames, agent masks, agent-hidden truth."""
    env = Ag2ManipEnv("PushDrawer", cameras="left", image_height=64, image_width=64)
    expert = ScriptedExpert(env)
    env.reset(seed=0)
    expert.reset(0)
    frames, masks, truth = [], [], []
    try:
        for _ in range(60):
            frames.append(env.images()["left"])
            masks.append(env.agent_masks()["left"])
            truth.append(env.images(hide_agent=True)["left"])
            env.step(expert.act())
    finally:
        env.close()
    return np.stack(frames), np.stack(masks), np.stack(truth)


def test_temporal_fill_is_closer_to_the_truth_than_the_input_and_the_spatial_baseline(clip):
    frames, masks, truth = clip
    grown = dilate_masks(masks, 2)
    filled, fraction = inpaint_temporal(frames, grown)
    spatial = inpaint_spatial(frames, grown)
    psnr = {
        name: psnr_in_mask(x, truth, masks)
        for name, x in [("input", frames), ("temporal", filled), ("spatial", spatial)]
    }
    assert psnr["temporal"] > psnr["input"] + 10
    assert psnr["temporal"] > psnr["spatial"]
    assert ssim_in_mask(filled, truth, masks) > ssim_in_mask(frames, truth, masks)
    assert 0.5 < fraction <= 1.0
    np.testing.assert_array_equal(filled[~grown], frames[~grown])  # nothing outside the mask changes


def test_flow_aligned_fill_also_removes_the_agent(clip):
    frames, masks, truth = clip
    grown = dilate_masks(masks, 2)
    filled, _ = inpaint_temporal(frames[:20], grown[:20], static_camera=False)
    assert (
        psnr_in_mask(filled, truth[:20], masks[:20]) > psnr_in_mask(frames[:20], truth[:20], masks[:20]) + 10
    )


def test_dilation_grows_masks(clip):
    _, masks, _ = clip
    grown = dilate_masks(masks, 3)
    assert (grown >= masks).all() and grown.sum() > masks.sum()
    np.testing.assert_array_equal(dilate_masks(masks, 0), masks)
    with pytest.raises(ValueError, match="margin_px=-1"):
        dilate_masks(masks, -1)


def test_bad_clips_are_refused(clip):
    frames, masks, _ = clip
    with pytest.raises(ValueError, match="expected the same T, H, W"):
        check_clip(frames, masks[:, :32])
    full = masks.copy()
    full[4] = True
    with pytest.raises(ValueError, match="mask of frame 4 covers the whole frame"):
        inpaint_temporal(frames, full)
    with pytest.raises(ValueError, match="uint8"):
        inpaint_spatial(frames.astype(np.float32), masks)


def test_recorder_stores_agent_hidden_ground_truth(tmp_path):
    summary = record(
        "PickBag",
        1,
        tmp_path / "rec",
        cameras="front",
        image_height=48,
        image_width=48,
        agent_hidden=True,
        progress=False,
    )
    hidden = load_agent_hidden(tmp_path / "rec", 0)["front"]
    assert hidden.shape == (summary["frames"], 48, 48, 3) and hidden.dtype == np.uint8
    with pytest.raises(FileNotFoundError, match="agent_hidden=True"):
        load_agent_hidden(tmp_path / "rec", 1)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("mask") / "rec"
    record("PushDrawer", 2, root, cameras="front,left", image_height=48, image_width=48, progress=False)
    return root


def test_mask_cli_writes_an_agent_agnostic_dataset(recording, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_ag2manip.scripts.mask import MaskConfig, run

    out = tmp_path / "agnostic"
    summary = run(MaskConfig(input_root=recording, output_dir=out, repo_id="local/ag2manip_PushDrawer"))
    source = LeRobotDataset("local/ag2manip_PushDrawer", root=recording)
    result = LeRobotDataset("local/ag2manip_PushDrawer_agent_agnostic", root=out)
    assert (result.num_episodes, result.num_frames, result.fps) == (
        source.num_episodes,
        source.num_frames,
        20,
    )
    item, original = result[30], source[30]
    np.testing.assert_allclose(item["observation.state"], original["observation.state"])
    np.testing.assert_allclose(item["action"], original["action"])
    assert item["task"] == original["task"]
    assert not np.allclose(item["observation.images.left"], original["observation.images.left"], atol=0.05)
    metadata = json.loads((out / "ag2manip_mask.json").read_text())
    assert (
        metadata["masker"] == "simulation"
        and metadata["dilation_px"] == 2
        and metadata["inpainter"] == "temporal"
    )
    assert (out / "previews" / "episode_000000_left.png").is_file()
    assert 0.0 < summary["mean_masked_fraction"] < 0.5
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_mask_refuses_bad_input(recording, tmp_path):
    from lerobot_ag2manip.datasets.agent_agnostic import make_agent_agnostic

    with pytest.raises(ValueError, match="no camera key 'observation.images.top'"):
        make_agent_agnostic(recording, tmp_path / "a", repo_id="local/ag2manip_PushDrawer", cameras=["top"])
    with pytest.raises(FileNotFoundError, match="not a LeRobotDataset"):
        make_agent_agnostic(tmp_path, tmp_path / "b")
    with pytest.raises(ValueError, match="masker=provided needs masks_dir"):
        make_agent_agnostic(recording, tmp_path / "c", masker="provided")
    with pytest.raises(FileNotFoundError, match="no agent masks for episode 0"):
        make_agent_agnostic(
            recording,
            tmp_path / "d",
            repo_id="local/ag2manip_PushDrawer",
            masker="provided",
            masks_dir=tmp_path,
            progress=False,
        )
    assert not (tmp_path / "d").exists()
    (tmp_path / "e").mkdir()
    (tmp_path / "e" / "x").write_text("keep me")
    with pytest.raises(FileExistsError, match="not empty"):
        make_agent_agnostic(recording, tmp_path / "e", repo_id="local/ag2manip_PushDrawer")


def test_robot_silhouette_matches_the_renderer_and_drives_the_mask_cli(clip, recording, tmp_path):
    from lerobot_ag2manip.datasets.silhouette import CameraPose, RobotSilhouette, intersection_over_union
    from lerobot_ag2manip.scripts.mask import MaskConfig, run

    env = Ag2ManipEnv("PickBag", cameras="left", image_height=64, image_width=64)
    expert = ScriptedExpert(env)
    env.reset(seed=1)
    expert.reset(1)
    states, truth = [], []
    try:
        for _ in range(30):
            states.append(env.agent_pos())
            truth.append(env.agent_masks()["left"])
            env.step(expert.act())
    finally:
        env.close()
    silhouette = RobotSilhouette(CameraPose.from_scene("pick_bag.xml", "left"), 64, 64)
    try:
        predicted = silhouette(np.stack(states))
    finally:
        silhouette.close()
    assert intersection_over_union(predicted, np.stack(truth)) > 0.95
    summary = run(
        MaskConfig(
            input_root=recording,
            output_dir=tmp_path / "sil",
            repo_id="local/ag2manip_PushDrawer",
            masker="robot_silhouette",
            scene_cameras="PushDrawer",
        )
    )
    assert summary["masker"] == "robot_silhouette" and 0.0 < summary["mean_masked_fraction"] < 0.5
    with pytest.raises(ValueError, match="needs camera_poses"):
        run(MaskConfig(input_root=recording, output_dir=tmp_path / "x", masker="robot_silhouette"))
