"""A person masked in real video with no other input: MediaPipe's body and hand models, run offline by LiteRT.

The body comes from the selfie segmentation model (a person's probability per pixel), smoothed over time so
that the mask does not flicker. The hands come from palm detection and the 21 hand keypoints, tracked from
frame to frame as MediaPipe's hand tracker does (a hand's keypoints place the next frame's crop; the palm
detector runs while fewer hands are tracked than ``max_hands``); each hand is the hull of its keypoints,
grown by a fraction of its size. The mask is the union. The models are MediaPipe 0.10.21's, shipped in
``person_models/`` with their licence (README there), so nothing is downloaded.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

log = logging.getLogger(__name__)

MODELS_DIR = Path(__file__).parent / "person_models"
MODEL_FILES = {
    "body": "selfie_segmentation.tflite",
    "palm": "palm_detection_lite.tflite",
    "hand": "hand_landmark_lite.tflite",
}
_PALM_SIZE, _HAND_SIZE = 192, 224
_WRIST, _MIDDLE_MCP, _PALM_MIDDLE = 0, 9, 2  # a hand's keypoints; the palm detector's third keypoint


@dataclass
class PersonMaskSettings:
    """How a person's mask is made.

    Attributes:
        body_threshold: a pixel is the person's where the smoothed body probability exceeds this.
        smoothing: weight of the previous frames in the body probability (an exponential average; 0: none).
        body: mask the body model's part (the selfie model reads some skin-coloured objects and bright
            clutter as a person, and misses some sleeves: BENCHMARKS.md, "A person's mask in real video").
        hands: add the hands from their keypoints (the body model misses small or cut-off hands).
        max_hands: hands tracked at most.
        palm_score: the palm detector's least score for a new hand.
        hand_presence: the keypoint model's least hand score to keep (or go on tracking) a hand.
        hand_margin: how far a hand's keypoint hull grows, as a fraction of the hand's size.
        redetect_every: while at least one hand is tracked (and fewer than ``max_hands``), run the palm
            detector on every N-th frame only (it costs twice the rest together); with none, on every frame.
        min_body_part: drop parts of the body mask smaller than this fraction of its largest part unless they
            touch a hand (skin-coloured objects read as a person; 0: keep all).
    """

    body_threshold: float = 0.5
    smoothing: float = 0.5
    body: bool = True
    hands: bool = True
    max_hands: int = 2
    palm_score: float = 0.5
    hand_presence: float = 0.5
    hand_margin: float = 0.15
    redetect_every: int = 4
    min_body_part: float = 0.3

    def __post_init__(self):
        for name in ("body_threshold", "palm_score", "hand_presence"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: expected a probability in (0, 1)")
        if not 0 <= self.smoothing < 1:
            raise ValueError(f"smoothing={self.smoothing}: expected a weight in [0, 1)")
        if not (self.body or (self.hands and self.max_hands)):
            raise ValueError("body=false with no hands (hands=false or max_hands=0): nothing would be masked")
        if self.max_hands < 0:
            raise ValueError(f"max_hands={self.max_hands}: expected >= 0")
        if self.hand_margin < 0:
            raise ValueError(f"hand_margin={self.hand_margin}: expected >= 0")
        if self.redetect_every < 1:
            raise ValueError(f"redetect_every={self.redetect_every}: expected >= 1")
        if not 0 <= self.min_body_part <= 1:
            raise ValueError(f"min_body_part={self.min_body_part}: expected a fraction in [0, 1]")


@dataclass
class PersonMasks:
    """One clip's masks and what they were made from."""

    masks: np.ndarray  # (T, H, W) bool: body | hands
    body: np.ndarray  # (T, H, W) float32: the smoothed body probability
    keypoints: list[np.ndarray] = field(default_factory=list)  # per frame (hands, 21, 2) pixel (x, y)

    @property
    def frames_with_person(self) -> float:
        """The fraction of frames with any masked pixel."""
        return float(self.masks.reshape(len(self.masks), -1).any(axis=1).mean()) if len(self.masks) else 0.0

    @property
    def frames_with_hands(self) -> float:
        return float(np.mean([len(k) > 0 for k in self.keypoints])) if self.keypoints else 0.0

    def keypoints_inside(self, body_only: bool = False) -> float:
        """The fraction of the hand keypoints within the frame that fall inside the mask (``body_only``:
        inside the body model's part alone, where the two models agree); 1 when there are none."""
        inside, total = 0, 0
        height, width = self.masks.shape[1:3]
        regions = self.body > 0.5 if body_only else self.masks
        for mask, hands in zip(regions, self.keypoints, strict=True):
            points = np.floor(hands.reshape(-1, 2)).astype(int)
            within = (points >= 0).all(axis=1) & (points[:, 0] < width) & (points[:, 1] < height)
            inside += int(mask[points[within, 1], points[within, 0]].sum())
            total += int(within.sum())
        return inside / total if total else 1.0

    def frame_iou(self) -> np.ndarray:
        """(T - 1,) intersection over union of each frame's mask with the next one's (1 where both are
        empty)."""
        flat = self.masks.reshape(len(self.masks), -1)
        a, b = flat[:-1], flat[1:]
        union = (a | b).sum(axis=1)
        return np.where(union > 0, (a & b).sum(axis=1) / np.maximum(union, 1), 1.0)


@dataclass
class _Box:
    """A rotated square in pixels: its centre, side and rotation (radians, image y down)."""

    cx: float
    cy: float
    size: float
    rotation: float

    def crop_to_image(self, crop: int) -> np.ndarray:
        """(2, 3) affine from the crop's pixels to the image's."""
        c, s, k = math.cos(self.rotation), math.sin(self.rotation), self.size / crop
        return np.array(
            [
                [k * c, -k * s, self.cx - k * (c - s) * crop / 2],
                [k * s, k * c, self.cy - k * (s + c) * crop / 2],
            ]
        )


def _rotation(x0: float, y0: float, x1: float, y1: float) -> float:
    """MediaPipe's rule: the rotation that turns the wrist-to-finger vector upright."""
    angle = math.pi / 2 - math.atan2(-(y1 - y0), x1 - x0)
    return angle - 2 * math.pi * math.floor((angle + math.pi) / (2 * math.pi))


def _shifted_square(cx, cy, width, height, rotation, scale, shift_y) -> _Box:
    cx, cy = cx - height * shift_y * math.sin(rotation), cy + height * shift_y * math.cos(rotation)
    return _Box(cx, cy, max(width, height) * scale, rotation)


def _palm_anchors() -> np.ndarray:
    """(2016, 2) anchor centres of the 192 px palm detector: 2 per cell at stride 8, 6 at stride 16."""
    centres = []
    for stride, per_cell in ((8, 2), (16, 6)):
        cells = _PALM_SIZE // stride
        ys, xs = np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij")
        grid = np.stack([(xs + 0.5) / cells, (ys + 0.5) / cells], axis=-1).reshape(-1, 1, 2)
        centres.append(np.repeat(grid, per_cell, axis=1).reshape(-1, 2))
    return np.concatenate(centres)


def _load_interpreter(path: Path, threads: int):
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError:
        raise ImportError(
            "the person segmenter needs LiteRT: pip install ai-edge-litert (tools/setup.sh installs it)"
        ) from None
    if not path.is_file():
        raise FileNotFoundError(f"person model {path} does not exist: expected MediaPipe's {path.name}")
    try:
        interpreter = Interpreter(model_path=str(path), num_threads=threads)
        interpreter.allocate_tensors()
    except (ValueError, RuntimeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"person model {path} is not a readable TFLite model ({first})") from None
    return interpreter


class _Model:
    """One TFLite model: float (1, H, W, 3) in, its outputs (batch removed) out."""

    def __init__(self, path: Path, threads: int):
        self.interpreter = _load_interpreter(path, threads)
        details = self.interpreter.get_input_details()[0]
        self.input_index, self.input_size = details["index"], tuple(int(d) for d in details["shape"][1:3])
        self.outputs = [d["index"] for d in self.interpreter.get_output_details()]

    def __call__(self, image: np.ndarray) -> list[np.ndarray]:
        self.interpreter.set_tensor(self.input_index, image[None].astype(np.float32, copy=False))
        self.interpreter.invoke()
        return [self.interpreter.get_tensor(i)[0] for i in self.outputs]


class PersonSegmenter:
    """Masks a person's body and hands in RGB frames; also a masker of ``make_agent_agnostic``."""

    def __init__(
        self,
        settings: PersonMaskSettings | None = None,
        models_dir: str | Path | None = None,
        threads: int | None = None,
    ):
        self.settings = settings or PersonMaskSettings()
        folder = Path(models_dir) if models_dir is not None else MODELS_DIR
        threads = threads or os.cpu_count() or 1
        self.body_model = _Model(folder / MODEL_FILES["body"], threads)
        self.palm_model = _Model(folder / MODEL_FILES["palm"], threads)
        self.hand_model = _Model(folder / MODEL_FILES["hand"], threads)
        self._anchors = _palm_anchors()
        self.notes: list[str] = []  # what a caller should know: clips in which no person was found

    def segment(self, frames: np.ndarray) -> PersonMasks:
        """(T, H, W, 3) uint8 RGB -> the clip's masks; the hand tracker starts afresh at the clip's start."""
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise ValueError(f"frames of shape {frames.shape}, {frames.dtype}: expected (T, H, W, 3) uint8")
        s = self.settings
        height, width = frames.shape[1:3]
        masks = np.zeros(frames.shape[:3], dtype=bool)
        body = np.zeros(frames.shape[:3], dtype=np.float32)
        keypoints, tracked, previous = [], [], None
        for t, frame in enumerate(frames):
            image = frame.astype(np.float32) / 255.0
            if s.body:
                probability = self.body(image)
                if previous is not None:
                    probability = s.smoothing * previous + (1 - s.smoothing) * probability
                body[t] = previous = probability
            detect = not tracked or t % s.redetect_every == 0
            hands = self.track_hands(image, tracked, detect) if s.hands and s.max_hands else []
            tracked = hands
            keypoints.append(np.array([h[:, :2] for h in hands], dtype=np.float32).reshape(-1, 21, 2))
            for hand in hands:
                masks[t] |= self.hand_region(hand[:, :2], height, width)
            if s.body:  # the body's parts that touch a hand are kept whatever their size
                masks[t] |= _major_parts(previous > s.body_threshold, masks[t], s.min_body_part)
        return PersonMasks(masks=masks, body=body, keypoints=keypoints)

    def __call__(
        self, episode: int, camera: str, frames: np.ndarray, states: np.ndarray | None
    ) -> np.ndarray:
        found = self.segment(frames)
        if not found.masks.any():
            note = f"episode {episode}, camera {camera}: no person found in any of its {len(frames)} frames"
            log.warning("%s: its mask is empty and its frames are kept as they are", note)
            self.notes.append(note)
        return found.masks

    def body(self, image: np.ndarray) -> np.ndarray:
        """(H, W, 3) float in [0, 1] -> (H, W) float32 person probability."""
        h, w = image.shape[:2]
        size = self.body_model.input_size
        (probability,) = self.body_model(_resize(image, size[1], size[0]))
        return cv2.resize(probability[..., 0], (w, h), interpolation=cv2.INTER_LINEAR)

    def detect_palms(self, image: np.ndarray) -> list[_Box]:
        """The hand crops of the palms found in a (H, W, 3) float image (letterboxed into the detector)."""
        h, w = image.shape[:2]
        side = max(h, w)
        square = np.zeros((side, side, 3), dtype=np.float32)
        top, left = (side - h) // 2, (side - w) // 2
        square[top : top + h, left : left + w] = image
        raw, scores = self.palm_model(_resize(square, _PALM_SIZE, _PALM_SIZE))
        score = 1 / (1 + np.exp(-np.clip(scores[:, 0], -100, 100)))
        keep = np.flatnonzero(score >= self.settings.palm_score)
        boxes = []
        for i in keep[np.argsort(-score[keep])]:
            # The box centre and the 7 keypoints, from the detector's square back to the frame's pixels.
            points = np.vstack([raw[i, 0:2], raw[i, 4:18].reshape(7, 2)]) / _PALM_SIZE + self._anchors[i]
            (cx, cy), wrist, middle = points[[0, 1 + _WRIST, 1 + _PALM_MIDDLE]] * side - (left, top)
            bw, bh = raw[i, 2:4] / _PALM_SIZE * side
            box = _shifted_square(cx, cy, bw, bh, _rotation(*wrist, *middle), 2.6, -0.5)
            if all(_overlap(box, other) < 0.3 for other in boxes):
                boxes.append(box)
        return boxes

    def hand_keypoints(self, image: np.ndarray, box: _Box) -> tuple[np.ndarray, float]:
        """(21, 3) keypoints (image pixels x, y; depth) of the hand in ``box``, and the hand's score."""
        to_image = np.vstack([box.crop_to_image(_HAND_SIZE), [0, 0, 1]])
        crop = cv2.warpAffine(
            image, np.linalg.inv(to_image)[:2], (_HAND_SIZE, _HAND_SIZE), flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
        )  # fmt: skip
        landmarks, presence = self.hand_model(crop)[:2]
        points = landmarks.reshape(21, 3).astype(np.float64)
        points[:, :2] = points[:, :2] @ to_image[:2, :2].T + to_image[:2, 2]
        return points, float(presence.reshape(-1)[0])

    def track_hands(
        self, image: np.ndarray, tracked: list[np.ndarray], detect: bool = True
    ) -> list[np.ndarray]:
        """This frame's hands' keypoints, from last frame's hands and (with ``detect``, while fewer than
        ``max_hands``) the palm detector."""
        s = self.settings
        boxes = [_box_from_keypoints(k[:, :2]) for k in tracked]
        if detect and len(boxes) < s.max_hands:
            boxes += [b for b in self.detect_palms(image) if all(_overlap(b, o) < 0.3 for o in boxes)]
        hands: list[tuple[float, np.ndarray]] = []
        for box in boxes:
            points, presence = self.hand_keypoints(image, box)
            if presence < s.hand_presence:
                continue
            mine = _box_from_keypoints(points[:, :2])
            if all(_overlap(mine, _box_from_keypoints(other[:, :2])) < 0.5 for _, other in hands):
                hands.append((presence, points))
        hands.sort(key=lambda h: -h[0])
        return [points for _, points in hands[: s.max_hands]]

    def hand_region(self, points: np.ndarray, height: int, width: int) -> np.ndarray:
        """(H, W) bool: the hull of a hand's (21, 2) keypoints, grown by ``hand_margin`` of its size."""
        region = np.zeros((height, width), dtype=np.uint8)
        hull = cv2.convexHull(np.round(points).astype(np.int32))
        cv2.fillConvexPoly(region, hull, 1)
        extent = float(np.ptp(points, axis=0).max())
        margin = round(self.settings.hand_margin * extent)
        if margin > 0:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
            region = cv2.dilate(region, kernel)
        return region > 0


def _major_parts(body: np.ndarray, hands: np.ndarray, least: float) -> np.ndarray:
    """The parts of a (H, W) bool mask of at least ``least`` times its largest part's area, or touching
    ``hands``."""
    if least <= 0 or not body.any():
        return body
    count, labels, stats, _ = cv2.connectedComponentsWithStats(body.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = areas >= least * areas.max()
    keep[np.unique(labels[hands & body]) - 1] = True
    return np.isin(labels, np.flatnonzero(keep) + 1)


def _resize(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """Area averaging to shrink, bilinear to enlarge (area enlarges by repeating pixels, which the models
    read as edges)."""
    shrink = width * height < image.shape[0] * image.shape[1]
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def _box_from_keypoints(points: np.ndarray) -> _Box:
    """The next frame's crop from a hand's (21, 2) keypoints (MediaPipe: scale 2, shift -0.1)."""
    rotation = _rotation(*points[_WRIST], *points[_MIDDLE_MCP])
    c, s = math.cos(rotation), math.sin(rotation)
    centre = points.mean(axis=0)
    upright = (points - centre) @ np.array([[c, -s], [s, c]])  # into the hand's own axes
    low, high = upright.min(axis=0), upright.max(axis=0)
    mid = (low + high) / 2 @ np.array([[c, s], [-s, c]]) + centre
    width, height = high - low
    return _shifted_square(mid[0], mid[1], width, height, rotation, 2.0, -0.1)


def _overlap(a: _Box, b: _Box) -> float:
    """Intersection over union of the two squares taken upright (enough to tell one hand from two)."""
    ax0, ay0, ax1, ay1 = a.cx - a.size / 2, a.cy - a.size / 2, a.cx + a.size / 2, a.cy + a.size / 2
    bx0, by0, bx1, by1 = b.cx - b.size / 2, b.cy - b.size / 2, b.cx + b.size / 2, b.cy + b.size / 2
    inter = max(0.0, min(ax1, bx1) - max(ax0, bx0)) * max(0.0, min(ay1, by1) - max(ay0, by0))
    union = a.size**2 + b.size**2 - inter
    return inter / union if union > 0 else 0.0
