"""The agent-agnostic encoder: config and checkpoints, objectives and reward, pre-training on real sim
recordings (loss falls, alignment above chance, resume is exact), and the progress-consistency tool."""

import json
import math
import shutil

import numpy as np
import pytest
import torch
from PIL import Image

from lerobot_ag2manip.datasets.frames import Clip, load_clips
from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.data import FrameTupleSampler, scene_change_start
from lerobot_ag2manip.encoder.modeling_encoder import (
    AgentAgnosticEncoder,
    encoder_fingerprint,
    load_encoder,
    random_encoder,
)
from lerobot_ag2manip.encoder.objectives import tcn_loss, vip_loss, visual_reward
from lerobot_ag2manip.encoder.train import PretrainConfig, pretrain
from lerobot_ag2manip.progress.consistency import ground_truth_metrics, object_progress, progress_correlation

SMALL = EncoderConfig(image_size=48, embedding_dim=32)


@pytest.fixture(scope="module")
def hand_recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("enc") / "pick_bag_hand"
    record(
        "PickBag",
        3,
        root,
        cameras="front,left",
        image_height=48,
        image_width=48,
        progress=False,
        embodiment="hand",
        masks=False,
    )
    return root


def test_config_validates_and_round_trips():
    cfg = EncoderConfig(architecture="resnet34", embedding_dim=64, image_size=96, similarity="cosine")
    assert EncoderConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert EncoderConfig.paper() == EncoderConfig("resnet50", 1024, 256)
    with pytest.raises(ValueError, match="architecture='vit'"):
        EncoderConfig(architecture="vit")
    with pytest.raises(ValueError, match="unknown encoder config fields \\['depth'\\]"):
        EncoderConfig.from_dict({"depth": 3})


def test_save_load_is_bit_exact_and_bad_checkpoints_are_named(tmp_path):
    model = random_encoder(SMALL, seed=1)
    frames = np.random.default_rng(0).integers(0, 255, (5, 60, 70, 3), dtype=np.uint8)
    model.save_pretrained(tmp_path / "enc")
    loaded = AgentAgnosticEncoder.from_pretrained(tmp_path / "enc")
    torch.testing.assert_close(model.embed(frames), loaded.embed(frames), rtol=0, atol=0)
    assert model.embed(frames).shape == (5, 32)

    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "config.json").write_text(json.dumps(EncoderConfig(embedding_dim=16).to_dict()))
    (tmp_path / "bad" / "model.safetensors").write_bytes(
        (tmp_path / "enc" / "model.safetensors").read_bytes()
    )
    with pytest.raises(ValueError, match="weights do not match its config.json"):
        AgentAgnosticEncoder.from_pretrained(tmp_path / "bad")
    (tmp_path / "bad" / "config.json").write_text(json.dumps(SMALL.to_dict()))
    (tmp_path / "bad" / "model.safetensors").write_bytes(b"\x00not safetensors")
    with pytest.raises(ValueError, match="model.safetensors is corrupt"):
        AgentAgnosticEncoder.from_pretrained(tmp_path / "bad")
    with pytest.raises(FileNotFoundError, match="no_such_dir: the local path .* does not exist"):
        AgentAgnosticEncoder.from_pretrained(tmp_path / "no_such_dir")
    with pytest.raises(FileNotFoundError, match="is a file, not a directory"):
        AgentAgnosticEncoder.from_pretrained(tmp_path / "enc" / "config.json")
    assert load_encoder("random:3").config == EncoderConfig()
    # The floor at the learned encoders' 64 px: the same seed's weights, only the input size differs.
    small = load_encoder("random:3@64")
    assert small.config.image_size == 64 and encoder_fingerprint("random:3@64") == "random:3@64"
    torch.testing.assert_close(small.trunk.conv1.weight, load_encoder("random:3").trunk.conv1.weight)
    with pytest.raises(
        ValueError, match="encoder 'random:x': expected random or random:SEED, optionally @PX"
    ):
        load_encoder("random:x")
    # Any encoder at another input size: the same weights, frames resized to it; the size is in its name.
    resized = load_encoder(f"{tmp_path / 'enc'}@96")
    assert resized.config.image_size == 96 and resized.embed(frames).shape == (5, 32)
    torch.testing.assert_close(resized.trunk.conv1.weight, loaded.trunk.conv1.weight, rtol=0, atol=0)
    assert encoder_fingerprint(f"{tmp_path / 'enc'}@96") == encoder_fingerprint(tmp_path / "enc") + "@96"


def test_trunk_starts_from_a_local_torchvision_checkpoint_and_sizes_can_be_pinned(tmp_path):
    import torchvision

    reference = torchvision.models.resnet18(weights=None)
    torch.save(reference.state_dict(), tmp_path / "resnet18.pth")
    model = AgentAgnosticEncoder(SMALL)
    model.load_trunk_weights(tmp_path / "resnet18.pth")
    torch.testing.assert_close(model.trunk.conv1.weight, reference.conv1.weight, rtol=0, atol=0)
    torch.save(torchvision.models.resnet34(weights=None).state_dict(), tmp_path / "resnet34.pth")
    with pytest.raises(ValueError, match="does not fit a resnet18"):
        model.load_trunk_weights(tmp_path / "resnet34.pth")
    pinned = AgentAgnosticEncoder(EncoderConfig(image_size=48, embedding_dim=8, pin_size=True))
    with pytest.raises(ValueError, match="frames are 60x60 px: this encoder is pinned to 48x48"):
        pinned.embed(np.zeros((1, 60, 60, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="expected \\(B, H, W, 3\\) uint8"):
        pinned.embed(np.zeros((1, 48, 48, 3), dtype=np.float32))


def test_objectives_prefer_temporal_order_and_the_reward_is_shaped_around_the_start():
    t = torch.linspace(0, 1, 8)[:, None] * torch.ones(8, 4)  # a trajectory on a line
    episode = torch.arange(8)
    ordered, align = tcn_loss(t * 0 + t[0], t * 0 + t[1], t * 0 + t[7], episode)
    reversed_, align_rev = tcn_loss(t * 0 + t[0], t * 0 + t[7], t * 0 + t[1], episode)
    assert ordered < reversed_ and align == 1.0 and align_rev == 0.0
    # VIP with every frame at the goal: V = 0, so L = (1 - gamma) 0 + log E[exp(-(r + 0 - 0))] = -r = 1.
    at_goal = t[-1:].expand(4, 4)
    loss, _ = vip_loss(at_goal, at_goal, at_goal, at_goal)
    assert loss.item() == pytest.approx(1.0, abs=1e-5)

    # Eq. 4 by hand: S = -||z - z_g||, beta = S(z_0, z_g) = -2 here, x = (S - beta) / |beta|,
    # R = exp((1 + 3 [x > 0]) x) - 1, the authors' transform exp(x) - 1 below zero, 10 (exp(2x) - 1) above.
    z0, zg = torch.zeros(4), torch.ones(4)
    z = torch.stack([z0, 0.5 * zg, zg, -zg])  # S = -2, -1, 0, -4 -> x = 0, 0.5, 1, -1
    e = math.e
    torch.testing.assert_close(
        visual_reward(z, z0, zg), torch.tensor([0.0, e**2 - 1, e**4 - 1, e**-1 - 1]), rtol=1e-5, atol=1e-5
    )
    torch.testing.assert_close(
        visual_reward(z, z0, zg, "authors"),
        torch.tensor([0.0, 10 * (e - 1), 10 * (e**2 - 1), e**-1 - 1]),
        rtol=1e-5,
        atol=1e-5,
    )
    torch.testing.assert_close(
        visual_reward(z, z0, zg, "similarity"), torch.tensor([-2.0, -1.0, 0.0, -4.0]), atol=1e-5, rtol=0
    )
    # Cosine: beta = cos(z_0, z_g) = 1/sqrt(2); at the goal x = (1 - beta) / beta = sqrt(2) - 1.
    c0, cg = torch.tensor([1.0, 1.0, 0.0]), torch.tensor([0.0, 1.0, 0.0])
    at_goal_reward = visual_reward(cg[None], c0, cg, kind="cosine")
    torch.testing.assert_close(at_goal_reward, torch.tensor([math.exp(4 * (math.sqrt(2) - 1)) - 1]))
    with pytest.raises(ValueError, match="goal embedding equals the start embedding"):
        visual_reward(z, zg, zg)


def test_spearman_is_one_on_a_monotone_sequence_and_near_zero_when_shuffled():
    goal = torch.ones(16)
    approach = torch.stack([goal * s for s in np.linspace(0, 0.99, 60)])
    assert progress_correlation(approach, goal) > 0.99
    shuffled = approach[torch.from_numpy(np.random.default_rng(0).permutation(60))]
    assert abs(progress_correlation(shuffled, goal)) < 0.3


def test_the_oracle_ceiling_of_a_static_then_monotone_clip_is_its_closed_form():
    # A drawer at rest for n_s frames (the reach; 1e-6 m of physics jitter), then pushed monotonically to
    # its goal, then the goal frame itself, which every rho leaves out.
    n_s, n_m = 70, 30
    rng = np.random.default_rng(0)
    rest = 0.2 + rng.uniform(-1e-6, 1e-6, n_s)
    push = np.linspace(0.2, 0.0, n_m + 2)[1:]  # ends at the goal state 0.0
    states = np.concatenate([rest, push])[:, None]
    progress = object_progress(states)
    assert progress[0] == 0 and progress[-1] == 1
    n = n_s + n_m  # frames before the goal frame
    ceiling = math.sqrt(1 - (n_s**3 - n_s) / (n**3 - n))
    perfect = -np.abs(states[:-1, 0])  # a similarity that is the object state itself
    metrics = ground_truth_metrics(perfect, progress)
    assert metrics["rho_oracle"] == pytest.approx(ceiling, abs=1e-12)
    assert ceiling == pytest.approx(0.8106, abs=1e-4)  # the "about 0.81" for a 70 % reach
    assert metrics["rho_moving"] == metrics["rho_moving_oracle"] == pytest.approx(1.0)
    assert metrics["moving_frames"] == n_m
    assert metrics["pearson"] == pytest.approx(1.0)
    # An encoder that ranks the push backwards is found out on the moving part, which the oracle is not.
    backwards = np.concatenate([perfect[:n_s], perfect[n_s:][::-1]])
    assert ground_truth_metrics(backwards, progress)["rho_moving"] == pytest.approx(-1.0)
    assert object_progress(np.zeros((5, 1))) is None  # the object never moved: nothing to judge


def _cfg(root, out, **kw):
    base = dict(datasets=str(root), output_dir=out, encoder=SMALL, batch_size=6, log_every=1, torch_threads=2)
    return PretrainConfig(**{**base, **kw})


def test_pretraining_lowers_the_loss_and_aligns_above_chance(hand_recording, tmp_path):
    summary = pretrain(
        _cfg(hand_recording, tmp_path / "r3m", objective="r3m", steps=60, lr=3e-4), progress=False
    )
    metrics = [json.loads(x) for x in (tmp_path / "r3m" / "metrics.jsonl").read_text().splitlines()]
    first = np.mean([m["objective_loss"] for m in metrics[:10]])
    last = np.mean([m["objective_loss"] for m in metrics[-10:]])
    assert last < first
    assert np.mean([m["alignment"] for m in metrics[-20:]]) > 0.6
    assert summary["clips"] == 6 and (tmp_path / "r3m" / "training.png").is_file()
    assert AgentAgnosticEncoder.from_pretrained(tmp_path / "r3m" / "encoder").config == SMALL


def test_scene_change_sampling_draws_only_after_the_scene_first_changes():
    frames = np.zeros((50, 8, 8, 3), np.uint8)
    frames[30:] = np.linspace(40, 200, 20, dtype=np.uint8)[:, None, None, None]  # the object moves at 30
    frames[10, 0, 0] = 255  # one bright pixel of residue: 1/64 of the later change, below the threshold
    assert scene_change_start(frames) == 30
    clip = Clip("src", 0, "observation.images.front", "task", frames)
    for objective in ("tcn", "vip"):
        sampler = FrameTupleSampler([clip], objective, batch_size=64, sample_from="scene_change")
        tuples, _ = sampler.sample()
        assert tuples.float().mean(dim=(2, 3, 4)).min() >= 40  # no frame before 30 is ever drawn
    with pytest.raises(ValueError, match="sample_from='late'"):
        PretrainConfig(datasets="x", sample_from="late")


@pytest.mark.parametrize("objective", ["tcn", "vip"])
def test_every_objective_trains_a_few_steps(hand_recording, tmp_path, objective):
    summary = pretrain(
        _cfg(hand_recording, tmp_path / objective, objective=objective, steps=3), progress=False
    )
    assert summary["steps"] == 3 and np.isfinite(summary["final_loss"])


def test_resume_continues_from_the_checkpoint_exactly(hand_recording, tmp_path):
    straight = _cfg(
        hand_recording, tmp_path / "a", objective="tcn", steps=4, checkpoint_every=2, augment=True
    )
    pretrain(straight, progress=False)
    pretrain(_cfg(hand_recording, tmp_path / "b", objective="tcn", steps=2, augment=True), progress=False)
    summary = pretrain(
        _cfg(
            hand_recording,
            tmp_path / "b",
            objective="tcn",
            steps=4,
            checkpoint_every=2,
            augment=True,
            resume=True,
        ),
        progress=False,
    )
    assert summary["resumed_from"] == 2
    a = AgentAgnosticEncoder.from_pretrained(tmp_path / "a" / "encoder").state_dict()
    b = AgentAgnosticEncoder.from_pretrained(tmp_path / "b" / "encoder").state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    with pytest.raises(ValueError, match="other settings: \\['lr'\\]"):
        pretrain(_cfg(hand_recording, tmp_path / "b", steps=6, lr=1.0, resume=True), progress=False)
    with pytest.raises(FileExistsError, match="is not empty"):
        pretrain(_cfg(hand_recording, tmp_path / "b", steps=6), progress=False)


def test_bad_data_is_refused_or_counted(hand_recording, tmp_path):
    with pytest.raises(ValueError, match="no camera key 'observation.images.top'"):
        load_clips([hand_recording], camera="top", progress=False)
    with pytest.raises(FileNotFoundError, match="is not a LeRobotDataset"):
        load_clips([tmp_path], progress=False)
    clips, _ = load_clips([hand_recording], camera="front", image_size=32, progress=False)
    lengths = sorted(len(c.frames) for c in clips)
    kept, skipped = load_clips([hand_recording], "front", 32, min_frames=lengths[-1], progress=False)
    assert skipped == sum(n < lengths[-1] for n in lengths) and len(kept) == 3 - skipped
    with pytest.raises(ValueError, match="no clip of at least 100000 frames"):
        load_clips([hand_recording], min_frames=100000, progress=False)
    assert clips[0].frames.shape[1:] == (32, 32, 3)
    # A damaged video: named, with the episode and the first frame that cannot be decoded.
    damaged = tmp_path / "damaged"
    shutil.copytree(hand_recording, damaged)
    (video,) = damaged.glob("videos/observation.images.front/**/*.mp4")
    data = bytearray(video.read_bytes())
    video.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"video .*front.*\.mp4 cannot be decoded at episode \d+ frame \d+"):
        load_clips([damaged], camera="front", progress=False)
    for flags, message in (
        ({"lr": 0.0}, "lr=0.0: expected a learning rate in"),
        ({"lr": float("nan")}, "lr=nan"),
        ({"lambda1": -1.0}, "lambda1=-1.0, lambda2=1e-05: expected finite weights >= 0"),
        ({"lambda1": 0.0, "lambda2": 0.0}, "not both 0"),
        ({"gamma": 1.5}, "gamma=1.5"),
    ):
        with pytest.raises(ValueError, match=message):
            _cfg(hand_recording, tmp_path / "bad", **flags)
    # A loss that overflows (a penalty weight near float32's limit): stopped before the step, with the step
    # number, and nothing written as if it had trained.
    with pytest.raises(
        FloatingPointError, match=r"diverged at step 1: loss = inf .*last good checkpoint: none"
    ):
        pretrain(_cfg(hand_recording, tmp_path / "inf", steps=4, lambda2=1e38), progress=False)
    assert not (tmp_path / "inf" / "encoder").exists() and not list((tmp_path / "inf").glob("**/step_*"))


def test_progress_cli_writes_the_table_and_curves(hand_recording, tmp_path):
    from lerobot_ag2manip.scripts.progress import ProgressConfig, run

    random_encoder(SMALL, seed=2).save_pretrained(tmp_path / "small")
    result = run(
        ProgressConfig(
            datasets=str(hand_recording),
            encoders=f"small={tmp_path / 'small'},random",
            camera="front",
            output_dir=tmp_path / "progress",
        )
    )
    overall = {r["encoder"]: r for r in result["summary"] if r["task"] == "overall"}
    assert set(overall) == {"small", "random"} and overall["small"]["clips"] == 3
    # The recording holds the bag's state: every clip has its ceiling, which is the encoder's own.
    assert overall["small"]["ground_truth_clips"] == 3
    assert overall["small"]["rho_oracle_mean"] == overall["random"]["rho_oracle_mean"]
    assert 0.5 < overall["small"]["rho_oracle_mean"] < 0.95  # the reach ties; the lift is monotone
    report = (tmp_path / "progress" / "progress.md").read_text()
    assert "| small |" in report and "oracle ceiling" in report
    assert (tmp_path / "progress" / "curves.png").is_file()
    # rho against scipy on embeddings of frames LeRobotDataset decodes: time vs -||z_t - z_last||, t < last.
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from scipy.stats import spearmanr

    dataset = LeRobotDataset("local/hand", root=hand_recording)
    encoder = AgentAgnosticEncoder.from_pretrained(tmp_path / "small")
    rows = {r["episode"]: r for r in result["rows"] if r["encoder"] == "small"}
    for episode in range(dataset.num_episodes):
        start, stop = (
            int(dataset.meta.episodes[episode][k]) for k in ("dataset_from_index", "dataset_to_index")
        )
        frames = torch.stack([dataset[i]["observation.images.front"] for i in range(start, stop)])
        z = encoder.embed((frames.permute(0, 2, 3, 1) * 255).round().to(torch.uint8))
        distance = (z[:-1] - z[-1]).norm(dim=1).numpy()
        expected = spearmanr(np.arange(len(distance)), -distance).statistic
        assert rows[episode]["rho"] == pytest.approx(expected, abs=0.02), episode
    # A goal image is checked against the dataset's camera size (48 px here; 4:3 cannot be resized to it).
    Image.new("RGB", (64, 48)).save(tmp_path / "goal.png")
    with pytest.raises(ValueError, match="goal image .*goal.png is 64x48 px: expected the camera's 48x48"):
        run(ProgressConfig(datasets=str(hand_recording), camera="front", goal_image=tmp_path / "goal.png"))
    from lerobot_ag2manip.scripts.annotate import AnnotateConfig
    from lerobot_ag2manip.scripts.annotate import run as annotate

    with pytest.raises(
        ValueError, match=r"camera='all': progress is measured in one camera; pick one of \['front', 'left'\]"
    ):
        annotate(
            AnnotateConfig(dataset_root=hand_recording, encoder_path=str(tmp_path / "small"), camera="all")
        )
    assert not (hand_recording / "sarm_progress.parquet").exists()


@pytest.mark.slow
def test_distributed_launch_trains_on_two_processes_without_code_changes(hand_recording, tmp_path):
    """Two CPU processes through torchrun, the launcher ``accelerate launch --multi_gpu`` runs on GPUs;
    Accelerate sees the distributed environment and the script is unchanged."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    torchrun = Path(sys.executable).parent / "torchrun"
    out = tmp_path / "ddp"
    result = subprocess.run(
        [
            str(torchrun), "--nproc_per_node", "2", "-m", "lerobot_ag2manip.scripts.pretrain",
            f"--datasets={hand_recording}", f"--output_dir={out}", "--steps=3", "--batch_size=4",
            "--encoder.image_size=48", "--encoder.embedding_dim=16", "--log_every=1",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "ACCELERATE_USE_CPU": "true", "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["processes"] == 2 and summary["steps"] == 3
    AgentAgnosticEncoder.from_pretrained(out / "encoder")


def test_from_pretrained_resolves_a_hub_id_through_the_local_hub_cache(tmp_path, monkeypatch):
    """The Hub code path, offline: a repo laid out in the Hugging Face cache as a download leaves it."""
    import huggingface_hub.constants

    cache = tmp_path / "hub"
    snapshot = cache / "models--someone--ag2manip-encoder" / "snapshots" / ("a" * 40)
    random_encoder(SMALL, seed=4).save_pretrained(snapshot)
    (cache / "models--someone--ag2manip-encoder" / "refs").mkdir()
    (cache / "models--someone--ag2manip-encoder" / "refs" / "main").write_text("a" * 40)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    model = AgentAgnosticEncoder.from_pretrained("someone/ag2manip-encoder")
    frames = np.zeros((2, 48, 48, 3), dtype=np.uint8)
    torch.testing.assert_close(
        model.embed(frames), random_encoder(SMALL, seed=4).embed(frames), rtol=0, atol=0
    )
    # The Hub's own reason survives (offline: not in the cache, and HF_HUB_OFFLINE forbids a download).
    with pytest.raises(
        FileNotFoundError, match="someone/missing: .* the Hub cannot provide it: .*HF_HUB_OFFLINE"
    ):
        AgentAgnosticEncoder.from_pretrained("someone/missing")
    # A mistyped local path under an existing folder is a valid repo id, but never sent to the Hub.
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match="encoder hub/encoder: the local path hub/encoder does not"):
        AgentAgnosticEncoder.from_pretrained("hub/encoder")
