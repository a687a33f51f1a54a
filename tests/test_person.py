"""The person masker on real human video (tests/data/human_video, MIT): MediaPipe's models through LiteRT,
then ``ag2manip-convert`` -> ``ag2manip-mask --masker=person`` -> ``ag2manip-pretrain --init_encoder``."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from cli import BIN, run_cli
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_ag2manip.datasets.convert import read_video
from lerobot_ag2manip.datasets.person import MODEL_FILES, MODELS_DIR, PersonMaskSettings, PersonSegmenter
from lerobot_ag2manip.datasets.recorder import load_agent_masks
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.modeling_encoder import load_encoder
from lerobot_ag2manip.encoder.train import PretrainConfig, initial_encoder
from lerobot_ag2manip.images import write_video

CLIPS = Path(__file__).parent / "data" / "human_video"


def read_clip(name: str) -> np.ndarray:
    return np.stack(read_video(CLIPS / name)[0])


@pytest.fixture(scope="module")
def segmenter():
    return PersonSegmenter()


@pytest.fixture(scope="module")
def real_clip(segmenter):
    frames = read_clip("mimicplay_vis_1.mp4")[:48]  # (48, 120, 120, 3): a hand and forearm at an oven
    return frames, segmenter.segment(frames)


def test_the_person_and_their_hand_are_found_in_a_real_clip(real_clip):
    frames, found = real_clip
    assert found.masks.shape == frames.shape[:3] and found.masks.dtype == bool
    assert found.frames_with_person >= 0.95  # the forearm is in every frame
    assert found.frames_with_hands >= 0.3  # the hand is often cut off or behind the oven door
    assert 0.05 < found.masks.mean() < 0.4  # a forearm and a hand, not the kitchen
    assert found.keypoints_inside() >= 0.95
    assert found.keypoints_inside(body_only=True) >= 0.6  # the two models agree on where the person is
    assert np.mean(found.frame_iou()) >= 0.65  # 8 fps of a moving hand: BENCHMARKS has the flow-aligned IoU


def test_smoothing_steadies_the_mask(segmenter, real_clip):
    frames, smoothed = real_clip
    raw = PersonSegmenter(PersonMaskSettings(smoothing=0.0)).segment(frames)
    assert np.mean(smoothed.frame_iou()) > np.mean(raw.frame_iou())


def test_a_clip_with_no_person_gets_an_empty_mask_and_a_note(segmenter):
    frames = np.full((6, 96, 128, 3), 90, np.uint8)
    for t in range(6):
        frames[t, 30:60, 10 + 15 * t : 40 + 15 * t] = (40, 80, 200)  # a blue box sliding on grey
    masks = segmenter(3, "front", frames, None)
    assert masks.shape == (6, 96, 128) and not masks.any()
    assert segmenter.notes[-1] == "episode 3, camera front: no person found in any of its 6 frames"


def test_missing_or_corrupt_model_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"person model .*selfie_segmentation.tflite does not exist"):
        PersonSegmenter(models_dir=tmp_path)
    for name in MODEL_FILES.values():
        (tmp_path / name).write_bytes((MODELS_DIR / name).read_bytes())
    (tmp_path / MODEL_FILES["palm"]).write_bytes(b"not a model" * 10)
    with pytest.raises(ValueError, match=r"palm_detection_lite.tflite is not a readable TFLite model") as err:
        PersonSegmenter(models_dir=tmp_path)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="smoothing=1.0"):
        PersonMaskSettings(smoothing=1.0)


def test_pretraining_from_an_encoder_refuses_other_encoder_settings(tmp_path):
    cfg = PretrainConfig(datasets=str(CLIPS), init_encoder="default", encoder=EncoderConfig(embedding_dim=32))
    with pytest.raises(ValueError, match=r"init_encoder=default: its \['embedding_dim'\] are \[1024\], the "
                       r"--encoder flags ask for \[32\]: drop those flags"):  # fmt: skip
        initial_encoder(cfg)
    cfg = PretrainConfig(datasets=str(CLIPS), init_encoder="default")
    assert initial_encoder(cfg) is not None and cfg.encoder == load_encoder("default").config


@pytest.mark.slow
def test_real_videos_to_a_fine_tuned_encoder(tmp_path):
    """The README's route for one's own human videos, through the console scripts."""
    videos = tmp_path / "videos"
    videos.mkdir()
    write_video(list(read_clip("mimicplay_vis_2.mp4")[:48]), videos / "oven.mp4", fps=8)  # its first 6 s
    converted, agnostic = tmp_path / "converted", tmp_path / "agnostic"
    run_cli(["ag2manip-convert", f"--input={videos}", f"--output_dir={converted}", "--fps=8",
             "--image_height=96", "--image_width=96", "--task=use the toaster oven"], tmp_path)  # fmt: skip
    proc = run_cli(["ag2manip-mask", f"--input_root={converted}", f"--output_dir={agnostic}",
                    "--masker=person", "--person.smoothing=0.7"], tmp_path)  # fmt: skip
    summary = json.loads((agnostic / "summary.json").read_text())
    assert summary["masker"] == "person" and summary["person"]["smoothing"] == 0.7 and summary["notes"] == []
    assert 0.2 < summary["mean_masked_fraction"] < 0.8, proc.stdout[-2000:]
    dataset = LeRobotDataset("local/converted_agent_agnostic", root=agnostic)
    assert dataset.num_episodes == 1 and dataset.num_frames == 48
    masks = load_agent_masks(agnostic, 0)[
        "front"
    ]  # the provided layout: another job can take them as they are
    assert masks.shape == (dataset.num_frames, 96, 96) and masks.any()
    sources = (("local/converted", converted), ("local/converted_agent_agnostic", agnostic))
    before, after = (LeRobotDataset(r, root=root)[40]["observation.images.front"] for r, root in sources)
    assert (before - after).abs().mean() > 0.01  # the arm was painted over

    encoder_dir = tmp_path / "encoder"
    run_cli(["ag2manip-pretrain", f"--datasets={agnostic}", f"--output_dir={encoder_dir}",
             "--init_encoder=default", "--steps=3", "--batch_size=4", "--lr=1e-5", "--checkpoint_every=3"],
            tmp_path)  # fmt: skip
    tuned, shipped = load_encoder(encoder_dir / "encoder"), load_encoder("default")
    assert tuned.config == shipped.config
    a, b = (torch.cat([p.flatten() for p in m.parameters()]) for m in (tuned, shipped))
    assert (
        0 < (a - b).abs().max() and torch.nn.functional.cosine_similarity(a, b, dim=0) > 0.999
    )  # fine-tuned

    refused = subprocess.run(  # through the console script: one line, exit code 2, no traceback
        [str(BIN / "ag2manip-pretrain"), f"--datasets={agnostic}", f"--output_dir={tmp_path / 'other'}",
         "--init_encoder=default", "--encoder.embedding_dim=32"],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert refused.stderr.strip().splitlines()[-1].startswith("ag2manip-pretrain: init_encoder=default: its")
