"""Remove the agent from a clip: dilate its masks, then fill the hole from other frames of the same clip
(temporal propagation) and, where a pixel is never visible, from its surroundings (``cv2.inpaint``).

Arrays: frames (T, H, W, 3) uint8 RGB, masks (T, H, W) bool with True on agent pixels.

``load_inpainter`` picks the method: the classical ``temporal`` (default), ``flow`` or ``spatial``, or a
learned video inpainter (E2FGVI, ProPainter, ...) plugged in as ``module:factory`` with a local checkpoint
(see ``docs/learned_inpainters.md``).
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

# (frames (T, H, W, 3) uint8, masks (T, H, W) bool) -> filled frames (T, H, W, 3) uint8
Inpainter = Callable[[np.ndarray, np.ndarray], np.ndarray]
CLASSICAL_INPAINTERS = ("temporal", "flow", "spatial")


def check_clip(frames: np.ndarray, masks: np.ndarray) -> None:
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames have shape {frames.shape} {frames.dtype}: expected (T, H, W, 3) uint8")
    if masks.shape != frames.shape[:3]:
        raise ValueError(
            f"masks have shape {masks.shape} but frames {frames.shape[:3]}: expected the same T, H, W"
        )
    full = np.flatnonzero(masks.reshape(len(masks), -1).all(axis=1))
    if full.size:
        raise ValueError(f"mask of frame {full[0]} covers the whole frame: nothing is left to inpaint from")


def dilate_masks(masks: np.ndarray, margin_px: int) -> np.ndarray:
    """Grow every mask by ``margin_px`` pixels (the agent's edges, blur and shadow must go too)."""
    if margin_px < 0:
        raise ValueError(f"margin_px={margin_px}: expected >= 0")
    if margin_px == 0:
        return masks.astype(bool, copy=True)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin_px + 1, 2 * margin_px + 1))
    return np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in masks])


def inpaint_spatial(frames: np.ndarray, masks: np.ndarray, radius: int = 3) -> np.ndarray:
    """Frame-by-frame ``cv2.inpaint`` (Telea): the baseline, and the fallback of the temporal method."""
    check_clip(frames, masks)
    out = frames.copy()
    for t in np.flatnonzero(masks.reshape(len(masks), -1).any(axis=1)):
        out[t] = cv2.inpaint(frames[t], masks[t].astype(np.uint8), radius, cv2.INPAINT_TELEA)
    return out


def inpaint_temporal(frames: np.ndarray, masks: np.ndarray, static_camera: bool = True, radius: int = 3):
    """Fill each masked pixel from the temporally nearest frame where it is visible.

    With ``static_camera`` the pixel is taken at the same image position (fixed cameras, as in the simulated
    recordings). Otherwise each other frame is first aligned to the target one by dense optical flow
    (OpenCV DIS), nearest frames first. Pixels visible in no frame fall back to ``cv2.inpaint``.
    Returns (inpainted frames, fraction of masked pixels filled temporally).
    """
    check_clip(frames, masks)
    if static_camera:
        out, filled = _nearest_visible_static(frames, masks)
    else:
        out, filled = _nearest_visible_flow(frames, masks)
    holes = masks & ~filled
    for t in np.flatnonzero(holes.reshape(len(holes), -1).any(axis=1)):
        out[t] = cv2.inpaint(out[t], holes[t].astype(np.uint8), radius, cv2.INPAINT_TELEA)
    n_masked = masks.sum()
    return out, float(filled[masks].sum() / n_masked) if n_masked else 1.0


def _nearest_visible_static(frames: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the value of the nearest frame (in time) in which it is unmasked: one forward and one
    backward sweep carrying the last visible value and its frame index."""
    n = len(frames)
    visible = ~masks
    last_value = np.zeros_like(frames)
    last_index = np.full(masks.shape, -(10**9), dtype=np.int64)
    value, index = np.zeros_like(frames[0]), np.full(masks.shape[1:], -(10**9), dtype=np.int64)
    for t in range(n):
        value = np.where(visible[t][..., None], frames[t], value)
        index = np.where(visible[t], t, index)
        last_value[t], last_index[t] = value, index
    out = frames.copy()
    filled = np.zeros_like(masks)
    value, index = np.zeros_like(frames[0]), np.full(masks.shape[1:], 10**9, dtype=np.int64)
    for t in range(n - 1, -1, -1):
        value = np.where(visible[t][..., None], frames[t], value)
        index = np.where(visible[t], t, index)
        use_next = (index - t) < (t - last_index[t])
        best = np.where(use_next[..., None], value, last_value[t])
        found = np.minimum(index - t, t - last_index[t]) < n
        fill = masks[t] & found
        out[t][fill] = best[fill]
        filled[t] = fill
    return out, filled


def _nearest_visible_flow(frames: np.ndarray, masks: np.ndarray, max_offset: int = 15):
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    gray = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
    h, w = masks.shape[1:]
    grid_x, grid_y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    out, filled = frames.copy(), np.zeros_like(masks)
    for t in range(len(frames)):
        todo = masks[t].copy()
        for offset in range(1, max_offset + 1):
            if not todo.any():
                break
            for s in (t - offset, t + offset):
                if not 0 <= s < len(frames) or not todo.any():
                    continue
                flow = dis.calc(gray[t], gray[s], None)  # where each pixel of t is found in s
                map_x, map_y = grid_x + flow[..., 0], grid_y + flow[..., 1]
                warped = cv2.remap(frames[s], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
                warped_mask = (
                    cv2.remap(
                        masks[s].astype(np.uint8),
                        map_x,
                        map_y,
                        cv2.INTER_NEAREST,
                        borderMode=cv2.BORDER_CONSTANT,
                        borderValue=1,
                    )
                    > 0
                )
                inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
                take = todo & ~warped_mask & inside
                out[t][take] = warped[take]
                filled[t] |= take
                todo &= ~take
    return out, filled


# -- quality against a ground truth, inside the mask ------------------------------------------------------


def psnr_in_mask(pred: np.ndarray, truth: np.ndarray, masks: np.ndarray) -> float:
    """PSNR (dB) over the masked pixels of a clip."""
    diff = pred.astype(np.float64) - truth.astype(np.float64)
    mse = float((diff[masks] ** 2).mean()) if masks.any() else 0.0
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def ssim_in_mask(pred: np.ndarray, truth: np.ndarray, masks: np.ndarray) -> float:
    """Mean SSIM (Gaussian 11x11 window, sigma 1.5, on luma) over the masked pixels of a clip."""
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    values = []
    for p, g, m in zip(pred, truth, masks, strict=True):
        if not m.any():
            continue
        x = cv2.cvtColor(p, cv2.COLOR_RGB2GRAY).astype(np.float64)
        y = cv2.cvtColor(g, cv2.COLOR_RGB2GRAY).astype(np.float64)

        def blur(a):
            return cv2.GaussianBlur(a, (11, 11), 1.5)

        mx, my = blur(x), blur(y)
        vx, vy, cxy = blur(x * x) - mx**2, blur(y * y) - my**2, blur(x * y) - mx * my
        ssim = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
        values.append(ssim[m])
    return float(np.concatenate(values).mean()) if values else 1.0


def load_inpainter(name: str, checkpoint: str | Path | None = None, device: str = "cpu") -> Inpainter:
    """The inpainter called ``name``: one of ``CLASSICAL_INPAINTERS``, or ``module:factory`` for a learned
    one, where ``module`` is an importable module or a ``.py`` file and ``factory(checkpoint=Path | None,
    device=str)`` returns an ``Inpainter``. Whatever it returns is checked and used inside the masks only."""
    if name == "temporal":
        return lambda frames, masks: inpaint_temporal(frames, masks, static_camera=True)[0]
    if name == "flow":
        return lambda frames, masks: inpaint_temporal(frames, masks, static_camera=False)[0]
    if name == "spatial":
        return inpaint_spatial
    if ":" not in name:
        raise ValueError(
            f"inpainter={name!r}: expected one of {CLASSICAL_INPAINTERS} or module:factory (a learned one)"
        )
    if checkpoint is not None and not Path(checkpoint).is_file():
        raise FileNotFoundError(f"inpainter checkpoint {checkpoint} does not exist")
    module_name, factory_name = name.rsplit(":", 1)
    module = _import_module(module_name, name)
    factory = getattr(module, factory_name, None)
    if not callable(factory):
        raise ValueError(f"inpainter={name!r}: module {module_name} has no callable {factory_name!r}")
    model = factory(checkpoint=Path(checkpoint) if checkpoint is not None else None, device=device)

    def learned(frames: np.ndarray, masks: np.ndarray) -> np.ndarray:
        check_clip(frames, masks)
        filled = np.asarray(model(frames, masks))
        if filled.shape != frames.shape or filled.dtype != np.uint8:
            raise ValueError(
                f"inpainter {name} returned {filled.shape} {filled.dtype}: expected {frames.shape} uint8"
            )
        return np.where(masks[..., None], filled, frames)

    return learned


def _import_module(module_name: str, spec: str):
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise FileNotFoundError(f"inpainter={spec!r}: no such file {path}")
        loader = importlib.util.spec_from_file_location(f"ag2manip_inpainter_{path.stem}", path)
        module = importlib.util.module_from_spec(loader)
        loader.loader.exec_module(module)
        return module
    try:
        return importlib.import_module(module_name)
    except ImportError as err:
        raise ImportError(f"inpainter={spec!r}: cannot import {module_name} ({err})") from err
