"""The blender's core (pure): path control, and the superposition blend's placing of
planned moves on the clock (look-ahead: one move), for the process and ``snapcnc plan``;
the default look-ahead over many moves is :mod:`services.blender.lookahead`.

Path control, as the program and the run set it: the machine's ``tolerance`` and
``blend`` mode, overridden by the run, then G64 [P] [Q] (blend; P the tolerance in mm,
Q the naive-CAM merge) and G61 (exact path: stop where the path turns) / G61.1 (exact
stop: stop after every move) in the program.  A corner blends when both of its moves were
programmed in blend mode with a tolerance > 0, within the smaller of their tolerances.  Moves that may be blended are planned with half the top derivative's limit
(snap for 15 segments, jerk for 7, acceleration for trapezoids), path and axes: that
derivative is piecewise constant, so two overlapping moves could otherwise add up to
2·sin(θ/2) of it; halved, any two sum within the limit, and the search bounds the rest.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

from motion.profiles import Limits
from services.blender.superposition import BlendResult, blend

MERGE_SHARE = 0.5  # of the tolerance the naive-CAM merge takes when G64 names no Q
CORNERS_KEPT = 256  # the latest corners a blender keeps for inspection (a long job's
# memory stays bounded; ``snapcnc plan`` takes each as it is placed)


@dataclass
class PathControl:
    """What the program and the run say about blending, as the blocks go by."""

    tolerance: float  # mm
    mode: str  # lookahead | superposition | polynomial | none
    exact_stop: bool = False  # G61 / G61.1 in effect
    stop_each: bool = False  # G61.1: a stop after every move, even in line
    merge: float = 0.0  # mm, G64 Q: the naive-CAM merge (look-ahead only)

    def update(self, mode: str, tolerance: Optional[float], default: float,
               merge: Optional[float] = None) -> None:
        """A path_control block: exact_path / exact_stop (G61, G61.1) or blend
        (G64 [P] [Q])."""
        self.exact_stop = mode != "blend"
        self.stop_each = mode == "exact_stop"
        if mode == "blend":
            self.tolerance = default if tolerance is None else tolerance
            # G64 without Q merges within half the tolerance (LinuxCNC: all of P, and
            # its path may stray by P + Q; here the merge and the blend share P)
            self.merge = MERGE_SHARE * self.tolerance if merge is None else merge

    @property
    def blending(self) -> bool:
        return self.mode != "none" and not self.exact_stop and self.tolerance > 0

    @property
    def lookahead(self) -> bool:
        return self.mode == "lookahead"

    @property
    def overlapping(self) -> bool:
        """Moves may overlap their neighbours (superposition): plan them with half the
        top derivative's limit."""
        return self.blending and self.mode == "superposition"


def top_share(limits: Limits, order: int, share: float) -> Limits:
    """``limits`` with the top derivative of ``order`` scaled by ``share``."""
    q = list(limits.as_tuple())
    q[order - 1] *= share
    return Limits(*q)


@dataclass
class Placed:
    """A move on the clock: it starts at ``t0``; the motion is final up to ``committed``."""

    t0: float
    committed: float
    move: Any
    order: int
    line: int
    payload: Any = None  # what the caller wants back (the process: the move message)
    corner: Optional[BlendResult] = None  # the blend with the previous move


@dataclass
class _Pending:
    placed: Placed
    tolerance: float  # 0 when this move may not be blended with the next


class Blender:
    def __init__(self, path: Limits, axes: list[Limits]) -> None:
        self.path, self.axes = path, axes
        self.clock = 0.0  # where the next move starts after an exact stop
        self.pending: Optional[_Pending] = None
        self.corners: deque[BlendResult] = deque(maxlen=CORNERS_KEPT)
        self.before_end = 0.0  # the end of the move before the pending one

    def add(self, move, order: int, tolerance: float, line: int = 0, payload: Any = None
            ) -> list[Placed]:
        """A planned move; ``tolerance`` 0 for an exact stop before it.  Returns the
        moves now final (the previous one, once its overlap with this one is known)."""
        out = []
        prev = self.pending
        t0, corner = self.clock, None
        if prev is not None:
            tol = min(prev.tolerance, tolerance) if prev.tolerance > 0 else 0.0
            corner = blend(prev.placed.move, move, tol, self.path, self.axes,
                           min(prev.placed.order, order))
            self.corners.append(corner)
            t0 = prev.placed.t0 + prev.placed.move.duration - corner.overlap
            # never before the move two back has ended: the phases rule that out, and a
            # picosecond keeps rounding ((t0 + T) - t0 < T) from joining three moves at an
            # instant
            if self.before_end > 0:
                t0 = max(t0, self.before_end + 1e-12 * max(1.0, self.before_end))
            self.before_end = prev.placed.t0 + prev.placed.move.duration
            prev.placed.committed = t0
            out.append(prev.placed)
        self.pending = _Pending(Placed(t0, t0 + move.duration, move, order, line, payload,
                                       corner), tolerance)
        self.clock = t0 + move.duration
        return out

    def flush(self) -> list[Placed]:
        """An exact stop: the pending move ends at rest; the clock moves to its end."""
        if self.pending is None:
            return []
        placed = self.pending.placed
        self.pending = None
        placed.committed = placed.t0 + placed.move.duration
        self.before_end = placed.committed
        self.clock = max(self.clock, placed.committed)
        return [placed]

    def wait(self, seconds: float) -> None:
        """A dwell after an exact stop."""
        self.clock += seconds


def make_blender(mode: str, path: Limits, axes: list[Limits]):
    """The blender a path-control mode asks for (the same for the process and offline)."""
    if mode == "lookahead":
        from services.blender.lookahead import LookAheadBlender
        return LookAheadBlender(path, axes)
    if mode == "polynomial":
        from services.blender.polynomial import PolyBlender
        return PolyBlender(path, axes)
    return Blender(path, axes)


def add_move(blender, control: PathControl, move, order: int, tolerance: float, line: int,
             payload: Any) -> list[Placed]:
    """One move into ``blender`` as path control says: the naive-CAM merge for the
    look-ahead, and a stop after it under G61.1."""
    if control.lookahead:
        out = blender.add(move, order, tolerance, line, payload, merge=control.merge)
    else:
        out = blender.add(move, order, tolerance, line, payload)
    if control.stop_each:
        out += blender.flush()
    return out
