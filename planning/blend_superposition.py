"""The thesis's local blend (§4.4): overlap two moves by the largest time τ
whose corner deviation is within the tolerance and whose summed motion is within the limits.

During the overlap the position is the sum of both moves' displacements, so every
derivative of the blended motion is the sum of theirs — evaluated exactly, for lines and
arcs alike.  τ is limited to move a's deceleration and move b's acceleration: those phases
never meet inside one move, so a move overlapped at both ends holds too.

Search (bounded): the deviation δ(τ) — the closest approach of the blended path to the
corner — grows with τ; candidate overlaps on a grid fixed by the window (not by ε, so the
result grows with ε) bracket δ = ε, refined in vectorized rounds.  Then each limit in turn
(velocity, acceleration, jerk, snap) lowers τ to the largest feasible value below it: the
largest feasible grid point, refined towards the infeasible side.  The
functions of τ are not monotonic (thesis Fig. 11); the grid is what finds the feasible
stretch below a violation.  A final dense check guards the result.
"""
from __future__ import annotations

import functools
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from motion.profiles import DERIVATIVES, Limits
from planning.placed import CORNERS_KEPT, Placed

GRID = 12  # candidate overlaps across the window
WINDOW_SAMPLES = 16  # samples of the overlap per candidate (limits; plus every knot)
DEVIATION_WINDOW = 48  # samples of the overlap per candidate (position only: cheap)
REFINE_ROUNDS = 2  # rounds of 8 candidates: a bracket shrinks 64x (to window/768)
# The overlap search resolves τ to this fraction of the corner's window: where a limit
# lowers τ, its feasible stretch is found to within it (the limits are sampled, and their
# excess is not monotone in τ), so a larger ε may end up to this much below the overlap a
# smaller ε found there.  The cycle time is monotone in ε to within it (tests/test_blending).
SEARCH_RESOLUTION = 1.0 / (GRID * 8 ** REFINE_ROUNDS)
FINAL_SAMPLES = 96  # limit checks: plus every knot, and fine windows around the worst
DEVIATION_SAMPLES = 96  # the exact closest approach: then a fine window at the nearest
ROOT_MARGIN = 1e-3  # the deviation lands in [ε(1 - 2e-3), ε(1 - 1e-3)]: the margin covers
# what the sampled closest approach may miss
FAMILIES = ("velocity", "acceleration", "jerk", "snap")



@functools.lru_cache(maxsize=None)
def _grid(m: int) -> np.ndarray:
    """m evenly spaced fractions of an overlap (shared, read-only)."""
    g = np.linspace(0.0, 1.0, m)
    g.flags.writeable = False
    return g

@dataclass
class BlendResult:
    overlap: float  # s
    deviation: float  # mm, at the chosen overlap
    window: float  # the largest overlap the phases allow
    bound: str  # what set the overlap: tolerance, window, or a limit family
    trace: list[tuple[str, float]] = field(default_factory=list)
    seconds: float = 0.0  # how long the search took


def phase_times(move) -> tuple[float, float]:
    """(acceleration time, deceleration time) of a rest-to-rest profile."""
    d = move.profile.durations
    mid = len(d) // 2
    return float(np.sum(d[:mid])), float(np.sum(d[mid + 1:]))


class Corner:
    """Two consecutive moves meeting at a.end == b.start, and the machine's limits."""

    def __init__(self, a, b, path: Limits, axes: list[Limits], order: int) -> None:
        self.a, self.b = a, b
        self.order = order
        self.ta = a.duration
        self.corner = a.end - a.start  # a's displacement at its end
        self.window = min(phase_times(a)[1], phase_times(b)[0])
        # the knots that can fall inside an overlap: a's deceleration, b's acceleration
        self.knots_a = np.unique(a.profile.knots[a.profile.knots >= self.ta - self.window])
        self.knots_b = np.unique(b.profile.knots[b.profile.knots <= self.window])
        names = DERIVATIVES[:order]
        self.limits = np.array([[getattr(path, n)] + [getattr(ax, n) for ax in axes]
                                for n in names])  # (order, 4): vector, x, y, z

    def states(self, taus: np.ndarray, m: int | np.ndarray, nderiv: int) -> np.ndarray:
        """Blended displacement from the corner and derivatives: (nderiv, 3, K, M); ``m``
        samples across each overlap, or the fractions to sample at, (M,) or (K, M)."""
        x = _grid(m) if np.isscalar(m) else np.asarray(m)
        x = np.broadcast_to(x, (len(taus), x.shape[-1]))
        tb = taus[:, None] * x
        ta = self.ta - taus[:, None] + tb
        da = self.a.displacement(ta.ravel(), nderiv)
        db = self.b.displacement(tb.ravel(), nderiv)
        out = da + db
        out[0] -= self.corner[:, None]
        return out.reshape(nderiv, 3, len(taus), x.shape[-1])

    def limit_points(self, taus: np.ndarray, m: int) -> np.ndarray:
        """Where to check the limits, per overlap (K, m + knots): uniform fractions and
        every knot of both profiles inside the overlap (piecewise-polynomial peaks sit
        there or between, where the uniform samples are)."""
        safe = np.where(taus > 0, taus, 1.0)[:, None]  # an empty overlap has no knots in it
        ka = (self.knots_a[None, :] - (self.ta - taus[:, None])) / safe
        kb = self.knots_b[None, :] / safe
        uniform = np.broadcast_to(_grid(m), (len(taus), m))
        out = np.concatenate((uniform, ka, kb), axis=1)
        np.maximum(out, 0.0, out=out)
        return np.minimum(out, 1.0, out=out)

    def deviation(self, taus: np.ndarray, m: int = DEVIATION_WINDOW) -> np.ndarray:
        return _deviation(self.states(taus, m, 1))

    def precise_deviation(self, tau: float) -> float:
        """The closest approach at one overlap, refined densely around its minimum."""
        m = DEVIATION_SAMPLES
        p = self.states(np.array([tau]), m, 1)[0, :, 0, :]  # (3, m)
        k = int(np.argmin(np.einsum("im,im->m", p, p)))
        lo, hi = max(k - 2, 0) / (m - 1), min(k + 2, m - 1) / (m - 1)
        x = np.linspace(lo, hi, 129)
        tb = tau * x
        ta = self.ta - tau + tb
        q = self.a.displacement(ta, 1)[0] + self.b.displacement(tb, 1)[0]
        q -= self.corner[:, None]
        return float(np.sqrt(np.einsum("im,im->m", q, q)).min())

    def excess(self, taus: np.ndarray, m: int = WINDOW_SAMPLES, upto: int | None = None
               ) -> np.ndarray:
        """(orders, K): the worst peak/limit ratio of v, a, … (up to ``upto``) per overlap."""
        n = self.order if upto is None else upto
        return self._excess(self.states(taus, self.limit_points(taus, m), n + 1), n)

    def final_excess(self, tau: float) -> float:
        """The worst peak/limit ratio at one overlap: uniform samples, every knot of both
        profiles inside the overlap, and a fine window around each derivative's worst."""
        taus = np.array([tau])
        x = np.unique(self.limit_points(taus, FINAL_SAMPLES)[0])
        d = self.states(taus, x, self.order + 1)[1:, :, 0, :]  # (order, 3, m)
        ratio = np.maximum(np.linalg.norm(d, axis=1) / self.limits[:, :1],
                           (np.abs(d) / self.limits[:, 1:, None]).max(axis=1))  # (order, m)
        step = 2.0 / FINAL_SAMPLES
        around = np.unique(np.clip(x[ratio.argmax(axis=1)][:, None]
                                   + np.linspace(-step, step, 33)[None, :], 0, 1))
        d = self.states(taus, around, self.order + 1)[1:, :, 0, :]
        fine = np.maximum(np.linalg.norm(d, axis=1) / self.limits[:, :1],
                          (np.abs(d) / self.limits[:, 1:, None]).max(axis=1))
        return float(max(ratio.max(), fine.max()))

    def _excess(self, s: np.ndarray, n: int) -> np.ndarray:
        d = s[1:n + 1]  # (n, 3, K, m)
        mag = np.sqrt(np.einsum("rikm,rikm->rkm", d, d)).max(axis=2)  # (n, K)
        comp = np.abs(d).max(axis=3)  # (n, 3, K)
        ratio = mag / self.limits[:n, :1]
        return np.maximum(ratio, (comp / self.limits[:n, 1:, None]).max(axis=1))


def _deviation(s: np.ndarray) -> np.ndarray:
    """Closest approach to the corner of the polyline through the samples, per overlap
    (segments, not points: on a nearly straight corner the path passes between samples)."""
    p = s[0]  # (3, K, m), relative to the corner
    a, ab = p[:, :, :-1], np.diff(p, axis=2)
    den = np.einsum("ikm,ikm->km", ab, ab)
    t = np.clip(-np.einsum("ikm,ikm->km", a, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    c = a + ab * t[None]
    return np.sqrt(np.einsum("ikm,ikm->km", c, c)).min(axis=1)


def blend(a, b, tolerance: float, path: Limits, axes: list[Limits], order: int
          ) -> BlendResult:
    """The overlap for the corner between moves ``a`` and ``b`` (0: exact stop)."""
    t0 = time.perf_counter()
    result = _search(a, b, tolerance, path, axes, order)
    result.seconds = time.perf_counter() - t0
    return result


def _search(a, b, tolerance: float, path: Limits, axes: list[Limits], order: int
            ) -> BlendResult:
    if tolerance <= 0:  # (no phases needed: a point-to-point law has none)
        return BlendResult(0.0, 0.0, 0.0, "exact stop")
    c = Corner(a, b, path, axes, order)
    if c.window <= 0:
        return BlendResult(0.0, 0.0, c.window, "exact stop")
    grid = c.window * np.arange(1, GRID + 1) / GRID
    dev, ok = c.deviation(grid), c.excess(grid) <= 1.0 - 1e-9  # (K,), (order, K)
    # the tolerance: the largest overlap with δ ≤ ε
    inside = np.flatnonzero(dev <= tolerance)
    if inside.size == GRID:
        tau, bound = c.window, "window"
    else:
        lo = grid[inside[-1]] if inside.size else 0.0
        hi = grid[inside[-1] + 1] if inside.size else grid[0]
        tau = _refine(lambda t: c.deviation(t) <= tolerance, lo, hi)
        bound = "tolerance"
    known = None  # (τ, its exact deviation)
    if bound == "tolerance":  # the true closest approach must be within ε, not its estimate
        tau, d = _exact_root(c, tau, tolerance * (1 - ROOT_MARGIN))
        known = (tau, d)
    trace = [("deviation", tau)]
    # each limit in turn lowers τ to its largest feasible value below
    now = c.excess(np.array([tau]))[:, 0] if tau > 0 else np.zeros(order)
    for r, family in enumerate(FAMILIES[:order]):
        if tau <= 0:
            break  # an exact stop: nothing left to check
        if now[r] <= 1.0 - 1e-9:
            continue
        below = np.flatnonzero(ok[r] & (grid < tau))
        lo = grid[below[-1]] if below.size else 0.0
        above = grid[grid > lo]
        hi = above[0] if above.size else c.window
        # candidates fixed by the grid (not by τ), so the result grows with the tolerance
        tau = _refine(lambda t, r=r: c.excess(t, upto=r + 1)[r] <= 1.0 - 1e-9, lo, hi,
                      below_of=tau)
        trace.append((family, tau))
        bound = family
        now = c.excess(np.array([tau]))[:, 0] if tau > 0 else np.zeros(order)
    if tau > 0 and c.final_excess(tau) > 1.0 - 1e-9:
        # the dense check found a peak the search missed: down a ladder fixed by the
        # window (not by τ, so the result still grows with the tolerance)
        ladder = c.window * 0.98 ** np.arange(1, 400)
        for step in ladder[ladder < tau]:
            if c.final_excess(step) <= 1.0 - 1e-9:
                tau, bound = float(step), "limits (dense check)"
                break
        else:
            tau = 0.0
    if tau < 1e-12:
        return BlendResult(0.0, 0.0, c.window, bound, trace)
    deviation = known[1] if known and known[0] == tau else c.precise_deviation(tau)
    return BlendResult(tau, deviation, c.window, bound, trace)


def _exact_root(c: Corner, tau: float, tolerance: float) -> tuple[float, float]:
    """The overlap whose exact deviation is just within ε (to 1e-4 of ε, or the window),
    starting from the estimate ``tau``: bracket it, then regula falsi (Illinois); bounded.
    Returns (τ, its exact deviation ≤ ε)."""
    d = c.precise_deviation(tau)
    if d <= tolerance:
        lo, d_lo = tau, d
        if tolerance - d <= ROOT_MARGIN * tolerance:
            return lo, d_lo
        hi = min(c.window, tau * 1.02 * (tolerance / max(d, 1e-300)) ** 0.5)
        d_hi = c.precise_deviation(hi)
        for _ in range(8):
            if d_hi > tolerance:
                break
            if hi >= c.window:
                return hi, d_hi
            lo, d_lo = hi, d_hi
            hi = min(c.window, hi * 1.5)
            d_hi = c.precise_deviation(hi)
        else:
            return lo, d_lo
    else:
        hi, d_hi = tau, d
        lo = tau * tolerance / d
        d_lo = c.precise_deviation(lo)
        for _ in range(8):
            if d_lo <= tolerance:
                break
            hi, d_hi, lo = lo, d_lo, lo * 0.5
            d_lo = c.precise_deviation(lo)
        else:
            return 0.0, 0.0
    f_lo, f_hi = d_lo - tolerance, d_hi - tolerance
    for _ in range(12):
        if -f_lo <= ROOT_MARGIN * tolerance:
            break
        mid = lo - f_lo * (hi - lo) / (f_hi - f_lo)
        if not lo < mid < hi:
            mid = 0.5 * (lo + hi)
        d = c.precise_deviation(mid)
        if d <= tolerance:
            lo, f_lo, d_lo = mid, d - tolerance, d
            f_hi *= 0.5  # Illinois: do not let the far end stall the bracket
        else:
            hi, f_hi = mid, d - tolerance
            f_lo *= 0.5
    return lo, d_lo


def _refine(feasible, lo: float, hi: float, below_of: float = np.inf) -> float:
    """The largest candidate of [lo, hi] (and below ``below_of``) before the first
    infeasible one, ``lo`` being feasible: rounds of 8 candidates evaluated at once
    (``feasible`` takes an array).  The candidates depend on lo and hi only."""
    for _ in range(REFINE_ROUNDS):
        taus = np.linspace(lo, hi, 9)[1:]
        ok = feasible(taus) & (taus < below_of)
        if ok.all():
            return hi
        first = int(np.argmin(ok))  # the first infeasible (or too large) candidate
        lo, hi = (taus[first - 1] if first else lo), taus[first]
    return lo


@dataclass
class _Pending:
    placed: Placed
    tolerance: float  # 0 when this move may not be blended with the next


class SuperpositionBlender:
    """The thesis's blend: each move overlaps the previous one at their corner (look-ahead:
    one move)."""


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
