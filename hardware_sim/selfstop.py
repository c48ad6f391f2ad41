"""The coprocessor's own stop when its executor is lost: the motion it still holds (ring
and link FIFO), slowed to rest along the same path.

The ``n`` motion entries held are the path's next ``n`` periods.  Played through a path
clock whose rate falls from 1 to 0 by a quintic smootherstep over ``2n`` periods, they
cover exactly those ``n`` periods of path (the rate's integral is half the ramp) and end
at rest: the same path, never faster than planned, with the ramp's own acceleration
``rate'·v`` (at most 15/8 · v / (2n·T_s): 81 mm/s² from 50 mm/s with the link full,
576 ms held) added to what the motion had.  With little held the ramp is short and that
term large: the stop is within the limits only when enough was held (docs/security.md).

Motion is held only up to the first command entry (a dwell, a relay switch): the path is
at rest there already, so those entries run as they are, with no ramp.
"""
from __future__ import annotations

import numpy as np

from protocol import frames

RAMP_PER_HELD = 2  # ramp periods per period of motion held


def motion_held(entries: np.ndarray) -> tuple[np.ndarray, bool]:
    """The motion entries before the first command entry, and whether one follows
    (then the path is at rest at their end: no ramp is needed)."""
    other = np.flatnonzero(entries["cmd"] != frames.CMD_MOTION)
    if other.size:
        return entries[:other[0]], True
    return entries, False


def ramp_to_rest(steps: np.ndarray) -> np.ndarray:
    """Steps per period (N, axes) of a path → steps per period (2N, axes) of the same path
    slowing smoothly from its speed to rest, covering all N periods of it."""
    n = len(steps)
    if n == 0:
        return steps.copy()
    axes = steps.shape[1]
    path = np.vstack([np.zeros((1, axes)), np.cumsum(steps, axis=0)])  # after k periods
    ramp = RAMP_PER_HELD * n
    s = np.arange(1, ramp + 1) / ramp
    tau = ramp * (s - (s ** 6 - 3 * s ** 5 + 2.5 * s ** 4))  # ∫ (1 - smootherstep)
    grid = np.arange(n + 1)
    at = np.rint(np.column_stack([np.interp(tau, grid, path[:, a]) for a in range(axes)]))
    return np.diff(np.vstack([np.zeros((1, axes)), at]), axis=0).astype(np.int64)
