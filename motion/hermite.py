"""Hermite cubic trajectories (Hermite thesis; spec/MOTION.md §6), pure.

A piece is a pair of cubic Hermite polynomials x(s), t(s), s ∈ [0, 1], fixed by their
end values and end derivatives with respect to s; the motion is x against t:
ẋ = x_s/t_s and ẍ = (t_s·x_ss − t_ss·x_s)/t_s³ (eqs. 3.1–3.4).  t(s) must increase,
which for a cubic Hermite t with slopes dt₀, dt₁ over Δt needs dt₀, dt₁ ≤ 3Δt
(eqs. 3.10, 3.13).

The three-piece trajectory (lift-off, travel, set-down; at rest at both ends; ch. 4):
the end pieces have linear t(s) and x a pure cubic from rest, x = Δx₁·s³ (so ẍ = 0 where
it starts); equal mean speeds on the end pieces (4.9) and a travel mean speed K times
theirs (4.16) give Δx₁ = Δx/(1 + K·Δt₂/Δt₁ + Δt₃/Δt₁); continuity of ẋ and ẍ at the
junctions gives the travel piece's slopes dt₂₁² = (Δx₂Δt₁/Δx₁ − 3Δt₂)·Δt₁,
dx₂₁ = 3Δx₁·dt₂₁/Δt₁, and the same at its other end (4.18–4.23).  It exists for
3 ≤ K ≤ 3(3Δt₂/Δt₁ + 1).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P


class HermiteError(ValueError):
    """A Hermite trajectory that does not exist for its parameters (K, or t(s) would not
    increase)."""


def _basis(s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Cubic Hermite basis h00, h10, h01, h11 and their first and second derivatives."""
    s2, s3 = s * s, s * s * s
    h = (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2)
    d = (6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s)
    dd = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
    return h, d, dd


@dataclass(frozen=True)
class HermitePiece:
    t0: float
    t1: float
    x0: float
    x1: float
    dt0: float  # t_s at s = 0 and 1
    dt1: float
    dx0: float  # x_s at s = 0 and 1
    dx1: float

    def check(self) -> None:
        span = self.t1 - self.t0
        if not (span > 0 and 0 <= self.dt0 <= 3 * span and 0 <= self.dt1 <= 3 * span):
            raise HermiteError(f"t(s) must increase: dt {self.dt0:.6g}, {self.dt1:.6g} "
                               f"over Δt {span:.6g} (each must lie in [0, 3Δt])")

    def state(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, x, ẋ, ẍ) at parameters ``s`` (where t_s > 0)."""
        h, d, dd = _basis(np.asarray(s, dtype=float))
        tv = (self.t0, self.dt0, self.t1, self.dt1)
        xv = (self.x0, self.dx0, self.x1, self.dx1)
        t = sum(c * b for c, b in zip(tv, h))
        x = sum(c * b for c, b in zip(xv, h))
        ts, xs = sum(c * b for c, b in zip(tv, d)), sum(c * b for c, b in zip(xv, d))
        tss, xss = sum(c * b for c, b in zip(tv, dd)), sum(c * b for c, b in zip(xv, dd))
        with np.errstate(divide="ignore", invalid="ignore"):
            v = xs / ts
            a = (ts * xss - tss * xs) / ts ** 3
        return t, x, v, a


def three_piece(x_start: float, x_end: float, durations: tuple[float, float, float],
                K: float) -> list[HermitePiece]:
    """The lift-off, travel and set-down pieces from rest to rest (a transport
    trajectory: the durations given, the intermediate points from K, eq. A2.28)."""
    t1, t2, t3 = durations
    if min(durations) <= 0:
        raise HermiteError(f"piece durations must be positive, got {durations!r}")
    k_max = 3 * (3 * t2 / t1 + 1)
    if not 3 <= K <= k_max:
        raise HermiteError(f"K = {K:g} outside [3, {k_max:.6g}] for these durations")
    dx = x_end - x_start
    dx1 = dx / (1 + K * t2 / t1 + t3 / t1)
    dx3 = dx1 * t3 / t1  # equal mean speeds on the end pieces
    return _three_pieces(x_start, x_end, (dx1, dx - dx1 - dx3, dx3), durations)


def three_piece_precision(points: list[float], total: float, K: float
                          ) -> list[HermitePiece]:
    """The precision three-piece trajectory (§4.1, eq. A2.30): the four points given, the
    durations from K and the total: Δt₁ = Δt/(1 + Δx₂/(KΔx₁) + Δx₃/Δx₁), Δt₃ = Δt₁Δx₃/Δx₁
    (equal end-piece mean speeds, A2.15), Δt₂ = Δt₁Δx₂/(KΔx₁) (A2.22)."""
    if len(points) != 4 or not total > 0:
        raise HermiteError("a precision three-piece trajectory needs four points and a "
                           "positive total duration")
    dx1, dx2, dx3 = (points[i + 1] - points[i] for i in range(3))
    if not (dx1 * dx2 > 0 and dx1 * dx3 > 0):
        raise HermiteError(f"the points {points} must move one way (eq. A2.30)")
    t1 = total / (1 + dx2 / (K * dx1) + dx3 / dx1)
    durations = (t1, t1 * dx2 / (K * dx1), t1 * dx3 / dx1)
    if not 3 <= K <= 3 * (3 * durations[1] / t1 + 1):
        raise HermiteError(f"K = {K:g} below 3: t(s) would not increase")
    return _three_pieces(points[0], points[3], (dx1, dx2, dx3), durations)


def _three_pieces(x_start: float, x_end: float, dxs: tuple[float, float, float],
                  durations: tuple[float, float, float]) -> list[HermitePiece]:
    """The three pieces from their displacements and durations (eqs. A2.23–A2.26)."""
    dx1, dx2, dx3 = dxs
    t1, t2, t3 = durations
    ta = math.sqrt(max(0.0, (dx2 * t1 / dx1 - 3 * t2) * t1)) if dx1 else 0.0
    tb = math.sqrt(max(0.0, (dx2 * t3 / dx3 - 3 * t2) * t3)) if dx3 else 0.0
    xa, xb = x_start + dx1, x_end - dx3
    pieces = [HermitePiece(0.0, t1, x_start, xa, t1, t1, 0.0, 3 * dx1),
              HermitePiece(t1, t1 + t2, xa, xb, ta, tb, 3 * dx1 * ta / t1, 3 * dx3 * tb / t3),
              HermitePiece(t1 + t2, t1 + t2 + t3, xb, x_end, t3, t3, 3 * dx3, 0.0)]
    for p in pieces:
        p.check()
    return pieces


def four_piece(points: list[float], dt_mid: float) -> list[HermitePiece]:
    """The four-piece trajectory through five points (§4.2): lift-off and set-down pieces
    from rest with linear t(s) as in the three-piece one, two travel pieces of ``dt_mid``
    each; the end pieces' durations follow from continuity of ẋ and ẍ (eqs. 4.32, 4.36):
    Δt₁ = Δt₂·(3 + √(9 + 4r₁))/r₁ with r₁ = (3Δx₂ − Δx₃)/Δx₁, and likewise Δt₄.
    **Erratum:** the printed eqs. 4.35 and 4.38 for the inner slopes contradict the
    continuity conditions 4.27–4.29 they come from; the slopes here are solved from those
    conditions directly (dx₂₂ = 3Δx₂ − 2dx₂₁ − 3Δx₁Δt₂²/Δt₁², dx₃₁ = dx₂₂, and dx₃₂ from
    4.29), and every one of 4.26–4.31 then holds to rounding."""
    if len(points) != 5 or not dt_mid > 0:
        raise HermiteError("a four-piece trajectory needs five points and a positive "
                           "middle duration")
    dx = [points[i + 1] - points[i] for i in range(4)]
    r1 = (3 * dx[1] - dx[2]) / dx[0] if dx[0] else 0.0
    r4 = (3 * dx[2] - dx[1]) / dx[3] if dx[3] else 0.0
    if not (r1 > 0 and r4 > 0):
        raise HermiteError(f"no four-piece trajectory through {points}: r₁ = {r1:.6g}, "
                           f"r₄ = {r4:.6g} must be positive (eqs. 4.33, 4.37)")
    t1 = dt_mid * (3 + math.sqrt(9 + 4 * r1)) / r1
    t4 = dt_mid * (3 + math.sqrt(9 + 4 * r4)) / r4
    d21 = 3 * dx[0] * dt_mid / t1
    d22 = 3 * dx[1] - 2 * d21 - 3 * dx[0] * dt_mid ** 2 / t1 ** 2
    d31 = d22
    d32 = 3 * dx[2] + 3 * dx[1] - d21 - 4 * d22
    knots = [0.0, t1, t1 + dt_mid, t1 + 2 * dt_mid, t1 + 2 * dt_mid + t4]
    x = points
    pieces = [HermitePiece(knots[0], knots[1], x[0], x[1], t1, t1, 0.0, 3 * dx[0]),
              HermitePiece(knots[1], knots[2], x[1], x[2], dt_mid, dt_mid, d21, d22),
              HermitePiece(knots[2], knots[3], x[2], x[3], dt_mid, dt_mid, d31, d32),
              HermitePiece(knots[3], knots[4], x[3], x[4], t4, t4, 3 * dx[3], 0.0)]
    for p in pieces:
        p.check()
    return pieces


def generic(points: list[float], spans: float | list[float]) -> list[HermitePiece]:
    """The generic trajectory through n ≥ 4 points (§4.3, Table 4.1): a lift-off piece
    from rest, n − 3 travel pieces of the given ``spans`` (one duration for all, as in the
    thesis, or one each), a set-down piece; every t(s) linear, ẋ and ẍ continuous.

    The unknowns are the speeds v₂ … v_{n−1} at the inner points (a piece's end slope
    is its speed times its span); the end pieces' durations follow from the speeds where
    they join, Δt₁ = 3Δx₁/v₂, so their acceleration there is 2v₂²/(3Δx₁).  Acceleration
    continuity at the inner points is the tridiagonal system 4.42 (general spans) closed
    by those two quadratic conditions (4.45).  Solved as the thesis does: the linear
    inner equations are condensed onto (v₂, v_{n−1}), on which Newton's method runs,
    damped to keep both speeds in the direction of their end pieces."""
    n = len(points)
    if n < 4:
        raise HermiteError(f"a generic trajectory needs at least four points, got {n}")
    dx = np.diff(np.asarray(points, dtype=float))
    h = np.full(n - 3, float(spans)) if np.isscalar(spans) else np.asarray(spans, float)
    if h.shape != (n - 3,) or not np.all(h > 0):
        raise HermiteError(f"{n} points need {n - 3} positive travel spans, got {spans!r}")
    if dx[0] == 0 or dx[-1] == 0:
        raise HermiteError("the first and last pieces must move (Δx₁, Δx_n ≠ 0)")
    v = _generic_speeds(dx, h)
    t1, tn = 3 * dx[0] / v[0], 3 * dx[-1] / v[-1]
    knots = np.concatenate(([0.0, t1], t1 + np.cumsum(h)))
    knots = np.append(knots, knots[-1] + tn)
    x = [float(p) for p in points]
    pieces = [HermitePiece(0.0, t1, x[0], x[1], t1, t1, 0.0, 3 * dx[0])]
    for i, span in enumerate(h):
        pieces.append(HermitePiece(knots[i + 1], knots[i + 2], x[i + 1], x[i + 2], span,
                                   span, v[i] * span, v[i + 1] * span))
    pieces.append(HermitePiece(knots[-2], knots[-1], x[-2], x[-1], tn, tn, 3 * dx[-1], 0.0))
    for p in pieces:
        p.check()
    return pieces


def _generic_speeds(dx: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The inner points' speeds of :func:`generic` (condensation + Newton)."""
    m = len(h) + 1  # inner points
    # acceleration continuity at inner point i between travel pieces i-1 and i:
    # (−6Δx + 2v_{i−1}h + 4v_i h)/h² (end of i−1) = (6Δx − 4v_i h − 2v_{i+1} h)/h² (start of i)
    A, b = np.zeros((m, m)), np.zeros(m)
    for i in range(m):
        if i > 0:
            hl, xl = h[i - 1], dx[i]
            A[i, i - 1] += 2 / hl
            A[i, i] += 4 / hl
            b[i] += 6 * xl / hl ** 2
        if i < m - 1:
            hr, xr = h[i], dx[i + 1]
            A[i, i] += 4 / hr
            A[i, i + 1] += 2 / hr
            b[i] += 6 * xr / hr ** 2
    # rows 0 and m−1 also carry the end pieces' ±2v²/(3Δx): A v − b + q(v) = 0
    qa, qb = 2 / (3 * dx[0]), 2 / (3 * dx[-1])
    inner = slice(1, m - 1)

    def condensed(ends: np.ndarray) -> np.ndarray:
        """All speeds with the inner ones solved from the linear rows for given ends."""
        v = np.zeros(m)
        v[0], v[-1] = ends
        if m > 2:
            rhs = b[inner] - A[inner][:, [0, m - 1]] @ ends
            v[inner] = np.linalg.solve(A[inner, inner], rhs)
        return v

    def residual(ends: np.ndarray) -> np.ndarray:
        v = condensed(ends)
        r = A @ v - b
        return np.array([r[0] + qa * v[0] ** 2, r[-1] + qb * v[-1] ** 2])

    signs = np.sign([dx[0], dx[-1]])
    ends = np.array([dx[1] / h[0], dx[-2] / h[-1]])  # the neighbouring mean speeds
    ends = np.where(ends * signs > 0, ends, signs * np.abs(dx[[0, -1]]).mean())
    for _ in range(100):
        r = residual(ends)
        if np.max(np.abs(r)) <= 1e-13 * (np.max(np.abs(b)) + 1e-300):
            break
        eps = 1e-7 * np.maximum(np.abs(ends), 1e-300)
        J = np.column_stack([(residual(ends + e) - r) / e[k] for k, e in
                             enumerate(np.diag(eps))])
        try:
            step = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            raise HermiteError("no generic trajectory: its system is singular for these points "
                              "and spans") from None
        lam = 1.0
        while lam > 1e-6:
            trial = ends + lam * step
            if np.all(trial * signs > 0) and \
                    np.max(np.abs(residual(trial))) < np.max(np.abs(r)):
                break
            lam /= 2
        else:
            break
        ends = trial
    r = residual(ends)
    if not np.all(ends * signs > 0) or np.max(np.abs(r)) > 1e-9 * np.max(np.abs(b)):
        raise HermiteError("no generic trajectory through these points: the end pieces "
                           "would need a non-positive duration")
    return condensed(ends)


def retarget(pieces: list[HermitePiece], t_branch: float, x_goal: float,
             t_goal: float | None = None, approach: float | None = None
             ) -> list[HermitePiece]:
    """Adaptive re-targeting (ch. 5, Table 5.1): from the trajectory's state (x_B, ẋ_B) at
    ``t_branch``, a transition piece and an approach (set-down) piece that reach
    ``x_goal`` at rest at ``t_goal`` (default: the original end time); both t(s) linear.

    The unknowns Δx₁, Δx₂ and the transition's end slope come from position, ẋ_B, and
    ẋ, ẍ continuity with the approach piece (5.1–5.4), a linear system solved here as
    such: Δx₂ = (3Δx − ẋ_B·Δt₁)/(3(1 + Δt₁/Δt₂)²).  The acceleration at the branch,
    a₀ = (6Δx₁ − 4dx₁ − 2dx₂)/Δt₁², is a result of the formulation (5.7), not the
    original's: ẍ may step at t_B, as the thesis allows.  ``approach``: the approach
    piece's duration; by default the original's set-down piece's if it has not begun,
    else half the time left.  Where the original's remainder is one linear-t piece and
    its set-down piece, with the goal unchanged the result is that remainder exactly."""
    t_end = pieces[-1].t1
    t_goal = t_end if t_goal is None else t_goal
    left = t_goal - t_branch
    if not (pieces[0].t0 <= t_branch < t_end and left > 0):
        raise HermiteError(f"branch time {t_branch:g} must lie in the trajectory "
                           f"[{pieces[0].t0:g}, {t_end:g}) and before the goal time")
    if approach is None:
        last = pieces[-1]
        approach = last.t1 - last.t0 if t_branch < last.t0 and \
            last.t1 - last.t0 < left else left / 2
    if not 0 < approach < left:
        raise HermiteError(f"approach duration {approach:g} must lie in (0, {left:g})")
    x_b, v_b = (float(q[0]) for q in evaluate(pieces, np.array([t_branch]), 2))
    d1, d2 = left - approach, approach
    dx = x_goal - x_b
    r = d1 / d2
    dx2 = (3 * dx - v_b * d1) / (3 * (1 + r) ** 2)
    x_a = x_goal - dx2
    return [HermitePiece(t_branch, t_branch + d1, x_b, x_a, d1, d1, v_b * d1, 3 * dx2 * r),
            HermitePiece(t_branch + d1, t_goal, x_a, x_goal, d2, d2, 3 * dx2, 0.0)]


def _power(p0: float, m0: float, p1: float, m1: float) -> np.ndarray:
    """A cubic Hermite segment in the power basis of s, lowest power first."""
    return np.array([p0, m0, -3 * p0 - 2 * m0 + 3 * p1 - m1, 2 * p0 + m0 - 2 * p1 + m1])


class _TimedPiece:
    """One piece evaluated against time: s from t (t(s) increases), then the k-th time
    derivative of x as N_k(s)/t_s(s)^m_k, N₀ = x, N_{k+1} = N_k′·t_s − m_k·N_k·t_ss,
    m_{k+1} = m_k + 2 (exact polynomials; only the division is floating point)."""

    def __init__(self, p: HermitePiece, nderiv: int = 5) -> None:
        self.t0, self.t1, self.span = p.t0, p.t1, p.t1 - p.t0
        self.linear = p.dt0 == p.dt1 == self.span
        self.tp = _power(p.t0, p.dt0, p.t1, p.dt1)
        ts = P.polyder(self.tp)
        tss = P.polyder(ts)
        num, m = _power(p.x0, p.dx0, p.x1, p.dx1), 0
        self.nums, self.pows = [num], [0]
        for _ in range(nderiv - 1):
            num = P.polysub(P.polymul(P.polyder(num), ts), m * P.polymul(num, tss))
            m += 2
            self.nums.append(num)
            self.pows.append(m)
        self.ts = ts

    def s_of(self, t: np.ndarray) -> np.ndarray:
        s = np.clip((t - self.t0) / self.span, 0.0, 1.0)
        if self.linear:
            return s
        lo, hi = np.zeros_like(s), np.ones_like(s)
        for _ in range(60):  # Newton inside a shrinking bracket (t(s) is monotone)
            f = P.polyval(s, self.tp) - t
            lo, hi = np.where(f < 0, s, lo), np.where(f > 0, s, hi)
            d = P.polyval(s, self.ts)
            with np.errstate(divide="ignore", invalid="ignore"):
                nxt = s - f / d
            bad = ~((nxt > lo) & (nxt < hi))
            nxt[bad] = 0.5 * (lo[bad] + hi[bad])
            if np.all(np.abs(nxt - s) <= 4e-16):
                return nxt
            s = nxt
        return s

    def state(self, s: np.ndarray, nderiv: int) -> np.ndarray:
        ts = P.polyval(s, self.ts)
        out = np.empty((nderiv, s.size))
        with np.errstate(divide="ignore", invalid="ignore"):
            for k in range(nderiv):
                out[k] = P.polyval(s, self.nums[k]) / ts ** self.pows[k]
        return out


def evaluate(pieces: list[HermitePiece], t: np.ndarray, nderiv: int = 3,
             timed: list | None = None) -> np.ndarray:
    """x and its time derivatives (up to snap) at times ``t``: (nderiv, N); before the
    first piece the start at rest, from the last piece's end the end at rest."""
    t = np.asarray(t, dtype=float)
    timed = timed or [_TimedPiece(p, nderiv) for p in pieces]
    out = np.zeros((nderiv, t.size))
    out[0] = pieces[0].x0
    knots = np.array([p.t0 for p in pieces] + [pieces[-1].t1])
    idx = np.searchsorted(knots, t, side="right") - 1
    for i, tp in enumerate(timed):
        sel = np.flatnonzero(idx == i)
        if sel.size:
            out[:, sel] = tp.state(tp.s_of(t[sel]), nderiv)
    out[0, idx >= len(pieces)] = pieces[-1].x1
    return out


SPLIT = (1.0, 1.0, 1.0)  # lift-off, travel, set-down: equal thirds, as in H44
DEFAULT_K = 4.3  # the thesis's K of least peak acceleration for equal thirds (ex. 6.1)


@dataclass(frozen=True)
class HermiteProfile:
    """A rest-to-rest Hermite trajectory of a move's path length, against time: the
    interface of :class:`motion.profiles.Profile` the planner and executor use.  Its
    message rows are the pieces' (t0, t1, x0, x1, dt0, dt1, dx0, dx1)."""

    pieces: tuple[HermitePiece, ...]
    K: float
    bound: str

    @property
    def order(self) -> int:
        """Derivatives bounded: v, a and jerk (which steps at the junctions: snap is
        impulsive there); K = 3's acceleration steps, so only v and a."""
        return 3 if self.K > 3 else 2

    @property
    def duration(self) -> float:
        return float(self.pieces[-1].t1)

    @property
    def knots(self) -> np.ndarray:
        return np.array([p.t0 for p in self.pieces] + [self.pieces[-1].t1])

    @property
    def durations(self) -> np.ndarray:
        return np.diff(self.knots)

    @property
    def coeffs(self) -> np.ndarray:
        return np.array([[p.t0, p.t1, p.x0, p.x1, p.dt0, p.dt1, p.dx0, p.dx1]
                         for p in self.pieces])

    @property
    def periods(self) -> dict[str, float]:
        return {"K": self.K}

    @property
    def peak_velocity(self) -> float:
        dx = self.pieces[-1].x1 - self.pieces[0].x0
        return dx * _unit_peaks(self.K)[0] / self.duration

    @functools.cached_property
    def _timed(self) -> list:
        return [_TimedPiece(p) for p in self.pieces]

    def evaluate(self, t: np.ndarray, nderiv: int = 5) -> np.ndarray:
        return evaluate(list(self.pieces), t, nderiv, self._timed)

    @classmethod
    def from_rows(cls, rows, K: float, bound: str) -> "HermiteProfile":
        return cls(tuple(HermitePiece(*map(float, r)) for r in rows), K, bound)


@functools.lru_cache(maxsize=64)
def _unit_peaks(K: float) -> tuple[float, float, float]:
    """max |v|, |a|, |jerk| of the unit move (Δx 1 over T 1, :data:`SPLIT`), exact to
    ~1e-12: dense samples by s on every piece, refined around each piece's largest."""
    from scipy.optimize import minimize_scalar
    total = sum(SPLIT)
    pieces = three_piece(0.0, 1.0, tuple(d / total for d in SPLIT), K)
    best = [0.0, 0.0, 0.0]
    s = np.linspace(0.0, 1.0, 4001)
    for p in pieces:
        tp = _TimedPiece(p, 4)
        vals = np.abs(tp.state(s, 4)[1:])
        for k in range(3):
            ok = np.isfinite(vals[k])
            if not ok.any():
                continue
            i = int(np.flatnonzero(ok)[np.argmax(vals[k][ok])])
            lo, hi = s[max(i - 1, 0)], s[min(i + 1, len(s) - 1)]
            r = minimize_scalar(lambda x: -abs(tp.state(np.array([x]), 4)[k + 1][0]),
                                bounds=(lo, hi), method="bounded",
                                options={"xatol": 1e-13})
            best[k] = max(best[k], float(vals[k][i]), -float(r.fun))
    return tuple(best)


def plan_hermite3(dx: float, limits, K: float = DEFAULT_K):
    """The three-piece trajectory over ``dx`` (lift-off, travel, set-down in
    :data:`SPLIT`, travel speed K times the end pieces'), at the shortest duration
    within v̄, ā and (K > 3) j̄: v scales as Δx/T, a as Δx/T², jerk as Δx/T³."""
    from motion.profiles import InfeasibleProfile
    if not math.isfinite(dx):
        raise InfeasibleProfile(f"distance must be finite, got {dx!r}")
    k_max = 3 * (3 * SPLIT[1] / SPLIT[0] + 1)
    if not 3 <= K <= k_max:
        raise InfeasibleProfile(f"hermite3 needs 3 ≤ K ≤ {k_max:g}, got K = {K:g}")
    dist = abs(dx)
    if dist == 0:
        p = HermitePiece(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return HermiteProfile((p,), K, "distance")
    peaks = _unit_peaks(K)
    best, bound = 0.0, "distance"
    names = ("v", "a", "j")[:3 if K > 3 else 2]
    for k, name in enumerate(names, start=1):
        lim = getattr(limits, name)
        if not lim > 0:
            raise InfeasibleProfile(f"limit {name} must be positive, got {lim!r}")
        if math.isfinite(lim):
            t = (dist * peaks[k - 1] / lim) ** (1.0 / k)
            if t > best:
                best, bound = t, name
    if best == 0.0:
        raise InfeasibleProfile("hermite3 needs a finite velocity or acceleration limit")
    total = sum(SPLIT)
    pieces = three_piece(0.0, dx, tuple(best * d / total for d in SPLIT), K)
    return HermiteProfile(tuple(pieces), K, bound)


def sample(pieces: list[HermitePiece], per_piece: int = 20001
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, ẋ, ẍ) densely along every piece, exact at each sample (by parameter s; the
    points where t_s = 0 — K = 3's travel ends — are left to the neighbouring piece)."""
    out = [[], [], [], []]
    for p in pieces:
        s = np.linspace(0.0, 1.0, per_piece)
        t, x, v, a = p.state(s)
        ok = np.isfinite(v) & np.isfinite(a)
        for lst, arr in zip(out, (t, x, v, a)):
            lst.append(arr[ok])
    return tuple(np.concatenate(lst) for lst in out)


def extremes(pieces: list[HermitePiece], per_piece: int = 4001) -> dict[str, float]:
    """v_min, v_max and max |a| over the trajectory, each refined to 1e-12 in s around
    the best sample of its piece (the published tables read them off sampled curves)."""
    from scipy.optimize import minimize_scalar

    def refine(p: HermitePiece, f, s0: float, step: float) -> float:
        lo, hi = max(0.0, s0 - step), min(1.0, s0 + step)
        r = minimize_scalar(lambda s: f(p.state(np.array([s]))), bounds=(lo, hi),
                            method="bounded", options={"xatol": 1e-12})
        return float(r.fun)
    best = {"v_min": math.inf, "v_max": -math.inf, "a_max": 0.0}
    s = np.linspace(0.0, 1.0, per_piece)
    step = 2.0 / (per_piece - 1)
    for p in pieces:
        _, _, v, a = p.state(s)
        ok = np.isfinite(v) & np.isfinite(a)
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        i = idx[np.argmin(v[ok])]
        best["v_min"] = min(best["v_min"], v[i], refine(p, lambda st: st[2][0], s[i], step))
        i = idx[np.argmax(v[ok])]
        best["v_max"] = max(best["v_max"], v[i], -refine(p, lambda st: -st[2][0], s[i], step))
        i = idx[np.argmax(np.abs(a[ok]))]
        best["a_max"] = max(best["a_max"], abs(a[i]),
                            -refine(p, lambda st: -abs(st[3][0]), s[i], step))
    return best


H44 = {3: (-90.0, 180.0), 4: (-112.5, 150.0), 4.3: (-121.36, 143.32), 5: (-145.36, 213.27)}
H62 = {3: (63.16, 126.32), 4: (71.12, 100.00), 5: (80.68, 82.76), 6: (90.89, 70.59),
       7: (101.70, 72.94), 8: (113.26, 90.48)}  # spec/EXPERIMENTS.md: v_max, a_max


BASELINES = {  # (points, times, degrees): published (v, a); v is v_min (H61) or v_max (H62)
    "H61": {"4-3-4": (-86.79, 156.24), "3-5-3": (-154.88, 697.63)},
    "H62": {"4-3-4": (90.57, 89.14), "3-5-3": (99.37, 78.57)},
}
SAMPLE_DT = 0.02  # s: the grid that reproduces the thesis's baseline values exactly


def baseline_rows() -> list[dict]:
    """4-3-4 and 3-5-3: H61 (four points evenly from −200 to −350 in 3 s, 1 s each) and
    H62 (−100, −90, 90, 100 in 4.5 s, 1, 2.5, 1 s), exact and on a 20 ms grid."""
    from motion.baselines import extremes as exact, sampled_extremes, segments
    cases = {"H61": ([-200.0, -250.0, -300.0, -350.0], [1.0, 1.0, 1.0], "v_min"),
             "H62": ([-100.0, -90.0, 90.0, 100.0], [1.0, 2.5, 1.0], "v_max")}
    rows = []
    for table, (points, times, v_key) in cases.items():
        for name, (v, a) in BASELINES[table].items():
            segs = segments(points, times, (4, 3, 4) if name == "4-3-4" else (3, 5, 3))
            e, g = exact(segs, times), sampled_extremes(segs, times, SAMPLE_DT)
            rows.append({"table": table, "type": name, "v": float(e[v_key]),
                         "a_max": float(e["a_max"]), "v_20ms": g[v_key],
                         "a_max_20ms": g["a_max"], "published": [v, a]})
    return rows


PRECISION = (-132.30, 176.80)  # H61 (thesis Table 6.1): PCH-3 precision, K = 3.3
GENERIC = (76.97, 78.78)  # H62 (thesis Table 6.2): generic, six points, v_max, a_max


def formulation_rows() -> list[dict]:
    """The rows of H61 and H62 beyond the transport PCH-3: the precision PCH-3 of H61
    (−200, −250, −300, −350 in 3 s, K = 3.3: the thesis's Δt 1.30, 0.40, 1.30 s) and the
    generic trajectory of H62 (−100, −90, −30, 30, 90, 100; equal travel spans chosen so
    the whole takes 4.5 s, which the thesis's data imply but do not state)."""
    rows = []
    p = three_piece_precision([-200.0, -250.0, -300.0, -350.0], 3.0, 3.3)
    e = extremes(p)
    rows.append({"table": "H61", "type": "PCH-3 precision K = 3.3", "v": float(e["v_min"]),
                 "a_max": float(e["a_max"]), "durations": [q.t1 - q.t0 for q in p],
                 "published": list(PRECISION)})
    points = [-100.0, -90.0, -30.0, 30.0, 90.0, 100.0]
    unit = generic(points, 1.0)[-1].t1  # the total scales with the spans
    g = generic(points, 4.5 / unit)
    e = extremes(g)
    rows.append({"table": "H62", "type": "generic, 6 points", "v": float(e["v_max"]),
                 "a_max": float(e["a_max"]), "durations": [q.t1 - q.t0 for q in g],
                 "published": list(GENERIC)})
    return rows


def h53_reference() -> list[HermitePiece]:
    """H53's original trajectory (the thesis's Fig. 5.5 is not tabulated): −100 → 100 in
    4.5 s through −90 and 90 as a generic trajectory, so t_B = 2 s lies in its one linear
    travel piece (0.9 … 3.6 s)."""
    unit = generic([-100.0, -90.0, 90.0, 100.0], 1.0)[-1].t1
    return generic([-100.0, -90.0, 90.0, 100.0], 4.5 / unit)


def retarget_rows(t_branch: float = 2.0) -> list[dict]:
    """H53: from t_B = 2 s the goal 100 becomes −100 (and, as a check, stays 100), the
    end time kept: where the new trajectory ends, its state there, the position and
    velocity steps at t_B, and (same goal) its largest difference from the original."""
    ref = h53_reference()
    rows = []
    t_end = ref[-1].t1
    for goal in (-100.0, 100.0):
        new = retarget(ref, t_branch, goal)
        end = evaluate(new, np.array([new[-1].t1 - 1e-12 * t_end, new[-1].t1]), 3)
        before = evaluate(ref, np.array([t_branch]), 3)[:, 0]
        after = new[0]
        a0 = (6 * (after.x1 - after.x0) - 4 * after.dx0 - 2 * after.dx1) / (
            after.t1 - after.t0) ** 2
        t = np.linspace(t_branch, t_end, 4001)
        diff = np.abs(evaluate(new, t, 3) - evaluate(ref, t, 3)).max(axis=1)
        rows.append({"goal": goal, "t_end": new[-1].t1, "x_end": float(end[0, -1]),
                     "v_end": float(end[1, 0]), "a_end": float(end[2, 0]),
                     "x_step": float(after.x0 - before[0]),
                     "v_step": float(after.dx0 / (after.t1 - after.t0) - before[1]),
                     "a_branch": [float(before[2]), a0],
                     "max_diff_from_original": diff.tolist()})
    return rows


def tables() -> dict:
    """H44 (x −200 → −350, Δt 1, 1, 1) and H62 (−100 → 100 in 4.5 s: Δt 1, 2.5, 1, the
    split under which the published K = 3 row is the constant-speed travel it must be),
    and the baselines of H61 and H62."""
    out = {"H44": [], "H62": [], "baselines": baseline_rows(), "PCH-4": [],
           "formulations": formulation_rows(), "H53": retarget_rows()}
    for table, points, dt, key, pub in (
            ("H61", [-200.0, -237.5, -275.0, -312.5, -350.0], 0.329, "v_min",
             (-121.37, 159.64)),
            ("H62", [-100.0, -90.0, 0.0, 90.0, 100.0], 1.35, "v_max", (83.33, 74.07))):
        pieces = four_piece(points, dt)
        e = extremes(pieces)
        out["PCH-4"].append({"table": table, "v": float(e[key]), "a_max": float(e["a_max"]),
                             "duration": pieces[-1].t1, "published": list(pub)})
    for K, (v, a) in H44.items():
        e = extremes(three_piece(-200.0, -350.0, (1.0, 1.0, 1.0), K))
        out["H44"].append({"K": K, "v_min": float(e["v_min"]), "a_max": float(e["a_max"]),
                           "published": [v, a]})
    for K, (v, a) in H62.items():
        e = extremes(three_piece(-100.0, 100.0, (1.0, 2.5, 1.0), K))
        out["H62"].append({"K": K, "v_max": float(e["v_max"]), "a_max": float(e["a_max"]),
                           "published": [v, a]})
    return out
