"""The polynomial corner blend on the clock (pure): the blender's ``--blend polynomial``.

Each corner between two lines is replaced by a polynomial (motion.polyblend) from a point
L before the corner to L after it; the lines in between are re-planned to start and end
at the blend speed (motion.profiles.plan_profile_between), so the moves follow one
another with no overlap and the motion is continuous through every corner.  Look-ahead is
one move, as for superposition; what keeps that safe:

- L ≤ 0.4 of each line, so a line keeps 20 % of its length between its two blends;
- the blend speed v_b is the lowest of: what the blend's polynomial allows within the
  path and axis limits (exact maxima), the two lines' own speed limits (feed and
  eq. 4.1), what the line before can reach from its entry speed, and what lets the line
  after stop within what is left of it (with a 1.25 margin: a time-optimal S-curve to a
  lower non-zero speed can need up to 1.19 times the distance of a full stop), so the
  next corner, or an exact stop, is always reachable.

Corners with an arc, turns under 1e-6 rad (collinear lines: they simply continue) or
over 170°, and exact stops end at rest, as the rest-to-rest moves do; so does a corner
where stopping costs less time than the best blend (a sharp corner at a tight tolerance
under low jerk and snap limits: the blend must crawl round it).  The blend's shape (its
end-derivative factor k, ``SHAPES``) is the one that costs the least time against
cruising through: its own time plus the two speed changes to its end speed and back.
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from motion.moves import LineMove
from motion.polyblend import (PolyMove, arc_length, corner_blend, derivative, min_norm,
                              shortest_time)
from motion.profiles import (InfeasibleProfile, Limits, change_time, plan_profile_between,
                             reachable_speed)
from planning.placed import CORNERS_KEPT, Placed, Replanned

SHARE = 0.4  # of each line a blend may use
SHAPES = (2.0, 2.5, 3.0)  # end-derivative factors k tried at each corner
STOP_MARGIN = 1.25
STOP_PREFERENCE = 0.85  # blend only when its estimated cost is under this share of a stop
MAX_TURN = math.radians(170.0)


@dataclass
class _Line:
    """The pending line: where it now starts (after the blend before it) and how fast."""
    move: LineMove
    order: int
    tolerance: float
    line: int
    payload: Any
    start: np.ndarray
    v0: float
    used: float  # length taken by the blend at its start


@dataclass
class PolyCorner:
    line: int
    t0: float
    speed: float
    deviation: float
    degree: int
    L: float
    min_speed: float  # the lowest speed along the blend
    seconds: float  # what choosing it cost


class PolyBlender:
    """The Blender's interface (add, flush, wait, clock) with polynomial corners."""

    def __init__(self, path: Limits, axes: list[Limits]) -> None:
        self.path, self.axes = path, axes
        self.clock = 0.0
        self.pending: Optional[_Line | Placed] = None  # a line, or an arc as planned
        self.corners: deque[PolyCorner] = deque(maxlen=CORNERS_KEPT)

    def add(self, move, order: int, tolerance: float, line: int = 0, payload: Any = None
            ) -> list[Placed]:
        prev = self.pending
        if isinstance(prev, _Line) and isinstance(move, LineMove) and prev.tolerance > 0 \
                and tolerance > 0:
            out = self._corner(prev, move, order, min(prev.tolerance, tolerance), line,
                               payload, tolerance)
            if out is not None:
                return out
        out = self.flush()
        if isinstance(move, LineMove):
            self.pending = _Line(move, order, tolerance, line, payload, move.start, 0.0, 0.0)
        else:  # an arc runs rest to rest as planned
            self.pending = Placed(self.clock, self.clock + move.duration, move, order, line,
                                  payload)
        return out

    def flush(self) -> list[Placed]:
        """An exact stop: the pending move ends at rest."""
        prev, self.pending = self.pending, None
        if prev is None:
            return []
        if isinstance(prev, Placed):
            placed = prev
        else:
            placed = self._place_line(prev, prev.move.end, 0.0)
        self.clock = placed.t0 + placed.move.duration
        placed.committed = self.clock
        return [placed]

    def wait(self, seconds: float) -> None:
        self.clock += seconds

    # ---- a corner -----------------------------------------------------------------
    def _corner(self, a: _Line, b: LineMove, order: int, tol: float, line: int,
                payload: Any, b_tol: float) -> list[Placed] | None:
        t_start = time.perf_counter()
        u1, u2 = a.move.unit, b.unit
        turn = math.acos(max(-1.0, min(1.0, float(u1 @ u2))))
        if turn > MAX_TURN:
            return None
        len_a = float(np.linalg.norm(a.move.end - a.start))
        max_l = min(SHARE * a.move.length, SHARE * b.length, len_a - 0.2 * a.move.length)
        if max_l <= 0:
            return None
        v_line = min(a.move.limits.v, b.limits.v)
        shape = self._best_shape(a, b, u1, u2, tol, max_l, order, v_line, len_a)
        if shape is None:  # stopping at the corner costs less than any blend
            return None
        cb, v_b = shape
        L = cb.L
        corner = a.move.end
        pa = corner - L * u1
        try:
            first = self._place_line(a, pa, v_b)
        except InfeasibleProfile:
            return None
        T = cb.k * L / v_b
        blend = PolyMove(pa, cb.poly, T, corner.copy(), order, self.path, cb.deviation,
                         arc_length(cb.poly))
        t_blend = first.t0 + first.move.duration
        first.committed = t_blend
        placed_blend = Placed(t_blend, t_blend + T, blend, order, line, Replanned(None))
        self.clock = t_blend + T
        lowest = min_norm(derivative(cb.poly, 1)) / T
        self.corners.append(PolyCorner(line, t_blend, v_b, cb.deviation, cb.degree, L,
                                       lowest, time.perf_counter() - t_start))
        self.pending = _Line(b, order, b_tol, line, payload, corner + L * u2, v_b, L)
        return [first, placed_blend]

    def _best_shape(self, a: _Line, b: LineMove, u1, u2, tol: float, max_l: float,
                    order: int, v_line: float, len_a: float):
        """(blend, speed) of the shape (end-derivative factor k) that costs the least time
        against cruising through at the lines' speed — the blend's own time plus the two
        speed changes down to its speed and back — or None when stopping costs less."""
        line = a.move
        stop = 2 * change_time(line.profile.order, line.limits, v_line, 0.0)
        # no blend can beat the stop if even the fastest the two lines allow (L → 0)
        # costs as much in speed changes alone (short CAM segments: nothing to gain)
        cap = min(v_line, reachable_speed(line.profile.order, line.limits, a.v0, len_a),
                  reachable_speed(b.profile.order, b.limits, 0.0,
                                  (1 - SHARE) * b.length / STOP_MARGIN))
        if 2 * change_time(line.profile.order, line.limits, v_line, cap) >= stop:
            return None
        best = (STOP_PREFERENCE * stop, None, 0.0)
        for k in SHAPES:
            cb = corner_blend(u1, u2, tol, max_l, k)
            v_b = self._speed(a, b, cb, order, v_line, len_a)
            if not (v_b > 0 and math.isfinite(v_b)):
                continue
            cost = (k * cb.L / v_b - arc_length(cb.poly) / v_line
                    + 2 * change_time(line.profile.order, line.limits, v_line, v_b))
            if cost < best[0]:
                best = (cost, cb, v_b)
        return None if best[1] is None else (best[1], best[2])

    def _speed(self, a: _Line, b: LineMove, cb, order: int, v_line: float,
               len_a: float) -> float:
        """The blend's speed: within the limits on the polynomial, the lines' speeds,
        what the line before can reach, and what lets the line after stop."""
        t_min = shortest_time(cb.poly, order, self.path, self.axes)
        v_b = min(cb.k * cb.L / t_min if t_min > 0 else math.inf, v_line)
        v_b = min(v_b, reachable_speed(a.move.profile.order, a.move.limits, a.v0,
                                       len_a - cb.L))
        stop_room = (b.length - cb.L - SHARE * b.length) / STOP_MARGIN
        return min(v_b, reachable_speed(b.profile.order, b.limits, 0.0, stop_room))

    def _place_line(self, ln: _Line, end: np.ndarray, v1: float) -> Placed:
        """The pending line from where it starts now to ``end``, entering at its speed
        and leaving at ``v1``; the planned move itself when nothing changed."""
        m = ln.move
        if ln.v0 == 0.0 and v1 == 0.0 and ln.used == 0.0 and np.array_equal(end, m.end):
            move, payload = m, ln.payload
        else:
            length = float(np.linalg.norm(end - ln.start))
            profile = plan_profile_between(m.profile.order, length, m.limits, ln.v0, v1)
            move = LineMove(ln.start, m.unit, length, profile, m.limits)
            payload = Replanned(ln.payload)
        return Placed(self.clock, self.clock + move.duration, move, ln.order, ln.line,
                      payload)
