"""Quantization of the free position to machine steps, without drift.

The absolute position is rounded every period and the step count is the difference of
rounded absolutes, so rounding never accumulates (a sum of rounded increments would).
"""
from __future__ import annotations

import numpy as np

INT16 = np.iinfo(np.int16)


class StepOverflow(ValueError):
    """A per-period step count does not fit the frame's int16 field."""


def absolute_steps(position: np.ndarray, steps_per_mm: np.ndarray) -> np.ndarray:
    """Rounded absolute step positions, (3, N) mm -> (3, N) int64."""
    return np.rint(position * np.asarray(steps_per_mm)[:, None]).astype(np.int64)


def step_increments(absolute: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Per-period counts from absolute steps, checked to fit int16: (3, N) int16."""
    inc = np.diff(np.concatenate((np.asarray(previous)[:, None], absolute), axis=1), axis=1)
    if inc.size and (inc.max() > INT16.max or inc.min() < INT16.min):
        raise StepOverflow(f"step count {int(np.abs(inc).max())} per period exceeds int16")
    return inc.astype(np.int16)
