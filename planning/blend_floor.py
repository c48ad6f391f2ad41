"""The one-move blends never slower than exact stops (pure).

A blend can lose to stopping after every move at full limits (``--blend none``): the
thesis's superposition plans every move it may overlap with half the top derivative, so
at a small tolerance, where the overlaps are short, it ran longer blended on 16 of 36
(12 random short programs, three profile orders) (the polynomial blend lost on ``examples/move3d.ngc`` under jerk:
5.865 s against 5.841).

:class:`ExactStopFloor` runs such a blender chunk by chunk and keeps, for each chunk, the
sooner of the blend and exact stops:

- the blend runs on, its output held back, for up to ``chunk`` moves (or to the next
  stop, whichever comes first), while the exact stops of the same moves are summed: E,
  where exact stops of every move of the group so far would end;
- the blender is copied and the copy brought to rest after the chunk's last move: if it
  rests by E, the held output goes out and the blend goes on (no stop is made); if not,
  the blender is put back as it was when the chunk began (a copy kept there), brought to
  rest there (the chunk before it ended by E, so it rests by then), and the chunk's moves
  run as exact stops after it — so they end by E too.

So the motion handed out would, stopped after its last move, end no later than exact
stops of the same moves: each group (moves between two stops), and so the program, takes
no longer than ``--blend none``. Where blending pays, nothing changes but the latency of
a chunk (``tests/test_floor.py``). The look-ahead (:mod:`planning.blend_lookahead`) takes
the sooner of itself and this floored superposition for a group of up to 64 moves; a
longer stretch is not floored (docs/lookahead.md says why and what it costs).
"""
from __future__ import annotations

import copy
from collections import deque
from typing import Any, Callable

from motion.arcs import ArcMove, plan_arc
from motion.moves import LineMove, plan_path
from motion.profiles import Limits, Profile, top_share
from planning.blend_superposition import SuperpositionBlender
from planning.placed import Placed, Replanned

CHUNK = 16  # moves, for the blends that look one move ahead: a chunk's latency, and how
# finely blend and exact stops alternate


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

    def __init__(self, inner, exact: Callable, given: Callable, chunk: int) -> None:
        self.inner = inner
        self.exact, self.given, self.chunk = exact, given, chunk
        self.held: list[tuple] = []  # (exact move, order, line, payload) of the open chunk
        self.held_out: list[Placed] = []  # the blend's output for them, not handed out
        self.exact_end = inner.clock  # E: where exact stops of the group so far end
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
        exact, exact_payload = self.exact(move, order, payload)
        self.held.append((exact, order, line, exact_payload))
        blended, as_given = self.given(move, order, tolerance, payload)
        self.held_out += self.inner.add(blended, order, tolerance, line, as_given, **how)
        self.exact_end += exact.duration
        return self._decide() if len(self.held) >= self.chunk else []

    def flush(self) -> list[Placed]:
        """An exact stop: the open chunk decided, the motion at rest."""
        out = self._decide() + self.inner.flush()
        self.exact_end = self.inner.clock  # (a new group: exact stops start here too)
        self._mark()
        return out

    def wait(self, seconds: float) -> None:
        """A dwell after an exact stop."""
        self.inner.wait(seconds)
        self.exact_end = self.inner.clock
        self._mark()

    # ---- a chunk's decision ------------------------------------------------------------------
    def _copy(self):
        """The blender as it is, without its (shared, inspection-only) corners."""
        inner = self.inner
        corners, inner.corners = inner.corners, deque()
        try:
            return copy.deepcopy(inner)
        finally:
            inner.corners = corners

    def _mark(self) -> None:
        """Remember the blender where the open chunk begins (to run it as exact stops)."""
        self._at = self._copy()
        self._last_corner = self.inner.corners[-1] if self.inner.corners else None

    def _decide(self) -> list[Placed]:
        if not self.held:
            return []
        trial = self._copy()
        trial.flush()
        if trial.clock <= self.exact_end * (1.0 + 1e-12):
            out, self.held_out, self.held = self.held_out, [], []
            self._mark()
            return out
        back, back.corners = self._at, self.inner.corners
        while back.corners and back.corners[-1] is not self._last_corner:
            back.corners.pop()  # (the chunk's own corners: it did not blend)
        self.inner = back
        out = back.flush()
        for exact, order, line, payload in self.held:
            out += back.add(exact, order, 0.0, line, payload)
        self.held_out, self.held = [], []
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
    return ExactStopFloor(SuperpositionBlender(path, axes),
                          lambda move, order, payload: (move, payload), given, CHUNK)


def floored(inner) -> ExactStopFloor:
    """A blender given moves at full limits (the polynomial blend), chunk by chunk never
    slower than exact stops."""
    return ExactStopFloor(inner, lambda move, order, payload: (move, payload),
                          lambda move, order, tolerance, payload: (move, payload), CHUNK)
