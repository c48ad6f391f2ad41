"""The look-ahead blender (pure): the blenders' interface over :mod:`motion.lookahead`.

Moves the planner left unplanned (:class:`Unplanned`: geometry and a speed cap) become
the pieces of a stretch — lines as they are (or merged, G64 Q, as LinuxCNC's naive-CAM
filter does), arcs and helices as chords within a fifth of the tolerance (at most
``CHORD_ERROR``) — and come back as filtered parts on the clock.  Anything else (an exact
arc, a point-to-point law) ends the stretch and runs rest-to-rest, as planned.

The tolerance each piece gets for the filter is what the merge and the chords left of
it, so the executed path stays within the tolerance of the programmed points and arcs.
"""
from __future__ import annotations

import copy
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from motion.arcs import plan_arc
from motion.fir import kernel_for
from motion.lookahead import AVERAGING_LEFT, MIN_TURN, STEP_ROOM, LookAhead, Piece, Unplanned
from motion.moves import line_limits
from motion.profiles import InfeasibleProfile, Limits
from motion.moves import plan_line
from planning.blend_floor import LOOKAHEAD_CHUNK, ExactStopFloor, floored_superposition
from planning.placed import CORNERS_KEPT, Placed

CHORD_ERROR = 0.01  # mm: the most an arc's chords stray from it
SHORT_STRETCH = 64  # moves: a stretch known whole up to this long is also superposed
CHORD_SHARE = 0.2  # of the tolerance the chords may take
MERGE_POINTS = 100  # LinuxCNC's naive-CAM chain length


@dataclass
class _Chain:
    """Feeds buffered for the naive-CAM merge (LinuxCNC ``see_segment``/``linkable``)."""

    start: np.ndarray
    speed: float
    q: float
    eps: float
    xyz: np.ndarray = field(default_factory=lambda: np.empty((MERGE_POINTS, 3)))
    count: int = 0  # points buffered (in ``xyz``)
    lines: list = field(default_factory=list)  # each point's program line
    rel: np.ndarray = field(default_factory=lambda: np.empty((MERGE_POINTS, 3)))  # xyz
    # less the start, and its squares (the check per move: a few numpy calls, not ten)
    rel2: np.ndarray = field(default_factory=lambda: np.empty(MERGE_POINTS))

    def add(self, point: np.ndarray, line: int) -> None:
        n = self.count
        self.xyz[n] = point
        r = self.rel[n] = point - self.start
        self.rel2[n] = r @ r
        self.count = n + 1
        self.lines.append(line)

    @property
    def line(self) -> int:
        """The last point's program line."""
        return self.lines[-1]

    @property
    def end(self) -> np.ndarray:
        return self.xyz[self.count - 1]

    def linkable(self, end: np.ndarray) -> bool:
        """Every buffered point within Q of the segment from the chain's start to ``end``."""
        if self.count >= MERGE_POINTS or np.array_equal(end, self.start):
            return False
        return self.deviation(end, self.count) <= self.q

    def deviation(self, end: np.ndarray, n: int) -> float:
        """The farthest of the first ``n`` points from the segment start → ``end``:
        |p|² − 2 t (p·m) + t² |m|² at t, p's place along m = end − start, within [0, 1]."""
        if not n:
            return 0.0
        m = end - self.start
        mm = float(m @ m)
        pm = self.rel[:n] @ m
        t = np.minimum(np.maximum(pm / mm, 0.0), 1.0) if mm > 0 else np.zeros(n)
        d2 = self.rel2[:n] - t * (2.0 * pm - t * mm)
        return math.sqrt(max(float(d2.max()), 0.0))


def rest_to_rest(move: Unplanned, order: int, path: Limits, axes: list[Limits]):
    """A move the planner left to the look-ahead, planned on its own from rest to rest at
    full limits — as ``--blend none`` plans it."""
    g = move.arc
    if g is not None:
        return plan_arc(move.start, g.center, g.normal, g.sweep, move.end, order, path, axes,
                        move.speed)
    return plan_line(move.start, move.end, order, path, axes, move.speed)


def floored_lookahead(path: Limits, axes: list[Limits]) -> ExactStopFloor:
    """The look-ahead, chunk by chunk never slower than exact stops (:mod:`planning.
    blend_floor`): a chunk is decided right after one of the look-ahead's plans, whose
    stop after the last piece is already checked (``LookAheadBlender.rest``), and a copy
    shares the window's pieces."""
    def exact(move, order: int, payload):
        if isinstance(move, Unplanned):
            return rest_to_rest(move, order, path, axes), (move.kind, "exact")
        return move, payload
    def least(move, order: int) -> float:
        """A lower bound of its exact stop: the trapezoid's at the path's velocity (and
        the move's cap) and acceleration — no motion within them is sooner, and eq. 4.1
        and a higher order only take longer."""
        if not isinstance(move, Unplanned):
            return move.duration
        length, v, a = move.length, min(move.speed, path.v), path.a
        return length / v + v / a if length * a >= v * v else 2.0 * math.sqrt(length / a)
    return ExactStopFloor(LookAheadBlender(path, axes), LOOKAHEAD_CHUNK, exact=exact,
                          rest=LookAheadBlender.rest, copier=LookAheadBlender.share_pieces,
                          least=least)


class LookAheadBlender:
    """add / flush / wait / clock, as :class:`planning.blend_superposition.SuperpositionBlender`."""

    def __init__(self, path: Limits, axes: list[Limits]) -> None:
        self.path, self.axes = path, axes
        self.clock = 0.0
        self.stretch: Optional[LookAhead] = None
        self.chain: Optional[_Chain] = None
        self.corners: deque = deque(maxlen=CORNERS_KEPT)  # a short group's superposition's
        self.low_speed = math.inf  # the lowest speed inside any stretch
        self.max_deviation = 0.0  # the largest deviation the planner measured
        self.pieces = 0
        # a *group*: the stretches and exact arcs since the last stop while they are short
        # (``SHORT_STRETCH`` moves) and nothing of them was handed out: held back and
        # compared whole with the superposition blend of the same moves
        self.moves: Optional[list] = []  # the group's moves while it is short and whole
        self.stretch_t0 = 0.0  # where the group starts
        self.emitted = False  # a part of the group was handed out already
        self.pending: list[Placed] = []  # the group's placements held back
        self.held: list[LookAhead] = []  # its stretches, noted if their plans run

    @property
    def streaming(self) -> bool:
        """A stretch is open: a starved stream should bring it to rest."""
        return self.stretch is not None

    def rest(self, now: bool = True):
        """Come to rest without a plan, where the stretch's last plan — checked whole, to
        rest after its last piece — covers every piece (``now`` False: only whether it
        can): that plan's uncommitted rest, then the stop, then the feeds an open
        naive-CAM chain holds, each an exact stop. Not while a short group is held
        whole."""
        la = self.stretch
        can = (la is not None and self.moves is None and la.remainder is not None and
               int(la.remainder[2][-1]) == la.last_piece)
        if not now or not can:
            return can
        placed = self._placed(la.rest_on_remainder())
        if placed:
            last = placed[-1]
            last.committed = last.t0 + last.move.duration
        self.clock = la.clock
        self._note(la)
        self.stretch, self.emitted = None, True
        c, self.chain = self.chain, None
        if c is not None:  # the feeds a naive-CAM chain holds: as exact stops after it
            points = np.vstack((c.start, c.xyz[:c.count]))
            for a, b, line in zip(points[:-1], points[1:], c.lines):
                if np.array_equal(a, b):
                    continue
                move = rest_to_rest(Unplanned("feed", a, b, c.speed, la.order), la.order,
                                    self.path, self.axes)
                placed.append(Placed(self.clock, self.clock + move.duration, move, la.order,
                                     line, ("feed", "exact")))
                self.clock = placed[-1].committed
        return placed

    def share_pieces(self, memo: dict) -> None:
        """A copy of this blender may share the window's pieces' arrays (each piece is
        copied on its own: only its speed changes, and only as the stretch is sized)."""
        if self.stretch is not None:
            for p in self.stretch.pieces:
                memo[id(p)] = copy.copy(p)

    # ---- the blenders' interface ----------------------------------------------------------
    def add(self, move, order: int, tolerance: float, line: int = 0, payload: Any = None,
            merge: float = 0.0) -> list[Placed]:
        """A move: ``Unplanned`` joins the stretch (``tolerance`` 0: its corners stop);
        a planned move runs rest-to-rest after what is pending."""
        if not isinstance(move, Unplanned):
            out = self.flush()
            placed = Placed(self.clock, self.clock + move.duration, move, order, line, payload)
            self.clock = placed.committed
            return out + [placed]
        out = []
        if self.stretch is not None and (self.stretch.order != order or
                                         self._turns_from_rest(move, tolerance) or
                                         self._outruns_kernel(move)):
            out += self.flush()
        if self.stretch is None:
            self.stretch = LookAhead(order, self.path, self.axes, move.start, self.clock)
            if not self.pending:
                self.moves, self.stretch_t0, self.emitted = [], self.clock, False
            self.stretch.defer = self.moves is not None  # while short, planned whole
        if self.moves is not None:
            self.moves.append((move, order, tolerance, line))
            if len(self.moves) > SHORT_STRETCH:  # too long to hold: it streams
                self.moves = None
                self.stretch.defer = False
                out += self._release()
        exact = self._exact_if_sooner(move, order, tolerance) if move.arc is not None \
            else None
        if exact is not None:
            # the arc on its own, exactly, from rest to rest; a short group goes on past it
            out += self._end_stretch() if self.moves is not None else self.flush()
            placed = Placed(self.clock, self.clock + exact.duration, exact, order, line,
                            ("arc", "lookahead"))
            self.clock = placed.committed
            if self.moves is not None:
                self.pending.append(placed)
                return out
            return out + [placed]
        if move.arc is not None:
            out += self._close_chain()
            out += self._arc(move, tolerance, line)
        elif move.kind == "feed" and merge > 0 and tolerance > 0:
            out += self._merge(move, tolerance, merge, line)
        else:
            out += self._close_chain()
            out += self._line(move.start, move.end, move.speed, line, tolerance)
        return out

    def _turns_from_rest(self, move: Unplanned, tolerance: float) -> bool:
        """A line that turns from the stretch's last piece where the tolerance is 0 (G61,
        ``--tolerance 0``) starts from rest anyway: it starts a stretch — and so a group —
        of its own, which is compared whole with an exact stop (a stretch of stops in
        the filter is no sooner, and costs a plan per piece)."""
        la = self.stretch
        if move.arc is not None or self.chain is not None or not la.pieces:
            return False
        last = la.pieces[-1]
        if min(last.eps, tolerance) > 0:
            return False
        d = np.asarray(move.end, float) - np.asarray(move.start, float)
        norm = math.sqrt(float(d @ d))
        return norm > 0 and float(d @ last.unit) / norm < math.cos(MIN_TURN)

    def _outruns_kernel(self, move: Unplanned) -> bool:
        """A move much faster than the stretch's kernel was sized for (a rapid after a
        slow finishing feed: the kernel, sized for the feed, would cap it there — 200 mm
        of G0 at 10 mm/s) starts a stretch of its own, from rest, when the time it gains
        there exceeds a stop's (about a kernel of each stretch)."""
        la = self.stretch
        if not la.sized or move.speed <= la.top_speed:
            return False
        speed = move.speed if move.arc is not None else \
            self._line_speed(move.start, move.end, move.speed)
        if speed <= la.top_speed:
            return False
        gain = move.length * (1.0 / la.top_speed - 1.0 / speed)
        stop = la.kernel.length + kernel_for(la.order, STEP_ROOM * speed,
                                             la.bounding).length
        return gain > stop

    def flush(self) -> list[Placed]:
        """An exact stop: the stretch comes to rest; the clock moves to its end."""
        if self.moves and len(self.moves) == 1 and self.moves[0][0].arc is None and \
                not self.emitted and not self.pending:
            # a group of one line, rest to rest: its exact stop at full limits is the
            # soonest there is (the filter's motion along the line keeps the same limits)
            placed, end, _ = self._planned_as_moves(self.moves, self.stretch_t0, True)
            if placed is not None:
                self.stretch, self.chain, self.moves, self.held = None, None, [], []
                self.clock = end
                return placed
        out = self._end_stretch()
        whole = bool(self.moves) and not self.emitted
        placed, self.pending = self.pending, []
        if whole and placed:
            # a short group, known whole: the thesis's superposition blend is sooner
            # where sharp corners dominate (it overlaps a move's stop with the next one's
            # start, where the filter stops for a kernel, and an exact arc's with its
            # neighbours'), and it is never slower than exact stops at full limits
            # (planning.blend_floor): keep the sooner
            alt, end, corners = self._planned_as_moves(self.moves, self.stretch_t0)
            if alt is not None and end < self.clock - 1e-9:
                placed, self.clock = alt, end
                self.held = []  # the look-ahead's plans did not run
                self.corners += corners
        for la in self.held:
            self._note(la)
        self.moves, self.held = [], []
        return out + placed

    def _end_stretch(self) -> list[Placed]:
        """Bring the stretch to rest: its parts (held back while the group is whole)."""
        out = self._close_chain()
        if self.stretch is None:
            return out
        parts = self.stretch.stop()
        self.clock = self.stretch.clock
        placed = self._placed(parts)
        if placed:
            last = placed[-1]
            last.committed = last.t0 + last.move.duration
        la, self.stretch = self.stretch, None
        if self.moves is not None and not self.emitted:
            self.pending += out + placed
            self.held.append(la)
            return []
        self._note(la)
        self.emitted = self.emitted or bool(out or placed)
        return out + placed

    def _release(self) -> list[Placed]:
        """The group grew too long to compare: what it held goes out as planned."""
        out, self.pending = self.pending, []
        for la in self.held:
            self._note(la)
        self.held = []
        self.emitted = self.emitted or bool(out)
        return out

    def _planned_as_moves(self, moves: list, t0: float, exact_stop: bool = False
                    ) -> tuple[Optional[list], float, list]:
        """The group's moves as rest-to-rest profiles overlapped by the superposition
        blend (as ``--blend superposition``: halved where they overlap, chunk by chunk
        never slower than exact stops, :mod:`planning.blend_floor`), or with
        ``exact_stop`` one after the other at full limits (``--blend none``):
        placements, end and the blended corners."""
        blender = floored_superposition(self.path, self.axes)
        blender.wait(t0)
        placed = []
        how = "exact" if exact_stop else "superposition"
        try:
            for move, order, tolerance, line in moves:
                placed += blender.add(rest_to_rest(move, order, self.path, self.axes), order,
                                      0.0 if exact_stop else tolerance, line, (move.kind, how))
            placed += blender.flush()
        except InfeasibleProfile:
            return None, math.inf, []
        return placed, blender.clock, blender.corners

    def wait(self, seconds: float) -> None:
        self.clock += seconds

    # ---- pieces ------------------------------------------------------------------------
    def _piece(self, piece: Piece) -> list[Placed]:
        self.pieces += 1
        placed = self._placed(self.stretch.add(piece))  # (none while the group is held)
        self.emitted = self.emitted or bool(placed)
        return placed

    def _placed(self, parts) -> list[Placed]:
        return [Placed(t0, t0 + m.span, m, m.order, int(m.lines[0]) if m.lines.size else 0,
                       ("filtered", "lookahead")) for t0, m in parts]

    def _note(self, la: LookAhead) -> None:
        if not math.isnan(la.low_speed):
            self.low_speed = min(self.low_speed, la.low_speed)
        self.max_deviation = max(self.max_deviation, la.max_deviation)

    def _exact_if_sooner(self, move: Unplanned, order: int, tolerance: float):
        """The arc planned exactly, if it runs sooner so on its own (rest to rest, a stop on each
        side) than as chords in the stretch, whose kernel averages the arc and so caps
        the speed at √(2ε/(σ²κ)) (the chords moved out by the averaging: by what is
        left of it, ``AVERAGING_LEFT``) — a small arc under a long kernel crawls."""
        g = move.arc
        stretch = self.stretch
        kernel = stretch.kernel if stretch is not None and stretch.sized else \
            kernel_for(order, STEP_ROOM * move.speed, stretch.bounding)
        var = sum(t * t for t in kernel.boxes) / 12.0
        kappa = g.sweep / g.length if g.length > 0 else 0.0
        eps = max(tolerance - min(CHORD_SHARE * tolerance, CHORD_ERROR), 0.0)
        v = min(move.speed, math.sqrt(2.0 * eps / (AVERAGING_LEFT * var * kappa))
                if kappa > 0 else math.inf)
        chords = g.length / v if v > 0 else math.inf
        try:
            exact = plan_arc(move.start, g.center, g.normal, g.sweep, move.end, order,
                             self.path, self.axes, move.speed)
        except InfeasibleProfile:
            return None
        return exact if exact.duration + kernel.length < chords else None

    def _arc(self, move: Unplanned, tolerance: float, line: int) -> list[Placed]:
        """An arc or helix as chords within ``min(CHORD_SHARE·tolerance, CHORD_ERROR)``."""
        g = move.arc
        err = min(CHORD_SHARE * tolerance, CHORD_ERROR)
        ratio = min(1.0, err / g.radius)
        step = 2.0 * math.acos(1.0 - ratio) if ratio < 1.0 else math.pi / 2
        n = max(1, math.ceil(g.sweep / min(step, math.pi / 2)))
        pts = move.point(np.linspace(0.0, g.sweep, n + 1))
        pts[0], pts[-1] = move.start, move.end
        out = []
        for a, b in zip(pts[:-1], pts[1:]):
            out += self._line(a, b, move.speed, line, max(tolerance - err, 0.0))
        return out

    def _line(self, a: np.ndarray, b: np.ndarray, speed: float, line: int, eps: float
              ) -> list[Placed]:
        """A straight piece at ``speed`` within its axes' velocities (eq. 4.1)."""
        if not np.any(np.asarray(b, float) != np.asarray(a, float)):
            return []
        return self._piece(Piece(a, b, self._line_speed(a, b, speed), line, eps))

    def _line_speed(self, a: np.ndarray, b: np.ndarray, speed: float) -> float:
        """``speed`` within the velocities of the axes a line from ``a`` to ``b`` moves
        (eq. 4.1; a line of no length: ``speed``)."""
        d = np.asarray(b, float) - np.asarray(a, float)
        norm = math.sqrt(float(d @ d))
        return min(speed, line_limits(d / norm, self.path, self.axes).v) if norm > 0 \
            else speed

    def _merge(self, move: Unplanned, tolerance: float, q: float, line: int) -> list[Placed]:
        c = self.chain
        if c is not None and (c.speed != move.speed or c.q != q or c.eps != tolerance
                              or not c.linkable(move.end)):
            out = self._close_chain()
            c = None
        else:
            out = []
        if c is None:
            self.chain = c = _Chain(np.asarray(move.start, float), move.speed, q, tolerance)
        c.add(np.asarray(move.end, float), line)
        return out

    def _close_chain(self) -> list[Placed]:
        """The buffered feeds as one line from the chain's start to its last point, its
        tolerance less how far the merged points lie from it."""
        c = self.chain
        if c is None or not c.count:
            self.chain = None
            return []
        self.chain = None
        end, line = c.end.copy(), c.line
        used = c.deviation(end, c.count - 1)
        return self._line(c.start, end, c.speed, line, max(c.eps - used, 0.0))
