"""The ag2manip_awr policy (and ag2manip_act, ACT with per-sample losses for RA-BC) on real recordings."""

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from cli import TINY_ACT, run_cli, train_tiny
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors
from PIL import Image

from lerobot_ag2manip.datasets.frames import load_clips
from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.modeling_encoder import random_encoder
from lerobot_ag2manip.encoder.objectives import progress_fraction
from lerobot_ag2manip.policies.ag2manip_act import Ag2ManipACTConfig
from lerobot_ag2manip.policies.ag2manip_awr import Ag2ManipAWRConfig
from lerobot_ag2manip.policies.ag2manip_awr.modeling_ag2manip_awr import random_shift
from lerobot_ag2manip.policies.ag2manip_awr.processor_ag2manip_awr import fr3_action_limits
from lerobot_ag2manip.progress.annotation import RABC_FILE, annotate_progress, cached_progress, write_parquet
from lerobot_ag2manip.progress.weights import advantage_table, awr_weights, effective_sample_size

CHUNK = 8


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Two real PushDrawer expert episodes (64 px, front camera) and a saved small encoder."""
    root = tmp_path_factory.mktemp("awr")
    record("PushDrawer", 2, root / "data", cameras="front", image_height=64, image_width=64, progress=False)
    random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=0).save_pretrained(root / "encoder")
    yield root
    shutil.rmtree(root)


def make_config(demos, **overrides) -> Ag2ManipAWRConfig:
    fields = {
        "encoder_path": str(demos / "encoder"),
        "chunk_size": CHUNK,
        "n_action_steps": 4,
        "hidden_dim": 64,
        "image_feature_dim": 32,
        "device": "cpu",
        "progress_cache_dir": str(demos / "cache"),
    }
    return Ag2ManipAWRConfig(**{**fields, **overrides})


def training_batch(demos, meta, preprocessor, frames=(0, 20, 40, 60)) -> dict:
    dataset = LeRobotDataset(
        "local/data", root=demos / "data", delta_timestamps={"action": [i / meta.fps for i in range(CHUNK)]}
    )
    return preprocessor(torch.utils.data.default_collate([dataset[i] for i in frames]))


def test_config_round_trips_through_config_json(demos, tmp_path):
    config = make_config(demos, awr_temperature=12.5, goal_image="goal.png", weighting="uniform")
    config._save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["type"] == "ag2manip_awr"
    loaded = PreTrainedConfig.from_pretrained(tmp_path)
    assert isinstance(loaded, Ag2ManipAWRConfig)
    for name in ("awr_temperature", "goal_image", "weighting", "chunk_size", "encoder_path"):
        assert getattr(loaded, name) == getattr(config, name)
    with pytest.raises(ValueError, match="weighting='best'"):
        make_config(demos, weighting="best")
    with pytest.raises(ValueError, match="n_action_steps=9"):
        make_config(demos, n_action_steps=9)
    assert Ag2ManipAWRConfig(device="cpu").encoder_path == "default"  # the shipped encoder, logged


def test_the_cosine_schedule_anneals_the_learning_rate_to_zero_over_the_run(demos):
    config = make_config(demos, lr_schedule="cosine", optimizer_lr=1e-3)
    optimizer = config.get_optimizer_preset().build([torch.nn.Parameter(torch.zeros(1))])
    scheduler = config.get_scheduler_preset().build(optimizer, num_training_steps=100)
    rates = []
    for _ in range(101):
        rates.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    assert rates[0] == pytest.approx(1e-3) and rates[50] == pytest.approx(5e-4) and rates[100] == 0.0
    assert all(a >= b for a, b in zip(rates, rates[1:], strict=False))
    assert make_config(demos).get_scheduler_preset() is None  # constant, as before
    with pytest.raises(ValueError, match="lr_schedule='linear': expected one of"):
        make_config(demos, lr_schedule="linear")


def test_forward_select_action_and_checkpoint_round_trip(demos, tmp_path):
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    torch.manual_seed(0)
    config = make_config(demos, freeze_backbone=False)
    policy = make_policy(config, ds_meta=meta)
    pre, post = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre)
    before = {k: v.clone() if torch.is_tensor(v) else v for k, v in batch.items()}

    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
    policy.train()
    losses = []
    for _ in range(40):
        loss, info = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.75 * losses[0], losses
    assert set(info) >= {"l1_loss", "awr_weight_mean"}
    assert set(batch) == set(before)  # forward does not touch the caller's batch
    for key, value in before.items():
        if torch.is_tensor(value):
            assert torch.equal(batch[key], value), key
    policy.eval()  # no dropout: the calls below see one network
    per_sample, _ = policy.forward(batch, reduction="none")
    assert per_sample.shape == (4,)

    # The AWR mean is sum(w l) / sum(w) with the weights of the batch's frames.
    weights = policy.sample_weights[batch["index"].long()]
    expected = (weights * per_sample).sum() / weights.sum()
    assert torch.allclose(policy.forward(batch)[0], expected, atol=1e-6)

    policy.save_pretrained(tmp_path / "ckpt")
    pre.save_pretrained(tmp_path / "ckpt")
    post.save_pretrained(tmp_path / "ckpt")
    observation = {k: v[:1] for k, v in batch.items() if k.startswith("observation.")}
    policy.reset()
    actions = [post(policy.select_action(observation)) for _ in range(6)]  # crosses a chunk boundary
    assert actions[0].shape == (1, 8)

    config_loaded = PreTrainedConfig.from_pretrained(tmp_path / "ckpt")
    config_loaded.encoder_path = str(tmp_path / "gone")  # a checkpoint needs no encoder folder
    shutil.copytree(tmp_path / "ckpt", tmp_path / "moved")
    loaded = type(policy).from_pretrained(tmp_path / "moved", config=config_loaded)
    _, post_loaded = make_pre_post_processors(config_loaded, pretrained_path=str(tmp_path / "moved"))
    loaded.reset()
    again = [post_loaded(loaded.select_action(observation)) for _ in range(6)]
    for a, b in zip(actions, again, strict=True):
        assert torch.equal(a, b)


def test_frozen_backbone_features_are_cached_exactly(demos):
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    config = make_config(demos, weighting="uniform")
    policy = make_policy(config, ds_meta=meta)
    pre, _ = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre, frames=(0, 33, 77, meta.total_frames - 1))
    key = "observation.images.front"
    assert policy.feature_cache[key].shape == (meta.total_frames, 64)
    policy.train()
    cached = policy.image_features(batch, key)
    policy.eval()
    with torch.no_grad():
        computed = policy.image_features(batch, key)
    assert torch.allclose(cached, computed, atol=1e-5), (cached - computed).abs().max()


@pytest.mark.parametrize(
    ("pooling", "encoder_size", "shape", "features"),
    [("spatial_softmax", None, (256, 4, 4), 2 * 16), ("flatten", 96, (256, 6, 6), 16 * 36)],
)
def test_spatial_features_overfit_two_episodes_and_round_trip(
    demos, tmp_path, pooling, encoder_size, shape, features
):
    """The frozen encoder's stage-3 map (4 x 4 at its own 64 px, 6 x 6 at 96 px) pooled into keypoints or
    flattened: the cache holds the maps, the head fits both episodes' actions, and a checkpoint gives the
    same actions after loading."""
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    torch.manual_seed(0)
    config = make_config(
        demos, weighting="uniform", image_pooling=pooling, encoder_image_size=encoder_size,
        spatial_keypoints=16, dropout=0.0,
    )  # fmt: skip
    policy = make_policy(config, ds_meta=meta)
    key = "observation.images.front"
    assert policy.backbone.out_shape == shape and policy.pool.out_dim == features
    assert policy.feature_cache[key].shape == (meta.total_frames, int(np.prod(shape)))
    pre, post = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre, frames=range(0, meta.total_frames, 2))
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
    policy.train()
    for _ in range(300):
        loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy.eval()
    with torch.no_grad():
        fitted = policy.forward(batch)[0].item()
        cached = policy.image_features(batch, key)
    assert fitted < 0.1, fitted  # L1 in normalised action units, over both episodes' frames
    policy.train()
    difference = (policy.image_features(batch, key) - cached).abs().max().item()
    assert difference < 1e-4, difference  # the cache is the map

    policy.save_pretrained(tmp_path / "ckpt")
    post.save_pretrained(tmp_path / "ckpt")
    loaded = type(policy).from_pretrained(
        tmp_path / "ckpt", config=PreTrainedConfig.from_pretrained(tmp_path / "ckpt")
    )
    observation = {k: v[:3] for k, v in batch.items() if k.startswith("observation.")}
    policy.reset()
    loaded.reset()
    assert torch.equal(policy.select_action(observation), loaded.select_action(observation))
    with pytest.raises(ValueError, match="image_pooling='max'"):
        make_config(demos, image_pooling="max")
    with pytest.raises(ValueError, match="spatial_layer=5"):
        make_config(demos, spatial_layer=5)


def test_postprocessor_clamps_to_fr3_limits(demos):
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    config = make_config(demos, weighting="uniform")
    make_policy(config, ds_meta=meta)
    _, post = make_pre_post_processors(config, dataset_stats=meta.stats)
    low, high = map(torch.tensor, fr3_action_limits())
    huge = torch.full((2, 8), 1e3)
    huge[1] = -1e3
    out = post(huge)  # normalised actions far outside: unnormalised they pass every limit
    assert torch.allclose(out[0], high.float()) and torch.allclose(out[1], low.float())
    assert high[7] == pytest.approx(0.08) and low[7] == 0.0


def test_weights_favour_transitions_toward_the_goal(demos):
    """On real recorded episodes and the task's goal image, transitions toward the goal outweigh the same
    frames played backwards (away from it); the policy's table is min(exp(tau A), w_max) of the annotation."""
    encoder = random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=0)
    goal_file = demos / "data" / "goal_images" / "front_agent.png"
    z_goal = encoder.embed(np.array(Image.open(goal_file).convert("RGB"))[None])
    table = annotate_progress(demos / "data", encoder, "front", goal_image=goal_file, show_progress=False)
    clips, _ = load_clips([demos / "data"], "front", 64, progress=False)
    for clip in clips:
        z = encoder.embed(clip.frames)
        toward = progress_fraction(z, z[:1], z_goal).numpy()
        away = progress_fraction(z.flip(0), z[-1:], z_goal).numpy()
        assert np.allclose(table[table.episode_index == clip.episode].progress, toward, atol=1e-5)
        w_toward = awr_weights(toward[CHUNK:] - toward[:-CHUNK], 30.0, 20.0)
        w_away = awr_weights(away[CHUNK:] - away[:-CHUNK], 30.0, 20.0)
        # geometric means: a few near-goal frames with a tiny |beta| would dominate an arithmetic one
        geo_toward, geo_away = np.exp(np.log(w_toward).mean()), np.exp(np.log(w_away).mean())
        assert geo_toward > 1.0 > geo_away, (geo_toward, geo_away)


def test_policy_weights_are_the_known_advantages_of_a_progress_table(demos, tmp_path):
    """A table of known progress in the policy's cache: episode 0 gains 0.02 per frame, episode 1 loses 0.01.
    With k = 8, tau = 30, w_max = 20: w = min(exp(30 * 0.16), 20) = 20 inside episode 0, exp(30 * 0.02 * 2)
    two frames before its end (the horizon clamps to the last frame), exp(-30 * 0.08) inside episode 1."""
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    config = make_config(demos, progress_cache_dir=str(tmp_path))
    make_policy(config, ds_meta=meta)
    (path,) = tmp_path.glob("*.parquet")
    table = pd.read_parquet(path)
    slope = np.where(table.episode_index == 0, 0.02, -0.01)
    table["progress"] = table["progress_sparse"] = slope * table.frame_index
    table.to_parquet(path)
    weights = make_policy(config, ds_meta=meta).sample_weights.numpy()
    second = int(meta.episodes[1]["dataset_from_index"])
    assert weights[: second - CHUNK] == pytest.approx(20.0)
    assert weights[second - 3] == pytest.approx(np.exp(30 * 0.02 * 2), rel=1e-5)
    assert weights[second - 1] == pytest.approx(1.0)  # the last frame: no future, advantage 0
    assert weights[second : second + 10] == pytest.approx(np.exp(-30 * 0.08), rel=1e-5)
    # The paper's next-observation advantage (k = 1), and RA-BC's hard mask of regressing samples.
    config = make_config(
        demos, progress_cache_dir=str(tmp_path), advantage_horizon=1, awr_mask_regressing=True
    )
    weights = make_policy(config, ds_meta=meta).sample_weights.numpy()
    assert weights[: second - 1] == pytest.approx(np.exp(30 * 0.02), rel=1e-5)
    assert weights[second : second + 10] == pytest.approx(0.0)


def test_dataset_normalisation_does_not_magnify_an_episode_that_starts_near_the_goal():
    """Two episodes gain the same similarity per frame; the second starts 4x nearer the goal. Per-episode
    progress makes its advantage 4x larger; the dataset's scale keeps them equal."""
    frames = np.arange(12)
    table = pd.DataFrame(
        {
            "index": np.r_[frames, 12 + frames],
            "episode_index": np.repeat([0, 1], 12),
            "frame_index": np.r_[frames, frames],
            "similarity": np.r_[-8.0 + 0.1 * frames, -2.0 + 0.1 * frames],
        }
    )
    table["progress"] = table.groupby("episode_index")["similarity"].transform(
        lambda s: (s - s.iloc[0]) / abs(s.iloc[0])
    )
    episode = advantage_table(table, 1, "episode")["advantage"].to_numpy()
    dataset = advantage_table(table, 1, "dataset")["advantage"].to_numpy()
    assert episode[0] == pytest.approx(0.1 / 8) and episode[12] == pytest.approx(0.1 / 2)
    assert dataset[0] == pytest.approx(0.1 / 5) and dataset[12] == pytest.approx(0.1 / 5)
    assert effective_sample_size(np.ones(10)) == pytest.approx(1.0)
    assert effective_sample_size(np.r_[np.ones(5), np.zeros(5)]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="advantage_normalization='step'"):
        advantage_table(table, 1, "step")
    with pytest.raises(ValueError, match="advantage_horizon=0: expected at least 1"):
        Ag2ManipAWRConfig(encoder_path="x", advantage_horizon=0)


def test_progress_cache_is_keyed_by_dataset_and_encoder(demos, tmp_path):
    torch.manual_seed(0)
    first, path = cached_progress(demos / "data", demos / "encoder", "front", cache_dir=tmp_path)
    after_computing = torch.rand(1)
    torch.manual_seed(0)
    again, path_again = cached_progress(demos / "data", demos / "encoder", "front", cache_dir=tmp_path)
    assert path_again == path and first.equals(again)
    # Computed or read, the table leaves the caller's random stream where it was: a policy trains alike.
    assert torch.equal(torch.rand(1), after_computing)
    other = tmp_path / "other_encoder"
    random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=1).save_pretrained(other)
    changed, path_changed = cached_progress(demos / "data", other, "front", cache_dir=tmp_path)
    assert path_changed != path and not np.allclose(changed.progress, first.progress)
    assert len(list(tmp_path.glob("*.parquet"))) == 2
    # An edited video of the very same byte size is new content: a new table, not the stale one.
    edited = tmp_path / "edited"
    shutil.copytree(demos / "data", edited)
    (video,) = edited.glob("videos/**/*.mp4")
    size = video.stat().st_size
    _same_size_edit(video)
    assert video.stat().st_size == size
    fresh, path_fresh = cached_progress(edited, demos / "encoder", "front", cache_dir=tmp_path)
    assert path_fresh != path and not np.allclose(fresh.similarity, first.similarity)


def _same_size_edit(video: Path) -> None:
    """Rewrite ``video`` with inverted colours, padded by an MP4 ``free`` box to its old byte size."""
    import av

    size = video.stat().st_size
    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        fps = int(stream.average_rate)
        frames = [255 - f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    tmp = video.with_suffix(".edit.mp4")
    for crf in (40, 50, 63):  # coarser until the new file is smaller
        with av.open(str(tmp), "w") as out:
            stream = out.add_stream("libsvtav1", rate=fps, options={"crf": str(crf)})
            stream.width, stream.height, stream.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
            for frame in frames:
                out.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
            out.mux(stream.encode())
        pad = size - tmp.stat().st_size
        if pad >= 8:
            break
    with open(tmp, "ab") as f:
        f.write(pad.to_bytes(4, "big") + b"free" + bytes(pad - 8))
    tmp.replace(video)


def test_start_up_errors_name_the_input(demos, tmp_path):
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    # A progress table with a hole, or a NaN: named, not trained on as weight 1.
    config = make_config(demos, progress_cache_dir=str(tmp_path / "cache"))
    make_policy(config, ds_meta=meta)
    (path,) = (tmp_path / "cache").glob("*.parquet")
    table = pd.read_parquet(path)
    second = int(meta.episodes[1]["dataset_from_index"])
    table.drop(index=second + 7).to_parquet(path)
    with pytest.raises(ValueError, match=r"no finite AWR weight .* for episode 1 frame 7 \(global index"):
        make_policy(config, ds_meta=meta)
    table.loc[3, "progress"] = np.nan
    table.to_parquet(path)
    with pytest.raises(ValueError, match=r"for episode 0 frame 3 \(global index 3; 1 of \d+ frames\)"):
        make_policy(config, ds_meta=meta)
    # A NaN action in the data itself; and an encoder whose weights hold a NaN.
    broken = tmp_path / "nan_action"
    shutil.copytree(demos / "data", broken)
    (data_file,) = broken.glob("data/**/*.parquet")
    frames = pd.read_parquet(data_file)
    frames.at[second + 3, "action"] = np.full(8, np.nan, dtype=np.float32)
    frames.to_parquet(data_file)
    broken_meta = LeRobotDatasetMetadata("local/data", root=broken)
    with pytest.raises(ValueError, match=r"action of episode 1 frame 3 = \[nan, .*expected finite values"):
        make_policy(make_config(demos, weighting="uniform"), ds_meta=broken_meta)
    nan_encoder = random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=0)
    with torch.no_grad():
        next(nan_encoder.parameters()).view(-1)[0] = float("nan")
    nan_encoder.save_pretrained(tmp_path / "nan_encoder")
    with pytest.raises(
        ValueError, match=r"episode 0 \(observation.images.front\): the encoder gave a non-finite"
    ):
        cached_progress(demos / "data", tmp_path / "nan_encoder", "front", cache_dir=tmp_path / "cache2")
    assert not list((tmp_path / "cache2").glob("*.parquet"))
    with pytest.raises(ValueError, match="no image feature 'observation.images.left'"):
        make_policy(make_config(demos, progress_camera="left"), ds_meta=meta)
    with pytest.raises(ValueError, match="policy.encoder_path=.*does not load"):
        make_policy(make_config(demos, encoder_path=str(tmp_path / "missing")), ds_meta=meta)
    with pytest.raises(ValueError, match="shorter than the advantage horizon|fewer frames"):
        make_policy(make_config(demos, chunk_size=500, n_action_steps=1), ds_meta=meta)
    Image.new("RGB", (32, 48)).save(tmp_path / "goal.png")
    with pytest.raises(ValueError, match="goal image .* is 32x48 px: expected the camera's 64x64"):
        make_policy(make_config(demos, goal_image=str(tmp_path / "goal.png")), ds_meta=meta)
    pinned = tmp_path / "pinned"
    random_encoder(EncoderConfig(embedding_dim=64, image_size=96, pin_size=True)).save_pretrained(pinned)
    with pytest.raises(ValueError, match="pinned to 96x96"):
        make_policy(make_config(demos, encoder_path=str(pinned), weighting="uniform"), ds_meta=meta)


def test_rabc_reads_our_progress_and_act_gives_per_sample_losses(demos):
    from lerobot.rewards.sarm.rabc import RABCWeights

    encoder = random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=0)
    table = annotate_progress(demos / "data", encoder, "front", show_progress=False)
    assert "progress_dense" not in table and np.array_equal(table.progress_sparse, table.progress)
    # Known answers: episode 0 progresses by 0.1 per frame, episode 1 regresses by as much. RA-BC gives a
    # chunk that progresses more than kappa weight 1, one that regresses 0, then rescales to sum to the batch.
    frames = np.arange(30)
    known = pd.DataFrame(
        {
            "index": np.arange(60),
            "episode_index": np.repeat([0, 1], 30),
            "frame_index": np.tile(frames, 2),
            "similarity": 0.0,
            "progress": np.concatenate([0.1 * frames, -0.1 * frames]),
        }
    )
    known["progress_sparse"] = known.progress
    path = write_parquet(known[table.columns], demos / "rabc" / RABC_FILE)
    weighter = RABCWeights(progress_path=path, chunk_size=CHUNK, device=torch.device("cpu"))
    weights, stats = weighter.compute_batch_weights({"index": torch.tensor([0, 5, 30, 35])})
    torch.testing.assert_close(weights, torch.tensor([2.0, 2.0, 0.0, 0.0]), atol=1e-6, rtol=0)
    assert stats["num_zero_weight"] == 2 and stats["num_full_weight"] == 2
    with pytest.raises(ValueError, match="progress_dense"):  # no copied column pretends to be SARM's
        RABCWeights(progress_path=path, chunk_size=CHUNK, head_mode="dense", device=torch.device("cpu"))

    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    config = Ag2ManipACTConfig(
        device="cpu", pretrained_backbone_weights=None, dim_model=32, n_heads=2, dim_feedforward=64,
        n_encoder_layers=1, n_decoder_layers=1, chunk_size=CHUNK, n_action_steps=CHUNK,
    )  # fmt: skip
    policy = make_policy(config, ds_meta=meta)
    pre, _ = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre)
    policy.train()  # with the VAE term; the same seed gives both calls the same dropout and latent sample
    torch.manual_seed(0)
    mean, _ = policy.forward(batch)
    torch.manual_seed(0)
    per_sample, _ = policy.forward(batch, reduction="none")
    assert per_sample.shape == (4,)
    assert torch.allclose(per_sample.mean(), mean, atol=1e-5)


@pytest.mark.slow
def test_rabc_on_our_progress_trains_ag2manip_act(demos, tmp_path):
    """(lerobot-train and lerobot-eval of ag2manip_awr itself: tests/test_learn.py.)"""
    # RA-BC on our progress: the annotation CLI writes the parquet where lerobot-train looks by default.
    run_cli(
        ["ag2manip-annotate", f"--dataset_root={demos / 'data'}", f"--encoder_path={demos / 'encoder'}"],
        tmp_path,
    )
    assert pd.read_parquet(demos / "data" / RABC_FILE).columns.tolist()[:2] == ["index", "episode_index"]
    act = [flag.replace("--policy.type=act", "--policy.type=ag2manip_act") for flag in TINY_ACT]
    rabc_flags = [*act, "--sample_weighting.type=rabc", "--log_freq=1"]
    checkpoint, proc = train_tiny(demos / "data", "local/data", tmp_path / "rabc", tmp_path, rabc_flags)
    assert "sample_weight" in proc.stdout + proc.stderr


def test_dataset_copies_that_keep_less(demos, tmp_path):
    from lerobot_ag2manip.datasets.edit import first_episodes, without_environment_state

    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    first = first_episodes(demos / "data", tmp_path / "first", 1, "local/data")
    kept = LeRobotDatasetMetadata("local/data", root=first)
    assert kept.total_episodes == 1 and kept.total_frames == meta.episodes["length"][0]
    assert not list(tmp_path.glob(".*partial"))
    with pytest.raises(ValueError, match="episodes=2: expected 1 to 1 of the 2"):
        first_episodes(demos / "data", tmp_path / "all", 2, "local/data")
    plain = without_environment_state(first, tmp_path / "plain", "local/data")
    features = LeRobotDatasetMetadata("local/data", root=plain).features
    assert "observation.environment_state" not in features and "observation.images.front" in features
    with pytest.raises(ValueError, match="has no observation.environment_state"):
        without_environment_state(plain, tmp_path / "again", "local/data")
    plain_meta = LeRobotDatasetMetadata("local/data", root=plain)
    with pytest.raises(ValueError, match="use_object_state=true needs observation.environment_state"):
        make_policy(make_config(demos, weighting="uniform", use_object_state=True), ds_meta=plain_meta)


def test_object_state_is_read_only_when_asked(demos):
    """The oracle input: the objects' true state beside the images changes the actions; by default the
    recorded state is dropped, as a real arm has no such sensor."""
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    object_dim = meta.features["observation.environment_state"]["shape"][0]
    torch.manual_seed(0)
    default = make_policy(make_config(demos, weighting="uniform"), ds_meta=meta)
    assert "observation.environment_state" not in default.config.input_features
    config = make_config(demos, weighting="uniform", use_object_state=True)
    policy = make_policy(config, ds_meta=meta)
    assert policy.head[0].in_features == default.head[0].in_features + object_dim
    pre, _ = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre)
    assert batch["observation.environment_state"].shape == (4, object_dim)
    moved = {**batch, "observation.environment_state": batch["observation.environment_state"] + 1.0}
    chunk = policy.predict_action_chunk(batch)  # (B, chunk_size, action_dim)
    assert chunk.shape == (4, CHUNK, 8)
    assert not torch.allclose(chunk, policy.predict_action_chunk(moved))


def test_random_shift_moves_training_images_only(demos):
    images = torch.rand(3, 3, 16, 16)
    shifted = random_shift(images, 4)
    assert shifted.shape == images.shape
    for original, moved in zip(images, shifted, strict=True):  # each a translate of its own image
        assert any(
            torch.equal(moved[:, 4:12, 4:12], original[:, 4 + dy : 12 + dy, 4 + dx : 12 + dx])
            for dy in range(-4, 5)
            for dx in range(-4, 5)
        )
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    config = make_config(demos, weighting="uniform", random_shift=4)
    policy = make_policy(config, ds_meta=meta)
    assert policy.feature_cache == {}  # the backbone runs on each augmented batch
    pre, _ = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre)
    key = "observation.images.front"
    policy.train()
    assert not torch.equal(policy.image_features(batch, key), policy.image_features(batch, key))
    policy.eval()
    assert torch.equal(policy.image_features(batch, key), policy.backbone_features(batch[key]))
    with pytest.raises(ValueError, match="random_shift=17"):
        make_config(demos, random_shift=17)


def test_state_noise_moves_the_training_state_only(demos):
    """With ``state_noise`` the head reads a perturbed state while training (the targets stay the recorded
    actions) and the true state in evaluation."""
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    config = make_config(demos, weighting="uniform", state_noise=0.2, dropout=0.0)
    policy = make_policy(config, ds_meta=meta)
    pre, _ = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre)
    policy.train()
    assert not torch.equal(policy.predict_normalized_chunk(batch), policy.predict_normalized_chunk(batch))
    policy.eval()
    assert torch.equal(policy.predict_normalized_chunk(batch), policy.predict_normalized_chunk(batch))
    for wrong in (-0.1, 1.5):
        with pytest.raises(ValueError, match=f"state_noise={wrong}: expected 0"):
            make_config(demos, state_noise=wrong)


def test_absolute_action_dims_do_not_follow_the_state(demos, tmp_path):
    """Under relative actions, the dimensions in ``absolute_action_dims`` (the gripper) are predicted as
    values: with the head's output held at zero, a change of the state moves the joints' chunk (offsets
    from the state) and not the gripper's. The split is saved with the weights; a checkpoint without it
    loads as all-relative, as it was trained."""
    from safetensors.torch import load_file, save_file

    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    pre, _ = make_pre_post_processors(make_config(demos), dataset_stats=meta.stats)
    batch = training_batch(demos, meta, pre)
    shifted = {**batch, "observation.state": batch["observation.state"] + 1.0}
    moves = {}
    for dims in ([], [-1]):
        policy = make_policy(make_config(demos, weighting="uniform", absolute_action_dims=dims), ds_meta=meta)
        policy.eval()
        torch.nn.init.zeros_(policy.head[-1].weight)  # the head adds nothing: the chunk is the offset base
        torch.nn.init.zeros_(policy.head[-1].bias)
        change = policy.predict_normalized_chunk(shifted) - policy.predict_normalized_chunk(batch)
        moves[len(dims)] = change.abs().amax(dim=(0, 1))  # (action_dim,)
    assert torch.all(moves[0] > 0.1)  # all-relative: every dimension follows the state
    assert torch.all(moves[1][:7] > 0.1) and moves[1][7] == 0
    assert policy.relative_mask.tolist() == [1.0] * 7 + [0.0]
    policy.save_pretrained(tmp_path / "split")
    assert type(policy).from_pretrained(tmp_path / "split").relative_mask.tolist() == [1.0] * 7 + [0.0]
    weights = load_file(tmp_path / "split" / "model.safetensors")
    del weights["relative_mask"]  # a checkpoint from before the split
    save_file(weights, tmp_path / "split" / "model.safetensors")
    assert type(policy).from_pretrained(tmp_path / "split").relative_mask.tolist() == [1.0] * 8
    with pytest.raises(ValueError, match=r"absolute_action_dims=\[8\]: the action has 8 dimensions"):
        make_policy(make_config(demos, absolute_action_dims=[8]), ds_meta=meta)


def test_temporal_ensembling_executes_the_weighted_mean_of_the_chunks_planned_for_the_step(demos):
    """With ``temporal_ensemble_coeff`` the policy predicts at every step and executes, for step t, the mean
    of what the chunks of steps t, t-1, ... planned for t, the oldest weighted most (exp(-m i), i = 0 the
    oldest); ``reset`` forgets the chunks."""
    meta = LeRobotDatasetMetadata("local/data", root=demos / "data")
    m = 0.5
    policy = make_policy(
        make_config(demos, weighting="uniform", temporal_ensemble_coeff=m, n_action_steps=1), ds_meta=meta
    )
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    batches = [training_batch(demos, meta, pre, frames=(f,)) for f in range(0, 2 * CHUNK * 3, 3)]
    chunks = [policy.predict_action_chunk(b) for b in batches]  # (1, CHUNK, action_dim) each
    policy.reset()
    for t, batch in enumerate(batches):
        executed = policy.select_action(batch)
        planned = [(chunks[s][:, t - s], t - s) for s in range(max(0, t - CHUNK + 1), t + 1)]  # (action, age)
        oldest = max(age for _, age in planned)
        weights = [np.exp(-m * (oldest - age)) for _, age in planned]
        expected = sum(w * a for w, (a, _) in zip(weights, planned, strict=True)) / sum(weights)
        torch.testing.assert_close(executed, expected)
        if t == 0:
            torch.testing.assert_close(executed, chunks[0][:, 0])  # one chunk: its first action
    assert not torch.allclose(chunks[0][:, 1], chunks[1][:, 0])  # the ensemble above averaged distinct plans
    policy.reset()
    torch.testing.assert_close(policy.select_action(batches[5]), chunks[5][:, 0])
    with pytest.raises(ValueError, match="temporal_ensemble_coeff=0.01 needs n_action_steps=1"):
        make_config(demos, temporal_ensemble_coeff=0.01, n_action_steps=4)


def test_running_max_progress_keeps_the_frames_of_a_dip():
    """Progress that dips (the arm hiding the object in the agent-agnostic frames) and climbs back: on the
    raw progress the frames entering the dip weigh exp(-tau 0.2) and those leaving it the clip; on the running
    maximum both weigh 1, and only the frames that pass the best progress so far weigh more."""
    progress = np.r_[np.zeros(4), -0.1, -0.2, -0.2, -0.1, 0.0, 0.1, 0.2, 0.2]
    table = pd.DataFrame(
        {"index": np.arange(12), "episode_index": 0, "frame_index": np.arange(12), "progress": progress}
    )
    raw = advantage_table(table, 2, "episode", "raw")["advantage"].to_numpy()
    best = advantage_table(table, 2, "episode", "running_max")["advantage"].to_numpy()
    assert raw[3] == pytest.approx(-0.2) and raw[6] == pytest.approx(0.2)
    assert best[:7] == pytest.approx(0.0)
    assert best[7:10] == pytest.approx([0.1, 0.2, 0.1])
    assert awr_weights(best, 30.0, 20.0)[:7] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="advantage_progress='max': expected one of"):
        advantage_table(table, 2, "episode", "max")
    with pytest.raises(ValueError, match="advantage_progress='max': expected one of"):
        Ag2ManipAWRConfig(encoder_path="x", advantage_progress="max")
