"""Timing a planned joint path within an acceleration limit (``retarget.timing``)."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_ag2manip.retarget.timing import retime, sample

DT = 0.05


def _ticks(path: np.ndarray, where: np.ndarray) -> np.ndarray:
    return np.vstack([path[:1], sample(path, where)])  # the start, then one configuration per tick


def _acceleration(ticks: np.ndarray) -> np.ndarray:
    rest = np.zeros((1, ticks.shape[1]))
    velocity = np.vstack([rest, np.diff(ticks, axis=0) / DT, rest])  # at rest before and after
    return np.abs(np.diff(velocity, axis=0)) / DT


@pytest.mark.parametrize("shape", ["ramp", "reversals", "ik-like"])
def test_the_timed_path_keeps_the_limit_and_the_path(shape):
    rng = np.random.default_rng(0)
    if shape == "ramp":  # the IK's segment: full speed from the first tick to the last
        path = np.linspace(0.0, 40 * 1.2 * DT, 41)[:, None] * np.ones((1, 7))
    elif shape == "reversals":
        path = np.cumsum(rng.uniform(-0.06, 0.06, (120, 7)), axis=0)
    else:  # moves, a held pose, moves again
        first = np.concatenate([np.linspace(0, 0.5, 30), np.full(10, 0.5), np.linspace(0.5, -0.2, 40)])
        path = first[:, None] * np.linspace(0.2, 1.0, 7)[None]
    assert _acceleration(path).max() > 5.0  # as planned, the path breaks the limit
    where = retime(path, DT, 5.0)
    ticks = _ticks(path, where)
    assert _acceleration(ticks).max() <= 5.0 + 1e-9
    assert np.all(np.diff(where) > 0) and where[-1] == len(path) - 1  # forward only, to the end
    assert len(where) >= len(path) - 1  # never faster than planned
    assert np.abs(np.diff(ticks, axis=0)).max() <= np.abs(np.diff(path, axis=0)).max() + 1e-12
    # Every tick lies on the straight line between two consecutive planned configurations.
    low = np.floor(where).astype(int).clip(max=len(path) - 2)
    u = (where - low)[:, None]
    assert np.allclose(ticks[1:], (1 - u) * path[low] + u * path[low + 1])


def test_a_path_within_the_limit_keeps_its_ticks():
    smooth = np.concatenate([np.zeros(5), np.linspace(0, 1, 20) ** 2 * 0.05])[:, None] * np.ones((1, 3))
    assert _acceleration(smooth).max() < 5.0
    where = retime(smooth, DT, 5.0)
    assert np.allclose(where, np.arange(1, len(smooth)))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="expected \\(N >= 2, joints\\)"):
        retime(np.zeros((1, 7)), DT, 5.0)
    with pytest.raises(ValueError, match="max_acceleration=0"):
        retime(np.zeros((3, 7)), DT, 0.0)
