"""A timed trajectory: moves placed on one clock and evaluated by superposition.

Every move contributes its displacement D_k(t - t0_k), which is zero before it starts and
its full length after it ends.  Exact stop places each move after the previous one;
blending (later) only starts a move earlier, so one evaluator serves both, exactly at any
time, independent of the sample rate.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np


class Move(Protocol):
    duration: float
    start: np.ndarray

    @property
    def end(self) -> np.ndarray: ...

    def displacement(self, tau: np.ndarray, nderiv: int = 5) -> np.ndarray: ...


@dataclass(frozen=True)
class TimedMove:
    t0: float
    move: Move
    line: int = 0

    @property
    def t1(self) -> float:
        return self.t0 + self.move.duration


def line_at(pieces: Sequence[TimedMove], t0s: Sequence[float], t: float) -> int:
    """The program line at path time ``t``: the last piece started by then (of a
    look-ahead part, its pulse's line); 0 before the first."""
    i = bisect.bisect_right(t0s, t) - 1
    if i < 0:
        return 0
    move = pieces[i].move
    if hasattr(move, "line_at"):  # a look-ahead part: many lines, one per pulse
        return move.line_at(t - t0s[i])
    return pieces[i].line


class Trajectory:
    """Moves appended in time order; finished moves fold into a base offset."""

    def __init__(self, origin: np.ndarray) -> None:
        self.base = np.asarray(origin, dtype=float).copy()
        self.active: list[TimedMove] = []
        self.end_time = 0.0

    @classmethod
    def from_pieces(cls, origin: np.ndarray, pieces: list[TimedMove], tau: float
                    ) -> "Trajectory":
        """``pieces`` from ``origin``, to evaluate from time ``tau`` on (those ended by
        then folded into the base): production rewound after a cut."""
        tr = cls(origin)
        for p in pieces:
            if p.t1 <= tau:
                tr.base += p.move.end - p.move.start
            else:
                tr.append(p)
        return tr

    def append(self, piece: TimedMove) -> None:
        self.active.append(piece)
        self.end_time = max(self.end_time, piece.t1)

    def hold_until(self, t: float) -> None:
        """The machine stays where it is until ``t`` (a dwell)."""
        self.end_time = max(self.end_time, t)

    def replace(self, t: float, position: np.ndarray, pieces: list[TimedMove]) -> None:
        """From ``t`` on, ``pieces`` are the motion, the machine being at ``position`` at
        ``t`` (a jog re-planned: :mod:`motion.jog`); evaluate only at times ≥ ``t`` after."""
        self.active = list(pieces)
        self.base = np.zeros(3)
        self.base = np.asarray(position, dtype=float) - self.position_at(t)
        self.end_time = max([t] + [p.t1 for p in pieces])

    def position_at(self, t: float) -> np.ndarray:
        """The position at ``t`` (≥ the last evaluated time), without retiring anything."""
        out = self.base.copy()
        for p in self.active:
            out += p.move.displacement(np.array([min(t - p.t0, p.move.duration)]), 1)[0, :, 0]
        return out

    def evaluate(self, t: np.ndarray, nderiv: int = 5) -> np.ndarray:
        """Position and derivatives at increasing times ``t``: shape (nderiv, 3, N).

        Moves that end before ``t[0]`` are retired into the base offset, so callers must
        evaluate forward in time (as the executor does).
        """
        t = np.asarray(t, dtype=float)
        self._retire(float(t[0]) if t.size else 0.0)
        out = np.zeros((nderiv, 3, t.size))
        out[0] += self.base[:, None]
        for piece in self.active:
            if piece.t0 > t[-1]:  # (at its t0 a move may already have speed)
                continue
            # only the samples from its start to just past its end are evaluated: before
            # t0 a move adds nothing (as the skip above has it), and once t − t0 ≥ its
            # duration it adds its offset, the same number at every later sample
            lo = int(np.searchsorted(t, piece.t0, side="left"))
            stop = min(t.size, int(np.searchsorted(t, piece.t1, side="left")) + 2)
            span = t[lo:stop]
            part = piece.move.displacement(span - piece.t0, nderiv)
            # a move hands over at its end time, the very float the next one starts at:
            # from there on it adds its offset and no motion (t − t0 may round past T)
            part[1:, :, span >= piece.t1] = 0.0
            out[:, :, lo:stop] += part
            if stop < t.size:  # (the last sample evaluated is a period past t1)
                out[0, :, stop:] += part[0, :, -1:]
        return out

    def _retire(self, t: float) -> None:
        keep = []
        for piece in self.active:
            if piece.t1 <= t:
                self.base += piece.move.end - piece.move.start
            else:
                keep.append(piece)
        self.active = keep


class Sampling:
    """Exact samples at ``rate`` (times k/rate from 0) of moves that arrive in time
    order, in chunks of ``CHUNK`` samples or ``SPAN`` seconds, the fewer: a chunk is
    evaluated once a move has arrived that starts after its last sample (no later move
    can reach it), so memory is the moves a chunk spans, not the program's, and the
    samples do not depend on how the moves were delivered (a whole plan and a stream
    give the same numbers)."""

    CHUNK = 65536
    SPAN = 8.0  # s: the moves a chunk spans are held (65,536 samples at 100 Hz are 11 min
    # of motion, thousands of moves and 80 MB; at 10 Hz, hours)

    def __init__(self, origin: np.ndarray, rate: float) -> None:
        if not rate > 0:
            raise ValueError(f"sample rate must be positive, not {rate!r}")
        self.rate = float(rate)
        self.size = max(1, min(self.CHUNK, int(self.SPAN * self.rate)))  # samples a chunk
        self.traj = Trajectory(origin)
        self.next = 0  # index of the first sample not yet evaluated
        self.frontier = -np.inf  # the latest start so far

    def add(self, piece: TimedMove) -> list[tuple[np.ndarray, np.ndarray]]:
        """Take the next move; return the chunks (times, (5, 3, N) states) now final."""
        if piece.t0 < self.frontier:
            raise ValueError(f"a move at t = {piece.t0!r} s arrived after one at "
                             f"{self.frontier!r} s: moves must come in time order")
        self.frontier = piece.t0
        out = []
        while (self.next + self.size - 1) / self.rate < piece.t0:
            out.append(self._chunk(self.next + self.size))
        self.traj.append(piece)
        return out

    def finish(self, end_time: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """The remaining chunks, up to the last sample at or before ``end_time``."""
        n = int(np.floor(end_time * self.rate + 1e-9)) + 1
        out = []
        while self.next < n:
            out.append(self._chunk(min(self.next + self.size, n)))
        return out

    def _chunk(self, stop: int) -> tuple[np.ndarray, np.ndarray]:
        t = np.arange(self.next, stop) / self.rate
        self.next = stop
        return t, self.traj.evaluate(t)


def positions(pieces: list[TimedMove], origin: np.ndarray, t: np.ndarray,
              chunk: int = 2048) -> np.ndarray:
    """Positions (N, 3) at increasing times ``t`` of the moves ``pieces`` from ``origin``,
    on a trajectory of their own (evaluation retires moves, so it goes forward once)."""
    traj = Trajectory(origin)
    for p in pieces:
        traj.append(p)
    out = np.zeros((len(t), 3))
    for lo in range(0, len(t), chunk):
        out[lo:lo + chunk] = traj.evaluate(t[lo:lo + chunk], nderiv=1)[0].T
    return out
