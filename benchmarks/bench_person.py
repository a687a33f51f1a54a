"""The person masker (``ag2manip-mask --masker=person``) on the two real human clips of tests/data/human_video
(MIT, notice there): what it finds, how steady its mask is, its speed against the bare model calls, and what
masking does to the progress consistency of the shipped encoder and of the untrained floor.

There is no ground-truth mask for these clips, so the mask is judged by what can be measured: the hand
keypoints inside it (and inside the body model's part alone), the frames with a detection, and its
frame-to-frame IoU, raw and after warping the previous mask by the optical flow (a moving hand at 8 fps
changes the true mask between frames; the flow-aligned IoU leaves the flicker).

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_person.py --output benchmarks/results_person.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from lerobot_ag2manip.datasets.convert import read_video
from lerobot_ag2manip.datasets.frames import Clip, decode_episode
from lerobot_ag2manip.datasets.inpaint import dilate_masks
from lerobot_ag2manip.datasets.person import PersonMasks, PersonMaskSettings, PersonSegmenter
from lerobot_ag2manip.datasets.recorder import load_agent_masks
from lerobot_ag2manip.encoder.modeling_encoder import load_encoder
from lerobot_ag2manip.images import resize_frames
from lerobot_ag2manip.progress.consistency import evaluate_progress

CLIPS = Path(__file__).parent.parent / "tests" / "data" / "human_video"
NAMES = ("mimicplay_vis_1.mp4", "mimicplay_vis_2.mp4")
VARIANTS = {
    "default": {},
    "smoothing 0": {"smoothing": 0.0},
    "smoothing 0.7": {"smoothing": 0.7},
    "palm detector every frame": {"redetect_every": 1},
    "body only": {"hands": False},
    "hands only": {"body": False},
    "all body parts": {"min_body_part": 0.0},
}


def flow_aligned_iou(frames: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """(T - 1,) IoU of each mask, carried to the next frame by the optical flow (DIS), with the next mask."""
    flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    gray = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
    h, w = gray[0].shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    out = []
    for t in range(len(frames) - 1):
        back = flow.calc(gray[t + 1], gray[t], None)  # where each pixel of frame t+1 was in frame t
        carried = cv2.remap(
            masks[t].astype(np.float32), xs + back[..., 0], ys + back[..., 1], cv2.INTER_LINEAR
        )
        a, b = carried > 0.5, masks[t + 1]
        union = (a | b).sum()
        out.append((a & b).sum() / union if union else 1.0)
    return np.array(out)


def quality(frames: np.ndarray, found: PersonMasks) -> dict:
    iou, aligned = found.frame_iou(), flow_aligned_iou(frames, found.masks)
    return {
        "frames": len(frames),
        "frames_with_person": found.frames_with_person,
        "frames_with_hands": found.frames_with_hands,
        "keypoints_inside_mask": found.keypoints_inside(),
        "keypoints_inside_body_part": found.keypoints_inside(body_only=True),
        "iou_mean": float(iou.mean()),
        "iou_median": float(np.median(iou)),
        "iou_p10": float(np.percentile(iou, 10)),
        "flow_iou_mean": float(aligned.mean()),
        "flow_iou_median": float(np.median(aligned)),
        "flow_iou_p10": float(np.percentile(aligned, 10)),
        "masked_fraction": float(found.masks.mean()),
    }


def frames_per_second(run, frames: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return frames / statistics.median(times)


def bare_calls(segmenter: PersonSegmenter, frames: np.ndarray, repeats: int) -> float:
    """Frames/s of the three models' own invocations per frame (one body, one palm, one hand crop: a hand
    detector that runs every frame), on inputs prepared beforehand: no resizing, decoding or masks."""
    models = (segmenter.body_model, segmenter.palm_model, segmenter.hand_model)
    inputs = [np.random.default_rng(0).random((*m.input_size, 3), dtype=np.float32) for m in models]

    def run():
        for _ in range(len(frames)):
            for model, x in zip(models, inputs, strict=True):
                model(x)

    return frames_per_second(run, len(frames), repeats)


MASK_RUNS = {
    "default": [],
    "hands only": ["--person.body=false"],
}  # ag2manip-mask flags of the downstream rows


def downstream(work: Path, fps: int, size: int) -> dict:
    """ag2manip-convert, then ag2manip-mask --masker=person (per ``MASK_RUNS``) on both clips; rho of the
    shipped encoder and of the untrained floor on the raw frames, the masked ones (grey where masked) and the
    masked + inpainted ones, toward each clip's last frame."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    videos, converted = work / "videos", work / "converted"
    videos.mkdir()
    for name in NAMES:
        (videos / name).write_bytes((CLIPS / name).read_bytes())
    bin_dir = Path(sys.executable).parent
    subprocess.run([str(bin_dir / "ag2manip-convert"), f"--input={videos}", f"--output_dir={converted}",
                    f"--fps={fps}", f"--image_height={size}", f"--image_width={size}"], check=True,
                   capture_output=True)  # fmt: skip
    key = "observation.images.front"
    raw_set = LeRobotDataset("local/converted", root=converted)
    raw = [decode_episode(raw_set, ep, key) for ep in range(raw_set.num_episodes)]
    frames = {"raw": raw}
    out = {"mask_runs": {}}
    for run, flags in MASK_RUNS.items():
        agnostic = work / f"agnostic_{run.replace(' ', '_')}"
        start = time.perf_counter()
        command = ["ag2manip-mask", f"--input_root={converted}", f"--output_dir={agnostic}"]
        command += ["--masker=person"]
        subprocess.run([str(bin_dir / command[0]), *command[1:], *flags], check=True, capture_output=True)
        summary = json.loads((agnostic / "summary.json").read_text())
        out["mask_runs"][run] = {"flags": flags, "wall_s": time.perf_counter() - start, "summary": summary}
        clean_set = LeRobotDataset("local/converted_agent_agnostic", root=agnostic)
        frames[f"masked ({run})"], frames[f"masked + inpainted ({run})"] = [], []
        for ep, episode in enumerate(raw):
            grown = dilate_masks(load_agent_masks(agnostic, ep)["front"], summary["dilation_px"])
            masked = episode.copy()
            masked[grown] = 127
            frames[f"masked ({run})"].append(masked)
            frames[f"masked + inpainted ({run})"].append(decode_episode(clean_set, ep, key))
    encoders = {"ours (shipped)": load_encoder("default"), "untrained floor": load_encoder("random")}
    rho: dict = {}
    for variant, episodes in frames.items():
        clips = [Clip(str(converted), ep, key, "oven", resize_frames(f, 64)) for ep, f in enumerate(episodes)]
        for row in evaluate_progress(encoders, clips):
            rho.setdefault(row["encoder"], {}).setdefault(variant, []).append(row["rho"])
    out["rho"] = rho
    return out


def picture(
    clips: dict[str, np.ndarray], results: dict[str, PersonMasks], path: Path, per_clip: int = 6
) -> None:
    """Per clip, a row of frames and a row of the same frames with the mask (red) and keypoints (green)."""
    rows = []
    for name, frames in clips.items():
        found = results[name]
        picks = np.linspace(0, len(frames) - 1, per_clip).round().astype(int)
        plain, drawn = [], []
        for t in picks:
            image = frames[t].copy()
            overlay = image.copy()
            overlay[found.masks[t]] = (
                0.45 * overlay[found.masks[t]] + 0.55 * np.array([230, 30, 30])
            ).astype(np.uint8)
            for x, y in found.keypoints[t].reshape(-1, 2):
                cv2.circle(overlay, (int(round(x)), int(round(y))), 1, (40, 255, 40), -1)
            plain.append(image)
            drawn.append(overlay)
        rows += [np.concatenate(plain, axis=1), np.concatenate(drawn, axis=1)]
    page = np.concatenate(rows, axis=0)
    Image.fromarray(page).resize((page.shape[1] * 2, page.shape[0] * 2), Image.NEAREST).save(path)


def format_tables(results: dict) -> str:
    """The markdown tables of BENCHMARKS.md's section, from the results."""
    header = "| clip | variant | frames with person / hands | keypoints inside mask / body part | "
    header += "IoU mean / median / p10 | flow-aligned IoU mean / median / p10 | masked |"
    lines = [header, "|---" * 7 + "|"]
    for row in results["quality"].values():
        keypoints = "–"  # no hands tracked, or no body part to hold them
        if row["frames_with_hands"] and row["variant"] != "hands only":
            keypoints = f"{row['keypoints_inside_mask']:.3f} / {row['keypoints_inside_body_part']:.3f}"
        elif row["frames_with_hands"]:
            keypoints = f"{row['keypoints_inside_mask']:.3f} / –"
        lines.append(
            f"| {row['clip'].split('.')[0]} | {row['variant']} | {row['frames_with_person']:.2f} / "
            f"{row['frames_with_hands']:.2f} | {keypoints} | {row['iou_mean']:.3f} / "
            f"{row['iou_median']:.3f} / {row['iou_p10']:.3f} | {row['flow_iou_mean']:.3f} / "
            f"{row['flow_iou_median']:.3f} / {row['flow_iou_p10']:.3f} | {row['masked_fraction']:.3f} |"
        )
    lines += ["", "| what | frames/s |", "|---|---|"]
    lines += [f"| {name} | {fps:.1f} |" for name, fps in results["speed_fps"].items()]
    rho = results["downstream"]["rho"]
    variants = list(next(iter(rho.values())))
    lines += ["", "| encoder | " + " | ".join(variants) + " |", "|---" * (len(variants) + 1) + "|"]
    for encoder, cells in rho.items():
        lines.append(
            f"| {encoder} | " + " | ".join(" / ".join(f"{v:.2f}" for v in cells[k]) for k in variants) + " |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--size", type=int, default=128, help="frames are resized to this for the speed rows")
    parser.add_argument("--threads", type=int, default=None, help="LiteRT threads (default: every core)")
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_person.json"))
    parser.add_argument(
        "--figure", type=Path, default=Path(__file__).parent.parent / "docs" / "person_masks.png"
    )
    args = parser.parse_args()
    clips = {name: np.stack(read_video(CLIPS / name)[0]) for name in NAMES}
    results = {
        "settings": vars(args) | {"output": str(args.output), "figure": str(args.figure)},
        "quality": {},
    }
    defaults = {}
    for variant, overrides in VARIANTS.items():
        segmenter = PersonSegmenter(PersonMaskSettings(**overrides), threads=args.threads)
        for name, frames in clips.items():
            found = segmenter.segment(frames)
            results["quality"][f"{name}/{variant}"] = {
                "clip": name,
                "variant": variant,
                **quality(frames, found),
            }
            if variant == "default":
                defaults[name] = found
    picture(clips, defaults, args.figure)

    speed = {}
    resized = {n: np.stack([cv2.resize(f, (args.size, args.size)) for f in c]) for n, c in clips.items()}
    for variant in ("default", "palm detector every frame", "body only"):
        segmenter = PersonSegmenter(PersonMaskSettings(**VARIANTS[variant]), threads=args.threads)
        for name, frames in resized.items():
            run = lambda f=frames, s=segmenter: s.segment(f)  # noqa: E731
            speed[f"{name}/{variant}"] = frames_per_second(run, len(frames), args.repeats)
    segmenter = PersonSegmenter(threads=args.threads)
    speed["bare model calls (body + palm + one hand per frame)"] = bare_calls(
        segmenter, resized[NAMES[0]], args.repeats
    )
    results["speed_fps"] = speed
    with tempfile.TemporaryDirectory() as tmp:
        results["downstream"] = downstream(Path(tmp), fps=8, size=args.size)
    args.output.write_text(json.dumps(results, indent=2))
    print(format_tables(results))


if __name__ == "__main__":
    main()
