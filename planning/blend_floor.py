"""Blending never slower than exact stops, whatever blend runs (pure).

A blend can lose to stopping after every move at full limits (``--blend none``): the
thesis's superposition plans every move it may overlap with half the top derivative, so
at a small tolerance, where the overlaps are short, it ran longer blended on 16 of 36
(12 random short programs, three profile orders); the polynomial blend lost on
``examples/move3d.ngc`` under jerk (5.865 s against 5.841); the look-ahead, which stops
at sharp corners for a kernel and crawls through slow zones, on 8 of 18 random programs
of 60–160 sharp moves at small tolerances (up to 54 %: 33.1 s against 21.5 s).

:class:`ExactStopFloor` runs a blender chunk by chunk and keeps, for each chunk, the
sooner of the blend and exact stops:

- the blend runs on, its output held back, for a chunk of moves (16 for the one-move
  blends, 64 for the look-ahead — there from the first moment after them that its last
  plan, checked to rest after its last piece, covers every piece, and at most 16 chunks
  or ``HELD_SECONDS`` of path time), while the exact stops of the same moves are summed:
  E, where exact stops of every move of the group so far would end (a lower bound of it
  while that is enough: the chunk's moves are planned exactly only when needed);
- a copy of the blender is brought to rest after the chunk's last move: if it rests by
  E, the held output goes out and the blend goes on (no stop is made); if not, the
  blender is put back as it was when the chunk began (a copy kept there), brought to
  rest there (the chunk before it ended by E, so it rests by then), and the chunk's
  moves run as exact stops after it — so they end by E too.

So the motion handed out would, stopped after its last move, end no later than exact
stops of the same moves: each group (moves between two stops), and so the program, takes
no longer than ``--blend none``. Where blending pays, nothing changes but the latency of
a chunk (``tests/test_floor.py``).
"""
from __future__ import annotations

import copy
from collections import deque
from typing import Any, Callable, Optional

from motion.arcs import ArcMove, plan_arc
from motion.moves import LineMove, plan_path
from motion.profiles import Limits, Profile, top_share
from planning.blend_superposition import SuperpositionBlender
from planning.placed import Placed, Replanned

CHUNK = 16  # moves, for the blends that look one move ahead: a chunk's latency, and how
# finely blend and exact stops alternate
LOOKAHEAD_CHUNK = 64  # moves, for the look-ahead (a chunk is decided where it can rest
# without a plan: right after one of its own plans)
LONGEST = 16  # chunks held at most before one is decided by planning a stop, and
HELD_SECONDS = 0.25  # path time of output held at most (a stream keeps its machine fed)


def half_move(move, order: int, path: Limits, axes: list[Limits]):
    """``move`` (planned at full limits) planned with half the top derivative of
    ``order``, as a move the superposition blend overlaps must be. A line's limits are
    eq. 4.1 of the machine's, so halving the top one is exact; an arc is planned again
    for the speed its full version cruises at (the same speed where the feed or the
    path's velocity set it, and under the centripetal cap either way; on an arc too
    short to cruise, the speed its full version reached)."""
    if isinstance(move, LineMove):
        lim = top_share(move.limits, order, 0.5)
        return LineMove(move.start, move.unit, move.length, plan_path(order, move.length, lim),
                        lim)
    if isinstance(move, ArcMove):
        return plan_arc(move.start, move.center, move.normal, move.sweep, move.end, order,
                        top_share(path, order, 0.5), [top_share(a, order, 0.5) for a in axes],
                        move.limits.v)
    return move


class ExactStopFloor:
    """A blender (add / flush / wait / clock, as :class:`SuperpositionBlender`), chunk by
    chunk never slower than exact stops. ``exact(move, order, payload)``: the move planned
    from rest to rest at full limits, and its payload; ``given(move, order, tolerance,
    payload)``: the move and payload the blender is handed (the superposition's halved)."""

    def __init__(self, inner, chunk: int, exact: Optional[Callable] = None,
                 given: Optional[Callable] = None, rest: Optional[Callable] = None,
                 copier: Optional[Callable] = None, least: Optional[Callable] = None) -> None:
        self.inner, self.chunk = inner, chunk
        # (without ``exact``/``given``: the blender is handed moves at full limits, as is)
        self.exact = exact or (lambda move, order, payload: (move, payload))
        self.given = given or (lambda move, order, tolerance, payload: (move, payload))
        # ``least(move, order)``: a lower bound of its exact stop's time, cheaper than
        # planning it (a chunk's moves are planned exactly only when the bound is not
        # enough to show the blend is sooner)
        self.least = least or (lambda move, order: self.exact(move, order, None)[0].duration)
        # ``rest(blender)``: bring it to rest without planning, if it can now (None: it
        # cannot; it is then flushed, which may plan); ``copier(blender, memo)``: what a
        # copy of it may share
        self.rest = rest or (lambda blender, now=True: blender.flush() if now else True)
        self.copier = copier or (lambda blender, memo: None)
        self.held: list[tuple] = []  # (move, order, line, payload) of the open chunk
        self.held_out: list[Placed] = []  # the blend's output for them, not handed out
        self.exact_end = inner.clock  # E: where exact stops of the group so far end, or a
        # lower bound of it (the rule holds the motion to E, so a bound is the safe side)
        self.exact_before = self.exact_end  # the same where the open chunk began
        self.chunks_exact = 0  # chunks that ran as exact stops (for inspection)
        self._mark()

    def __getattr__(self, name: str):  # (the blender's own figures: low_speed, stretch …)
        return getattr(self.__dict__["inner"], name)

    @property
    def clock(self) -> float:
        return self.inner.clock

    @property
    def streaming(self) -> bool:
        """Moves are held or a stretch is open: a starved stream should bring it to rest."""
        return bool(self.held) or getattr(self.inner, "stretch", None) is not None

    def add(self, move, order: int, tolerance: float, line: int = 0, payload: Any = None,
            **how) -> list[Placed]:
        self.held.append((move, order, line, payload))
        blended, as_given = self.given(move, order, tolerance, payload)
        self.held_out += self.inner.add(blended, order, tolerance, line, as_given, **how)
        self.exact_end += self.least(move, order)
        if len(self.held) < self.chunk:
            return []
        if not self.rest(self.inner, now=False) and len(self.held) < LONGEST * self.chunk \
                and self._held_seconds() < HELD_SECONDS:
            return []  # (wait for a moment it can rest without a plan)
        return self._decide()

    def _held_seconds(self) -> float:
        """Path time of the output held back (what the machine does not have yet)."""
        out = self.held_out
        return out[-1].committed - out[0].t0 if out else 0.0

    def flush(self) -> list[Placed]:
        """An exact stop: the open chunk decided, the motion at rest."""
        out = self._decide() + self.inner.flush()
        self.exact_end = self.exact_before = self.inner.clock  # (a new group: exact stops
        # start here too)
        self._mark()
        return out

    def wait(self, seconds: float) -> None:
        """A dwell after an exact stop."""
        self.inner.wait(seconds)
        self.exact_end = self.exact_before = self.inner.clock
        self._mark()

    # ---- a chunk's decision ------------------------------------------------------------------
    def _copy(self):
        """The blender as it is, without its (shared, inspection-only) corners."""
        inner = self.inner
        corners, inner.corners = inner.corners, deque()
        memo: dict = {}
        self.copier(inner, memo)
        try:
            return copy.deepcopy(inner, memo)
        finally:
            inner.corners = corners

    def _at_rest(self, blender) -> list[Placed]:
        """Bring ``blender`` to rest: without a plan where it can, else by flushing it
        (the same for a copy of the same state: a decision and its undoing agree)."""
        return self.rest(blender) if self.rest(blender, now=False) else blender.flush()

    def _mark(self) -> None:
        """Remember the blender where the open chunk begins (to run it as exact stops)."""
        self._at = self._copy()
        self._last_corner = self.inner.corners[-1] if self.inner.corners else None

    def _decide(self) -> list[Placed]:
        if not self.held:
            return []
        trial = self._copy()
        self._at_rest(trial)
        exact = None
        if trial.clock > self.exact_end * (1.0 + 1e-12):  # the bound is not enough: the
            # chunk's exact stops, planned
            exact = [self.exact(move, order, payload) + (order, line)
                     for move, order, line, payload in self.held]
            self.exact_end = self.exact_before + sum(m.duration for m, *_ in exact)
        if trial.clock <= self.exact_end * (1.0 + 1e-12):
            out, self.held_out, self.held = self.held_out, [], []
            self.exact_before = self.exact_end
            self._mark()
            return out
        back, back.corners = self._at, self.inner.corners
        while back.corners and back.corners[-1] is not self._last_corner:
            back.corners.pop()  # (the chunk's own corners: it did not blend)
        self.inner = back
        out = self._at_rest(back)  # (as its copy did when it was decided)
        for move, payload, order, line in exact:
            out += back.add(move, order, 0.0, line, payload)
        self.held_out, self.held = [], []
        self.exact_before = self.exact_end
        self.chunks_exact += 1
        self._mark()
        return out


def floored_superposition(path: Limits, axes: list[Limits]) -> ExactStopFloor:
    """The superposition blend over moves planned at full limits: each it may overlap
    halved (:func:`half_move`; its payload marked :class:`Replanned`, so it is sent as the
    move placed), chunk by chunk never slower than exact stops."""
    def given(move, order: int, tolerance: float, payload):
        if tolerance > 0 and isinstance(move.profile, Profile):
            return half_move(move, order, path, axes), Replanned(payload)
        return move, payload
    return ExactStopFloor(SuperpositionBlender(path, axes), CHUNK, given=given)


def floored(inner) -> ExactStopFloor:
    """A blender given moves at full limits (the polynomial blend), chunk by chunk never
    slower than exact stops."""
    return ExactStopFloor(inner, CHUNK)
