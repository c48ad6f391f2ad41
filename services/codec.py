"""Planned moves between their motion-core form and their protocol message (exact floats)."""
from __future__ import annotations

import numpy as np

from motion.moves import LineMove
from motion.profiles import Limits, profile_from_pieces
from protocol.messages import PlannedMove


def move_to_message(move: LineMove, job: int, line: int, kind: str) -> PlannedMove:
    p = move.profile
    return PlannedMove(job, 0, line, kind, move.start.tolist(), move.end.tolist(),
                       move.length, p.duration, p.order, p.durations.tolist(), p.coeffs.tolist(),
                       dict(p.periods), p.bound, list(move.limits.as_tuple()))


def move_from_message(msg: PlannedMove) -> LineMove:
    start = np.asarray(msg.start, dtype=float)
    delta = np.asarray(msg.end, dtype=float) - start
    unit = delta / msg.length if msg.length > 0 else np.zeros(3)
    profile = profile_from_pieces(msg.order, msg.durations, msg.coeffs, msg.periods,
                                  msg.bound)
    return LineMove(start, unit, msg.length, profile, Limits(*msg.limits))
