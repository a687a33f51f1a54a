"""What pre-training draws from decoded clips (``datasets.frames``): the seeded samplers of frame tuples
the objectives need, and their augmentation."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812

from lerobot_ag2manip.datasets.frames import Clip

SAMPLE_FROM = ("all", "scene_change")
SCENE_CHANGE = 0.1  # of the clip's largest change from its first frame


def scene_change_start(frames: np.ndarray) -> int:
    """The first frame whose mean absolute difference from frame 0 exceeds ``SCENE_CHANGE`` of the clip's
    largest such difference: in agent-agnostic video, about where the object starts to move. From pixels
    alone, so it works on human videos without any annotation."""
    first = frames[0].astype(np.float32)
    change = np.array([np.abs(f.astype(np.float32) - first).mean() for f in frames])
    if change.max() <= 0:
        return 0
    return int(np.argmax(change > SCENE_CHANGE * change.max()))


class FrameTupleSampler:
    """Seeded batches of frame tuples from clips; its state (the generator) is saved with checkpoints so a
    resumed run draws the same data as an uninterrupted one.

    ``tcn``/``r3m``: (i < j < k) from one clip, the clip's episode id for negatives. ``vip``: (start, t, t+1,
    end) of a random sub-clip. Clips are drawn without replacement inside a batch when there are enough.

    ``sample_from="scene_change"`` draws the tuples only from a clip's frames from ``scene_change_start`` on:
    in agent-agnostic video the frames before the object first moves differ by inpainting residue alone,
    and contrasting them in time teaches the encoder to read that residue instead of the object.
    """

    def __init__(
        self, clips: list[Clip], objective: str, batch_size: int, seed: int = 0, sample_from: str = "all"
    ):
        if objective not in ("tcn", "r3m", "vip"):
            raise ValueError(f"objective={objective!r}: expected 'tcn', 'r3m' or 'vip'")
        if sample_from not in SAMPLE_FROM:
            raise ValueError(f"sample_from={sample_from!r}: expected one of {SAMPLE_FROM}")
        self.clips, self.objective, self.batch_size = clips, objective, batch_size
        starts = [scene_change_start(c.frames) if sample_from == "scene_change" else 0 for c in clips]
        self.first = [min(start, len(c.frames) - 4) for start, c in zip(starts, clips, strict=True)]
        self.rng = np.random.default_rng(seed)
        # Negatives must come from other episodes, not from another camera of the same one.
        episodes = {(c.source, c.episode) for c in clips}
        self._episode_id = {key: i for i, key in enumerate(sorted(episodes))}

    def sample(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(frames (B, n, S, S, 3) uint8, episode ids (B,)) with n = 3 (tcn, r3m) or 4 (vip)."""
        rng = self.rng
        replace = len(self.clips) < self.batch_size
        chosen = rng.choice(len(self.clips), self.batch_size, replace=replace)
        tuples, ids = [], []
        for c in chosen:
            clip, first = self.clips[c], self.first[c]
            n = len(clip.frames) - first
            if self.objective == "vip":
                start, end = np.sort(rng.choice(n, 2, replace=False))
                t = rng.integers(start, end)  # start <= t < end, so t + 1 <= end
                index = first + np.array([start, t, t + 1, end])
            else:
                index = first + np.sort(rng.choice(n, 3, replace=False))
            tuples.append(clip.frames[index])
            ids.append(self._episode_id[(clip.source, clip.episode)])
        return torch.from_numpy(np.stack(tuples)), torch.tensor(ids)

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]


def augment(images: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Mild augmentation of (N, 3, S, S) float images in [0, 1]: a random crop of 85-100 % of the side,
    resized back, and brightness / contrast jitter of +-20 %."""
    n, _, size, _ = images.shape
    scale = torch.empty(n).uniform_(0.85, 1.0, generator=generator)
    out = torch.empty_like(images)
    for b in range(n):
        side = max(8, int(round(size * scale[b].item())))
        top = int(torch.randint(0, size - side + 1, (1,), generator=generator))
        left = int(torch.randint(0, size - side + 1, (1,), generator=generator))
        crop = images[b : b + 1, :, top : top + side, left : left + side]
        out[b] = F.interpolate(crop, size=(size, size), mode="bilinear", align_corners=False)[0]
    brightness = torch.empty(n, 1, 1, 1).uniform_(0.8, 1.2, generator=generator)
    contrast = torch.empty(n, 1, 1, 1).uniform_(0.8, 1.2, generator=generator)
    mean = out.mean(dim=(1, 2, 3), keepdim=True)
    return ((out - mean) * contrast + mean * brightness).clamp(0, 1)
