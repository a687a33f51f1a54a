"""Time along a planned joint path, within an acceleration limit.

The IK plans one configuration per control tick at up to the joint-speed cap, so a segment starts and stops
within one tick: 24 rad/s^2 for a joint that goes from rest to 1.2 rad/s in 50 ms, where the FR3 allows
7.5-20 (and a real controller trails such a stream). ``retime`` keeps the path (the same configurations,
in order, joined by straight lines in joint space) and only stretches the time between them, never shortens
it, until no joint accelerates faster than the limit, from rest at the start to rest at the end.
"""

from __future__ import annotations

import numpy as np

# Segment durations are stretched by the square root of their worst waypoint's excess; a ramp from rest to
# full speed spreads over a few ticks in some hundreds of passes, so this bound is not reached in practice.
MAX_PASSES = 5000


def retime(path: np.ndarray, dt: float, max_acceleration: float) -> np.ndarray:
    """Where along ``path`` the arm is at each control tick once the path is timed within
    ``max_acceleration``.

    Args:
        path: (N, J) configurations: the start (at rest), then one per planned tick of ``dt`` seconds.
        dt: the planned spacing and the control period (s).
        max_acceleration: the limit of every joint (rad/s^2).

    Returns:
        (M,) fractional indices into ``path``, one per tick from the first after the start: increasing, the
        last one N - 1 (the path's end, held). M >= N - 1: the retimed path takes as long or longer.
    """
    if path.ndim != 2 or len(path) < 2:
        raise ValueError(f"path of shape {path.shape}: expected (N >= 2, joints)")
    if not (dt > 0 and max_acceleration > 0):
        raise ValueError(f"dt={dt}, max_acceleration={max_acceleration}: expected positive numbers")
    steps = np.diff(path, axis=0)  # (N-1, J)
    durations = np.full(len(steps), dt)  # (N-1,)
    for _ in range(MAX_PASSES):
        velocity = _velocity(steps, durations)  # (N+1, J): at rest before the start and after the end
        excess = np.abs(np.diff(velocity, axis=0)) / (dt * max_acceleration)  # (N, J) at each waypoint
        worst = excess.argmax(axis=1)  # (N,) the joint that sets each waypoint's excess
        excess = excess.max(axis=1)
        if excess.max() <= 1.0:
            break
        # Waypoint i joins velocity rows i (before) and i + 1 (after): the faster one, on the worst joint,
        # slows; slowing the slower one would widen the gap. Row r >= 1 is segment r - 1.
        rows = np.arange(len(excess))
        faster = np.where(np.abs(velocity[rows + 1, worst]) >= np.abs(velocity[rows, worst]), rows + 1, rows)
        stretch = np.ones(len(velocity))
        # Aimed 1 % under the limit, so that the passes end rather than creep toward it.
        np.maximum.at(stretch, faster, np.sqrt(np.maximum(excess / 0.99, 1.0)))
        durations *= stretch[1:-1]
    else:
        raise RuntimeError(f"retime did not converge in {MAX_PASSES} passes")
    times = np.concatenate([[0.0], np.cumsum(durations)])  # (N,) when the arm passes each waypoint
    ticks = dt * np.arange(1, int(np.ceil(times[-1] / dt - 1e-9)) + 1)
    return np.interp(ticks, times, np.arange(len(path), dtype=float))


def _velocity(steps: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """(N+1, J) each segment's velocity, with rest before the first and after the last. A change of velocity
    is divided by one tick (no segment is shorter), so that the path sampled at the ticks keeps the limit."""
    rest = np.zeros((1, steps.shape[1]))
    return np.concatenate([rest, steps / durations[:, None], rest])


def sample(path: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(M, J) the configurations at fractional ``positions`` along ``path`` (straight lines in between)."""
    columns = np.arange(len(path), dtype=float)
    return np.stack([np.interp(positions, columns, path[:, j]) for j in range(path.shape[1])], axis=1)
