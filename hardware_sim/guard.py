"""The coprocessor checks what it is sent against the machine it drives: a frame whose
steps break an axis's velocity or acceleration is refused before any of it runs (a bug
or a forged frame must not drive the motors), whatever the bus let through.

Step counts are positions rounded to whole steps, so the bounds carry the rounding: per
period at most ⌈v·T_s·spm⌉ + 1 steps; over a window of N periods at most v·N·T_s·spm + 2;
between two consecutive windows a change of at most a·(N·T_s)²·spm + 4.  Within them the
executor's motion (checked itself at every period against every limit) always fits.
"""
from __future__ import annotations

import numpy as np

from protocol import frames

WINDOW = 64  # periods per window of the sums (8 ms)
SLACK = 1.02  # 2 % on the limits: the executor holds them exactly; a forged frame is far off


def frame_violation(entries: np.ndarray, spm: np.ndarray, velocity: np.ndarray,
                    acceleration: np.ndarray, period_s: float) -> str | None:
    """Why these entries must not run (None: they may); axes x, y, z."""
    motion = entries["cmd"] == frames.CMD_MOTION
    steps = entries["steps"][:, :3].astype(np.int64) * motion[:, None]
    per_period = np.ceil(velocity * SLACK * period_s * spm) + 1
    worst = np.abs(steps).max(axis=0) if len(steps) else np.zeros(3)
    for i, name in enumerate("xyz"):
        if worst[i] > per_period[i]:
            return (f"axis {name}: {int(worst[i])} steps in one period (at most "
                    f"{int(per_period[i])} at {velocity[i]:g} mm/s)")
    n = len(steps) // WINDOW
    if n == 0:
        return None
    sums = steps[:n * WINDOW].reshape(n, WINDOW, 3).sum(axis=1)
    span = WINDOW * period_s
    v_max = velocity * SLACK * span * spm + 2
    a_max = acceleration * SLACK * span ** 2 * spm + 4
    for i, name in enumerate("xyz"):
        if np.abs(sums[:, i]).max() > v_max[i]:
            return (f"axis {name}: {int(np.abs(sums[:, i]).max())} steps in {span * 1e3:g} ms "
                    f"(at most {v_max[i]:.0f} at {velocity[i]:g} mm/s)")
        if n > 1 and np.abs(np.diff(sums[:, i])).max() > a_max[i]:
            return (f"axis {name}: its speed changes by {np.abs(np.diff(sums[:, i])).max()} "
                    f"steps per {span * 1e3:g} ms within {span * 1e3:g} ms (at most "
                    f"{a_max[i]:.0f} at {acceleration[i]:g} mm/s²)")
    return None
