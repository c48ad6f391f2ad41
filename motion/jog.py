"""Jogging (pure): re-plan a jog from the motion under way, never stopping in between.

A jog is a straight line from where the machine stands to a target — the travel's end
for a continuous jog, the point an increment or a target names otherwise — planned like
any programmed line (rest to rest, every limit of the profile's order).  A new jog
command during a jog re-plans *from the current state* in two superposed parts:

1. the motion under way is brought to rest *along its own path*: it is run on a clock
   whose rate ramps from 1 to 0 (the same exact 9th-order ramp as a hold,
   :mod:`motion.timescale`), the shortest ramp on the ladder that keeps the limits —
   :class:`Warped`;
2. the new line starts from where that ramp ends, superposed on it from the earliest
   time (on a grid of the ramp) at which the sum still keeps every axis and path limit,
   sampled at every control period.  With no overlap (the line starts once the ramp has
   ended) the sum is the two parts one after the other, so a start time always exists.

The sum starts with all the derivatives the machine has (the ramp is 1 with zero
derivatives at its start), so position, v, a, j and snap stay continuous; a jog in the
same direction carries speed through, a reversal passes through zero speed once only.
Releasing a continuous jog is part 1 alone.  Times are path times of the jog's job
(its clock runs at rate 1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motion.moves import plan_line
from motion.profiles import Limits, Profile
from motion.timescale import Segment, compose, excess, fit_ramp
from motion.trajectory import TimedMove

AXES = ("x", "y", "z")
OVERLAP_STEPS = 16  # candidate start times of the new line, across the overlap
FLOW = 0.25  # a re-plan "keeps moving" above this fraction of the speed
REFINE = 8  # bisections after the grid: the start within 1/4096 of the overlap


def evaluate_pieces(pieces: list[TimedMove], t: np.ndarray, nderiv: int = 5) -> np.ndarray:
    """Σ displacement of ``pieces`` at any times ``t`` (stateless): (nderiv, 3, N).  A
    move is defined before its start too (a line: at rest; a :class:`Warped`: the
    motion it wraps, unchanged), as :class:`motion.trajectory.Trajectory` needs."""
    t = np.asarray(t, dtype=float)
    out = np.zeros((nderiv, 3, t.size))
    for p in pieces:
        part = p.move.displacement(t - p.t0, nderiv)
        part[1:, :, t >= p.t1] = 0.0
        out += part
    return out


@dataclass(frozen=True)
class Warped:
    """The motion of ``pieces`` (times in job time) from ``seg.t0`` on a clock that ramps
    from rate 1 to 0 over ``seg.T``: it comes to rest on its own path.  A move in local
    time ``u = t − seg.t0`` (it is placed at ``seg.t0``); before it (u < 0) the clock
    runs at rate 1, so it is the wrapped motion itself — a re-plan can be placed ahead
    of production and the periods before it still come out as they were."""

    pieces: tuple[TimedMove, ...]
    seg: Segment
    start: np.ndarray  # the position at seg.t0 (absolute)
    offset: np.ndarray  # Σ displacement of ``pieces`` at seg.t0

    @property
    def duration(self) -> float:
        return self.seg.T

    @property
    def end(self) -> np.ndarray:
        tau = np.array([self.seg.tau_end()])
        return self.start + evaluate_pieces(list(self.pieces), tau, 1)[0, :, 0] - self.offset

    def displacement(self, u: np.ndarray, nderiv: int = 5) -> np.ndarray:
        t = self.seg.t0 + np.minimum(np.asarray(u, dtype=float), self.seg.T)
        d = self.seg.at(t)
        X = evaluate_pieces(list(self.pieces), d[0], 5)
        X[0] -= self.offset[:, None]
        out = compose(X, d)[:nderiv]
        out[1:, :, np.asarray(u) >= self.seg.T] = 0.0
        return out


@dataclass(frozen=True)
class JogLimits:
    """What a jog plan keeps: the profile order, the path and per-axis limits (as
    :class:`Limits` for planning and as arrays for checking), the control period."""

    order: int | str
    path: Limits
    axes: list[Limits]
    period_s: float  # the control period
    travel: list[tuple[float, float]] | None = None  # soft limits: the sum stays inside

    @property
    def axis_array(self) -> np.ndarray:
        return np.array([a.as_tuple() for a in self.axes]).T  # (4, 3)

    @property
    def path_array(self) -> np.ndarray:
        return np.array(self.path.as_tuple())

    @property
    def checked_order(self) -> int:
        from motion.families import order_of
        return self.order if isinstance(self.order, int) else order_of(self.order)


def stop_along(pieces: list[TimedMove], here: np.ndarray, t: float, lim: JogLimits
               ) -> Warped | None:
    """The motion of ``pieces`` (all the trajectory's: the warp must reproduce it before
    ``t`` too) from ``t`` brought to rest on its path, the shortest ramp that keeps the
    limits (None: nothing moves after ``t``, or no ramp on the ladder fits — then the
    motion runs out as planned: each line ends at rest by itself)."""
    if not any(p.t1 > t for p in pieces):
        return None
    T = fit_ramp(lambda tau: evaluate_pieces(pieces, tau), t, t, 1.0, 0.0, lim.period_s,
                 lim.axis_array, lim.path_array, lim.checked_order)
    if T is None:
        return None
    offset = evaluate_pieces(pieces, np.array([t]), 1)[0, :, 0]
    return Warped(tuple(pieces), Segment(t, t, 1.0, 0.0, T), np.asarray(here, float), offset)


def redirect(pieces: list[TimedMove], here: np.ndarray, t: float,
             target: np.ndarray | None, speed: float, lim: JogLimits
             ) -> list[TimedMove] | None:
    """The jog's moves, replacing ``pieces`` (every move of the trajectory) from ``t`` on,
    ``here`` being the position at ``t``: with no ``target`` their motion brought to
    rest along its path; else the earlier finishing of two plans: (a) that stop with the
    line to ``target`` superposed on it, (b) the motion left as planned with the line
    from its end superposed (a jog further on in the same direction: the new line takes
    over the old one's deceleration) — preferring one that keeps moving (:func:`_flows`):
    a jog re-targeted mid-move continues into the new motion without stopping.

    Where no ramp brings the motion to rest from ``t``, a move that has not begun by
    ``t`` is dropped (a continuous jog re-planned from rest at ``t`` began there: kept,
    a stop at that same ``t`` ran on to the end of the travel); one in its deceleration
    runs out (its own stop is the soonest); a stop of one not yet decelerating is None:
    no stop from ``t`` — plan it from later."""
    here = np.asarray(here, dtype=float)
    warped = stop_along(pieces, here, t, lim)
    stopped = [TimedMove(t, warped)] if warped is not None else \
        [p for p in pieces if p.t0 < t]
    if target is None:
        if warped is None and any(t < p.t1 - _deceleration(p.move) - 1e-12 for p in stopped):
            return None
        return stopped
    plans = [_then(stopped, here, t, np.asarray(target, float), speed, lim)]
    if warped is not None:
        plans.append(_then(list(pieces), here, t, np.asarray(target, float), speed, lim))
    return min(plans, key=lambda ps: (not _flows(ps, t, speed, lim), max(p.t1 for p in ps)))


def _deceleration(move) -> float:
    """How long a rest-to-rest move's last phase (its deceleration) lasts (a warped one
    is a stop: all of it)."""
    if not hasattr(move, "profile"):
        return move.duration
    d = move.profile.durations
    return float(np.sum(d[len(d) // 2 + 1:]))


def _flows(plan: list[TimedMove], t: float, speed: float, lim: JogLimits) -> bool:
    """Whether ``plan`` keeps moving from ``t`` until its new line decelerates: its
    speed never falls below ``FLOW`` of the lower of the speed at ``t`` and the new
    line's (a reversal cannot flow; a turn through a corner of the travel may not)."""
    line = plan[-1]
    until = line.t1 - _rise_time(line.move, lim.period_s)
    grid = np.arange(t, until, 8 * lim.period_s)
    if grid.size < 2:
        return False
    v = np.linalg.norm(evaluate_pieces(plan, grid, 2)[1], axis=0)
    return bool(v.min() >= FLOW * min(v[0], speed))


def _then(before: list[TimedMove], here: np.ndarray, t: float, target: np.ndarray,
          speed: float, lim: JogLimits) -> list[TimedMove]:
    """``before`` and a line from where it ends to ``target``, superposed as early as
    the limits allow."""
    end = max([t] + [p.t1 for p in before])
    ends = evaluate_pieces(before, np.array([t, end]), 1)[0]
    rest = here + ends[:, 1] - ends[:, 0]
    if np.linalg.norm(target - rest) < 1e-9:
        return before
    line = plan_line(rest, target, lim.order, lim.path, lim.axes, speed)
    return before + [TimedMove(_earliest_start(before, here, line, t, end, lim), line)]


def _earliest_start(before: list[TimedMove], here: np.ndarray, line, t: float,
                    end: float, lim: JogLimits) -> float:
    """The earliest start of ``line`` in [t, end] (found on a grid, then refined by
    bisection) at which its sum with ``before`` keeps every limit at every control
    period of the overlap and stays in the travel (a superposed path can leave the hull
    of its lines); at ``end`` (no overlap) it always does."""
    if end <= t:
        return t

    def fits(t_b: float) -> bool:
        grid = t_b + lim.period_s * np.arange(int(math.ceil((end - t_b) / lim.period_s)) + 1)
        state = evaluate_pieces(before + [TimedMove(t_b, line)], grid)
        if excess(state, lim.axis_array, lim.path_array, lim.checked_order) > 1 + 1e-6:
            return False
        if lim.travel is None:
            return True
        at_t = evaluate_pieces(before, np.array([t]), 1)[0, :, 0]
        pos = state[0] + (here - at_t)[:, None]
        lo, hi = np.array(lim.travel).T
        return bool((pos >= lo[:, None] - 1e-9).all() and (pos <= hi[:, None] + 1e-9).all())

    # a grid, and the times at which the line's acceleration ends as a piece before it
    # ends (feasibility is not monotone: a line taking over a deceleration of the same
    # shape fits exactly there and barely anywhere near it)
    rise = _rise_time(line, lim.period_s)
    grid = sorted({t + (end - t) * k / OVERLAP_STEPS for k in range(OVERLAP_STEPS + 1)}
                  | {p.t1 - rise for p in before if t < p.t1 - rise < end})
    k = next((k for k, t_b in enumerate(grid) if t_b >= end or fits(t_b)))
    if k == 0:
        return t
    lo, hi = grid[k - 1], grid[k]  # lo fails, hi fits
    for _ in range(REFINE):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return hi


def _rise_time(line, period_s: float) -> float:
    """When ``line`` first reaches its top speed (the end of its acceleration): exact
    from the phases of a limit-based profile, sampled for the other families."""
    prof = line.profile
    if isinstance(prof, Profile) and len(prof.durations) % 2 == 1:
        return float(prof.knots[len(prof.durations) // 2])
    u = period_s * np.arange(int(math.ceil(line.duration / period_s)) + 1)
    v = np.linalg.norm(line.displacement(u, 2)[1], axis=0)
    return float(u[int(np.argmax(v >= v.max() * (1 - 1e-9)))])


# ---- where a jog goes ----------------------------------------------------------------
def travel_end(here: np.ndarray, direction: np.ndarray,
               travel: list[tuple[float, float]]) -> np.ndarray:
    """Where a ray from ``here`` along ``direction`` leaves the travel box (a continuous
    jog runs to there and stops at rest exactly on the soft limit)."""
    here = np.asarray(here, dtype=float)
    d = np.asarray(direction, dtype=float)
    n = np.linalg.norm(d)
    if n == 0:
        return here.copy()
    d = d / n
    reach = math.inf
    for i, (lo, hi) in enumerate(travel):
        if d[i] > 0:
            reach = min(reach, (hi - here[i]) / d[i])
        elif d[i] < 0:
            reach = min(reach, (lo - here[i]) / d[i])
    return here + d * max(0.0, reach)


def clip_to_travel(target: np.ndarray, travel: list[tuple[float, float]] | None
                   ) -> tuple[np.ndarray, str | None]:
    """``target`` inside the travel, and which axes were clipped (None: none)."""
    target = np.asarray(target, dtype=float)
    if travel is None:
        return target, None
    lo = np.array([a for a, _ in travel])
    hi = np.array([b for _, b in travel])
    clipped = np.clip(target, lo, hi)
    names = [AXES[i] for i in range(3) if clipped[i] != target[i]]
    return clipped, (", ".join(names) if names else None)
