"""Conversion of real video files, frame folders and an EPIC-KITCHENS-layout fixture to LeRobotDatasets."""

import csv

import cv2
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_ag2manip.datasets.convert import ClipReadError, epic_clips, video_folder_clips, write_dataset
from lerobot_ag2manip.datasets.recorder import load_agent_masks
from lerobot_ag2manip.scripts.convert import ConvertConfig, run


def _frames(n: int, h: int, w: int) -> list[np.ndarray]:
    """A bright square moving left to right: frames are distinguishable and order is checkable."""
    out = []
    for i in range(n):
        img = np.full((h, w, 3), 40, np.uint8)
        x = int((w - h // 4) * i / max(n - 1, 1))
        img[h // 3 : h // 3 + h // 4, x : x + h // 4] = (250, 200, 30)
        out.append(img)
    return out


def _write_video(path, frames, fps, fourcc="mp4v"):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()


@pytest.fixture
def video_folder(tmp_path):
    folder = tmp_path / "videos"
    folder.mkdir()
    _write_video(folder / "a_wide.mp4", _frames(30, 90, 160), fps=30)  # odd size, 1 s
    _write_video(folder / "b_small.avi", _frames(25, 50, 70), fps=25, fourcc="MJPG")  # other codec and rate
    frames_dir = folder / "c_frames"
    frames_dir.mkdir()
    for i, f in enumerate(_frames(12, 64, 64)):
        cv2.imwrite(str(frames_dir / f"{i:04d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    masks = np.zeros((30, 90, 160), bool)
    masks[:, :20, 20:40] = True  # the top-left corner of the centre crop (160 px wide -> 120 for 4:3)
    np.savez_compressed(folder / "a_wide.masks.npz", masks=masks)
    return folder


def test_video_folder_round_trips_through_lerobot_dataset(video_folder, tmp_path):
    summary = run(
        ConvertConfig(
            source="videos",
            input=video_folder,
            task="move the block",
            source_fps=12,
            fps=10,
            image_height=48,
            image_width=64,
            output_dir=tmp_path / "out",
        )
    )
    ds = LeRobotDataset("local/converted", root=tmp_path / "out")
    assert ds.num_episodes == 3 and ds.fps == 10
    assert [r["frames"] for r in summary["episode_records"]] == [10, 10, 10]  # ~1 s each, resampled to 10 fps
    item = ds[0]
    assert item["observation.images.front"].shape == (3, 48, 64) and item["task"] == "move the block"
    # The moving square keeps its order: its centroid goes right over the first episode.
    xs = []
    for i in range(10):
        img = ds[i]["observation.images.front"].numpy()
        xs.append(np.argwhere(img[0] > 0.8)[:, 1].mean())
    assert xs[-1] > xs[0] + 20
    masks = load_agent_masks(tmp_path / "out", 0)["front"]
    assert masks.shape == (10, 48, 64) and masks[:, 0, 0].all() and not masks[:, -1, -1].any()


def test_corrupt_video_fails_or_is_skipped(video_folder, tmp_path):
    good = (video_folder / "a_wide.mp4").read_bytes()
    (video_folder / "d_truncated.mp4").write_bytes(good[: len(good) // 3])
    with pytest.raises(ClipReadError, match=r"d_truncated.mp4: (frame \d+|cannot be opened)"):
        write_dataset(video_folder_clips(video_folder, "t"), tmp_path / "fail", "local/x", progress=False)
    assert not (tmp_path / "fail").exists() and not list(tmp_path.glob(".fail*"))
    summary = write_dataset(
        video_folder_clips(video_folder, "t"), tmp_path / "skip", "local/x", on_error="skip", progress=False
    )
    assert (
        summary["episodes"] == 3 and len(summary["skipped"]) == 1 and "d_truncated" in summary["skipped"][0]
    )
    # A corrupt masks file beside a good video: that clip fails, or is skipped like an unreadable video.
    (video_folder / "d_truncated.mp4").unlink()
    (video_folder / "a_wide.masks.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ClipReadError, match=r"a_wide.masks.npz: not a readable masks file"):
        write_dataset(video_folder_clips(video_folder, "t"), tmp_path / "fail2", "local/x", progress=False)
    summary = write_dataset(
        video_folder_clips(video_folder, "t"), tmp_path / "skip2", "local/x", on_error="skip", progress=False
    )
    assert summary["episodes"] == 2 and "a_wide.masks.npz" in summary["skipped"][0]


def test_epic_kitchens_layout_fixture(tmp_path):
    root = tmp_path / "EPIC-KITCHENS"
    frames_dir = root / "P01" / "rgb_frames" / "P01_01"
    frames_dir.mkdir(parents=True)
    for i, f in enumerate(_frames(60, 72, 128), start=1):  # EPIC numbers frames from 1
        cv2.imwrite(str(frames_dir / f"frame_{i:010d}.jpg"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    annotations = tmp_path / "EPIC_100_train.csv"
    with open(annotations, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["narration_id", "participant_id", "video_id", "start_frame", "stop_frame", "narration"]
        )
        writer.writerow(["P01_01_0", "P01", "P01_01", 1, 30, "open drawer"])
        writer.writerow(["P01_01_1", "P01", "P01_01", 31, 60, "close drawer"])
        writer.writerow(["P01_01_2", "P01", "P01_01", 50, 90, "frames missing"])
    with pytest.raises(ClipReadError, match=r"frame_0000000061.jpg: frame 11 of segment P01_01_50_90"):
        write_dataset(epic_clips(root, annotations, fps=30), tmp_path / "a", "local/epic", progress=False)
    summary = write_dataset(
        epic_clips(root, annotations, fps=30),
        tmp_path / "b",
        "local/epic",
        fps=10,
        on_error="skip",
        progress=False,
    )
    ds = LeRobotDataset("local/epic", root=tmp_path / "b")
    assert ds.num_episodes == 2 and len(summary["skipped"]) == 1
    tasks = {ds[i]["task"] for i in range(ds.num_frames)}
    assert tasks == {"open drawer", "close drawer"}


def test_bad_inputs(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        video_folder_clips(tmp_path / "nope", "t")  # on the call, before any progress bar
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="has no videos"):
        video_folder_clips(tmp_path / "empty", "t")
    with pytest.raises(ValueError, match="on_error='ignore'"):
        write_dataset([], tmp_path / "o", "local/x", on_error="ignore")
    for flags in ({"fps": 0}, {"source_fps": -5.0}):
        with pytest.raises(ValueError, match=f"{next(iter(flags))}=.*expected positive"):
            run(ConvertConfig(input=tmp_path, output_dir=tmp_path / "o", **flags))
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".o*"))
    with pytest.raises(ValueError, match="source=epic needs --annotations"):
        run(ConvertConfig(source="epic", input=tmp_path, output_dir=tmp_path / "p"))
