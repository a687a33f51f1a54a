"""Agent removal on real renders: masks dilate, the temporal fill beats the masked input and the spatial
baseline against the renderer's agent-hidden ground truth, and bad clips are refused."""

import json

import numpy as np
import pytest

from lerobot_ag2manip.datasets.frames import decode_episode
from lerobot_ag2manip.datasets.inpaint import (
    check_clip,
    dilate_masks,
    inpaint_spatial,
    inpaint_temporal,
    psnr_in_mask,
    ssim_in_mask,
)
from lerobot_ag2manip.datasets.recorder import load_agent_hidden, load_agent_masks, record
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted import scripted_agent
from lerobot_ag2manip.sim.scripted.fr3 import ScriptedExpert


@pytest.fixture(scope="module", params=["hand", "fr3"])
def clip(request):
    """60 frames of PushDrawer from the left camera, done by the human hand or the FR3: frames, agent masks,
    agent-hidden truth."""
    env = Ag2ManipEnv("PushDrawer", cameras="left", image_height=64, image_width=64, embodiment=request.param)
    expert = scripted_agent(env)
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
    record(
        "PushDrawer", 2, root, cameras="front,left", image_height=48, image_width=48, agent_hidden=True,
        progress=False,
    )  # fmt: skip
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
    # Where the agent was, the output is closer to the agent-hidden render than the input is.
    truth, masks = load_agent_hidden(recording, 0)["left"], load_agent_masks(recording, 0)["left"]
    key = "observation.images.left"
    before = psnr_in_mask(decode_episode(source, 0, key), truth, masks)
    after = psnr_in_mask(decode_episode(result, 0, key), truth, masks)
    assert before < 12.0 and after > 22.0, (before, after)  # measured 7.1 and 27.7 dB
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
    with pytest.raises(ValueError, match="dilation_px=-1: expected >= 0"):
        make_agent_agnostic(recording, tmp_path / "f", repo_id="local/ag2manip_PushDrawer", dilation_px=-1)
    masks = tmp_path / "masks" / "agent_masks"
    masks.mkdir(parents=True)
    (masks / "episode_000000.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match=r"agent masks of episode 0: .*episode_000000.npz is not readable"):
        make_agent_agnostic(
            recording,
            tmp_path / "g",
            repo_id="local/ag2manip_PushDrawer",
            masker="provided",
            masks_dir=tmp_path / "masks",
            progress=False,
        )
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith((".f", ".g", "f", "g"))]
    (tmp_path / "e").mkdir()
    (tmp_path / "e" / "x").write_text("keep me")
    with pytest.raises(FileExistsError, match="not empty"):
        make_agent_agnostic(recording, tmp_path / "e", repo_id="local/ag2manip_PushDrawer")


def test_robot_silhouette_matches_the_renderer_and_drives_the_mask_cli(recording, tmp_path):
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
    poses = tmp_path / "poses.json"
    for text, reason in (
        ('{"front": {"pos": [0, 0, 1]', "not a readable JSON file"),
        ('{"front": {"pos": [0, 0, 1], "fovy": 45}}', "camera 'front': KeyError\\('xyaxes'\\)"),
        ('{"front": {"pos": [0, 0], "xyaxes": [1, 0, 0, 0, 1, 0], "fovy": 45}}', "camera 'front' has"),
        ('{"front": {"pos": [0, 0, 1], "xyaxes": [1, 0, 0, 0, 1, 0], "fovy": 0}}', "fovy=0.0, expected"),
    ):
        poses.write_text(text)
        with pytest.raises(ValueError, match=f"camera poses {poses}: .*{reason}"):
            run(MaskConfig(input_root=recording, output_dir=tmp_path / "y", camera_poses=poses))
    assert not (tmp_path / "y").exists()


LEARNED_ADAPTER = """
import numpy as np
import torch


class Smoother(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 3, 5, padding=2, bias=False)

    def forward(self, x):
        return self.conv(x)


def load(checkpoint, device):
    model = Smoother().to(device)
    model.load_state_dict(torch.load(checkpoint, map_location=device, weights_only=True))

    def fill(frames, masks):
        x = torch.from_numpy(frames).permute(0, 3, 1, 2).float().to(device)
        with torch.no_grad():
            y = model(x).clamp(0, 255).round().byte()
        return y.permute(0, 2, 3, 1).cpu().numpy()

    return fill


def load_broken(checkpoint, device):
    return lambda frames, masks: frames[:, :8]
"""


@pytest.fixture()
def learned_inpainter(tmp_path):
    """A learned inpainter adapter (a small torch conv net) and its weights, as a user would bring them."""
    import torch

    adapter = tmp_path / "adapter.py"
    adapter.write_text(LEARNED_ADAPTER)
    weights = torch.zeros(3, 3, 5, 5)
    for c in range(3):
        weights[c, c] = 1.0 / 25.0  # a box blur per channel
    checkpoint = tmp_path / "smoother.pt"
    torch.save({"conv.weight": weights}, checkpoint)
    return adapter, checkpoint


def test_learned_inpainter_hook_loads_a_local_checkpoint_and_fills_only_the_mask(
    learned_inpainter, recording
):
    from lerobot_ag2manip.datasets.agent_agnostic import make_agent_agnostic
    from lerobot_ag2manip.datasets.inpaint import load_inpainter

    adapter, checkpoint = learned_inpainter
    fill = load_inpainter(f"{adapter}:load", checkpoint)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (4, 32, 32, 3), dtype=np.uint8)
    masks = np.zeros((4, 32, 32), dtype=bool)
    masks[:, 10:20, 10:20] = True
    filled = fill(frames, masks)
    np.testing.assert_array_equal(filled[~masks], frames[~masks])
    assert np.abs(filled[masks].astype(int) - 127).mean() < np.abs(frames[masks].astype(int) - 127).mean()

    out = recording.parent / "learned"
    summary = make_agent_agnostic(
        recording,
        out,
        repo_id="local/ag2manip_PushDrawer",
        cameras=["left"],
        inpainter=f"{adapter}:load",
        inpainter_checkpoint=checkpoint,
        progress=False,
    )
    assert summary["inpainter"] == f"{adapter}:load"
    assert len(summary["inpainter_checkpoint_sha256"]) == 64
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    result = LeRobotDataset("local/ag2manip_PushDrawer_agent_agnostic", root=out)
    assert result.meta.video_keys == ["observation.images.left"]  # the unmasked front camera is not copied

    with pytest.raises(FileNotFoundError, match="checkpoint .*missing.pt does not exist"):
        load_inpainter(f"{adapter}:load", adapter.parent / "missing.pt")
    with pytest.raises(ValueError, match="has no callable 'nope'"):
        load_inpainter(f"{adapter}:nope", checkpoint)
    with pytest.raises(ImportError, match="cannot import no_such_module"):
        load_inpainter("no_such_module:load")
    with pytest.raises(ValueError, match="expected one of"):
        load_inpainter("propainter")
    with pytest.raises(ValueError, match=r"returned \(4, 8, 32, 3\) uint8: expected \(4, 32, 32, 3\)"):
        load_inpainter(f"{adapter}:load_broken", checkpoint)(frames, masks)


def test_masking_resumes_an_interrupted_job_without_redoing_finished_episodes(
    recording, tmp_path, monkeypatch
):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_ag2manip.datasets import agent_agnostic

    out = tmp_path / "agnostic"
    kwargs = dict(repo_id="local/ag2manip_PushDrawer", cameras=["left"], progress=False)
    calls = []
    real_load = agent_agnostic.load_inpainter

    def counting_then_failing(name, checkpoint=None, device="cpu"):
        fill = real_load(name, checkpoint, device)

        def wrapped(frames, masks):
            calls.append(len(frames))
            if len(calls) == 2:
                raise KeyboardInterrupt  # the user stops the job during episode 1
            return fill(frames, masks)

        return wrapped

    monkeypatch.setattr(agent_agnostic, "load_inpainter", counting_then_failing)
    with pytest.raises(KeyboardInterrupt):
        agent_agnostic.make_agent_agnostic(recording, out, **kwargs)
    assert not out.exists() and (tmp_path / ".agnostic.episodes" / "episode_000000.npz").is_file()
    with pytest.raises(ValueError, match=r"other settings: \['dilation_px'\]"):
        agent_agnostic.make_agent_agnostic(recording, out, dilation_px=3, resume=True, **kwargs)
    # That refusal left the cache alone; a resume with the job's own settings does episode 1 only.
    monkeypatch.setattr(agent_agnostic, "load_inpainter", real_load)
    calls.clear()
    summary = agent_agnostic.make_agent_agnostic(recording, out, resume=True, **kwargs)
    assert summary["resumed_episodes"] == 1
    assert LeRobotDataset("local/ag2manip_PushDrawer_agent_agnostic", root=out).num_episodes == 2
    assert not (tmp_path / ".agnostic.episodes").exists() and not (tmp_path / ".agnostic.partial").exists()
