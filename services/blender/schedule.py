"""Placing moves on the machine clock (pure).

Exact stop: each move starts when the previous one ends, so the trajectory is final up to
the end of the move just placed.  Blending will start moves earlier within the tolerance
and hold back ``committed`` by its look-ahead.
"""
from __future__ import annotations


def exact_stop(clock: float, duration: float) -> tuple[float, float, float]:
    """(t0, committed, new clock) for a move of ``duration`` placed at ``clock``."""
    end = clock + duration
    return clock, end, end
