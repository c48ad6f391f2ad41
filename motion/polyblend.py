"""Polynomial corner blends (polynomial-blends paper; spec/MOTION.md §5), pure.

At a corner C between two lines (unit directions u1 in, u2 out) the path leaves the first
line at P_a = C − L·u1 and rejoins the second at P_b = C + L·u2 along a polynomial
p(σ), σ = t/T ∈ [0, 1], with the lines' direction and the blend speed at both ends and
zero acceleration and jerk there (8 conditions per axis: degree 7).  The end derivatives
are p′(0) = 2L·u1 and p′(1) = 2L·u2 — the parameterisation that is uniform when the
lines are collinear — so the speed at both ends is v_b = 2L/T.  The 8th-order variant
adds the paper's proximity condition: the curve passes at distance d from C on the
bisector (and the bisector point is moved until the curve's closest approach is d).

Time enters only through T: the k-th time derivative is p⁽ᵏ⁾(σ)/Tᵏ, so the smallest T
that keeps |v|, |a|, |j|, |snap| (vector and per axis) within the limits follows from the
exact maxima of the polynomials' magnitudes (roots of their derivatives), and any longer
T (a lower v_b) stays within them.  The blend is an exact polynomial in time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
from numpy.polynomial import polynomial as P

from motion.profiles import N_DERIVS, Limits



def _conditions(degree: int, proximity: bool) -> list[list[Fraction]]:
    """Rows: the functionals (p, p′, p″, p‴ at 0 and at 1, p(½)) on the monomials."""
    n = degree + 1
    rows = []
    for at in (Fraction(0), Fraction(1)):
        for k in range(4):
            rows.append([Fraction(math.factorial(m), math.factorial(m - k)) * at ** (m - k)
                         if m >= k else Fraction(0) for m in range(n)])
    if proximity:
        rows.append([Fraction(1, 2) ** m for m in range(n)])
    return rows


def _inverse(rows: list[list[Fraction]]) -> np.ndarray:
    """The exact inverse (Gauss-Jordan in rationals), rounded once to floats, so the
    end conditions hold to the last bits."""
    n = len(rows)
    a = [list(r) + [Fraction(int(i == j)) for j in range(n)] for i, r in enumerate(rows)]
    for c in range(n):
        piv = next(r for r in range(c, n) if a[r][c] != 0)
        a[c], a[piv] = a[piv], a[c]
        inv = 1 / a[c][c]
        a[c] = [x * inv for x in a[c]]
        for r in range(n):
            if r != c and a[r][c] != 0:
                f = a[r][c]
                a[r] = [x - f * y for x, y in zip(a[r], a[c])]
    return np.array([[float(x) for x in r[n:]] for r in a])


_SYSTEMS = {(7, False): _inverse(_conditions(7, False)),
            (8, True): _inverse(_conditions(8, True))}


def blend_polynomial(L: float, u1: np.ndarray, u2: np.ndarray,
                     through: np.ndarray | None = None, k: float = 2.0) -> np.ndarray:
    """Coefficients (3, degree+1), lowest power first, of the displacement from P_a, with
    end derivatives k·L·u; ``through``: the point (relative to P_a) the 8th-order curve
    passes at σ = ½."""
    d = L * (u1 + u2)  # P_b − P_a
    rhs = [np.zeros(3), k * L * u1, np.zeros(3), np.zeros(3),
           d, k * L * u2, np.zeros(3), np.zeros(3)]
    key = (7, False)
    if through is not None:
        rhs.append(np.asarray(through, float))
        key = (8, True)
    return (_SYSTEMS[key] @ np.array(rhs)).T


def _extreme_norm(coeffs: np.ndarray, largest: bool) -> tuple[float, float]:
    """(value, σ) of the max (or min) over σ ∈ [0, 1] of |p(σ)| for p (D, m)."""
    q = np.zeros(1)
    for row in coeffs:
        q = P.polyadd(q, P.polymul(row, row))
    cand = [0.0, 1.0]
    dq = P.polyder(q)
    scale = float(np.abs(dq).max()) if len(dq) else 0.0
    n = len(dq)
    while n > 1 and abs(dq[n - 1]) <= 1e-13 * scale:  # rounding, not a real top term
        n -= 1
    if n > 1:
        r = np.roots(dq[:n][::-1])
        cand += [float(x.real) for x in r if abs(x.imag) < 1e-7 and 0.0 < x.real < 1.0]
    vals = np.maximum(P.polyval(np.array(cand), q), 0.0)
    i = int(np.argmax(vals) if largest else np.argmin(vals))
    return math.sqrt(vals[i]), cand[i]


def max_norm(coeffs: np.ndarray) -> float:
    return _extreme_norm(coeffs, True)[0]


def min_norm(coeffs: np.ndarray) -> float:
    return _extreme_norm(coeffs, False)[0]


def min_distance(coeffs: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """Closest approach of the curve to ``point`` (both relative to P_a): (distance, σ)."""
    c = np.array(coeffs, dtype=float)
    c[:, 0] -= point
    return _extreme_norm(c, False)


def derivative(coeffs: np.ndarray, k: int) -> np.ndarray:
    return P.polyder(coeffs, k, axis=1) if k else coeffs


def shortest_time(coeffs: np.ndarray, order: int, path: Limits, axes: list[Limits]) -> float:
    """The smallest T for which the blend keeps the path and axis limits up to ``order``
    (2: v, a; 3: and j; 4: and snap)."""
    t = 0.0
    for k in range(1, order + 1):
        dk = derivative(coeffs, k)
        path_max = max_norm(dk)
        axis_max = [max_norm(dk[i:i + 1]) for i in range(3)]
        for peak, lim in [(path_max, path.as_tuple()[k - 1])] + \
                [(axis_max[i], axes[i].as_tuple()[k - 1]) for i in range(3)]:
            if peak > 0 and math.isfinite(lim):
                t = max(t, (peak / lim) ** (1.0 / k))
    return t


@dataclass(frozen=True)
class PolyMove:
    """A corner blend placed as a move: displacement ``poly`` (3, n+1) from ``start`` in
    σ = t/T; ``corner`` is the programmed corner it rounds."""

    start: np.ndarray
    poly: np.ndarray
    T: float
    corner: np.ndarray
    order: int  # the profile order whose limits it keeps
    limits: Limits
    deviation: float  # its closest approach to the corner, mm
    length: float = field(default=0.0)

    @property
    def duration(self) -> float:
        return self.T

    @property
    def end(self) -> np.ndarray:
        return self.start + self.poly.sum(axis=1)

    @property
    def speed(self) -> float:
        """Speed at both ends (the lines' speed there)."""
        return float(np.linalg.norm(self.poly[:, 1])) / self.T

    def displacement(self, tau: np.ndarray, nderiv: int = N_DERIVS) -> np.ndarray:
        """Displacement from ``start`` and its time derivatives: (nderiv, 3, N); outside
        [0, T) the end (or start) offset and no motion, like a profile."""
        tau = np.asarray(tau, dtype=float)
        sigma = np.clip(tau / self.T, 0.0, 1.0)
        out = np.zeros((nderiv, 3, tau.size))
        for k in range(nderiv):
            dk = derivative(self.poly, k)
            out[k] = np.array([P.polyval(sigma, row) for row in dk]) / self.T ** k
        outside = (tau < 0.0) | (tau >= self.T)
        if outside.any():
            out[1:, :, outside] = 0.0
        return out


def arc_length(poly: np.ndarray, points: int = 64) -> float:
    """∫|p′| dσ by Gauss-Legendre quadrature."""
    x, w = np.polynomial.legendre.leggauss(points)
    s = 0.5 * (x + 1.0)
    d1 = derivative(poly, 1)
    speed = np.linalg.norm(np.array([P.polyval(s, row) for row in d1]), axis=0)
    return float(0.5 * np.dot(w, speed))


@dataclass(frozen=True)
class CornerBlend:
    """The geometry of one corner's blend, before its speed is chosen."""
    L: float
    poly: np.ndarray
    degree: int
    deviation: float
    k: float = 2.0


def corner_blend(u1: np.ndarray, u2: np.ndarray, tolerance: float, max_l: float,
                 k: float = 2.0) -> CornerBlend:
    """The blend for a corner turning from ``u1`` to ``u2``: degree 7 with L set by the
    tolerance (its closest approach to C scales with L); where the lines cap L below
    that, degree 8 with the proximity condition d = tolerance, so the corner still uses
    the whole tolerance (a flatter curve: a higher speed)."""
    unit = blend_polynomial(1.0, u1, u2, k=k)
    dev1, _ = min_distance(unit, u1)  # C − P_a = L·u1
    L = max_l if dev1 <= tolerance / max_l else tolerance / dev1
    poly = blend_polynomial(L, u1, u2, k=k)
    dev = min_distance(poly, L * u1)[0]
    chord = 0.5 * L * float(np.linalg.norm(u2 - u1))  # from C to the chord's midpoint
    if dev >= tolerance * (1 - 1e-9) or L < max_l or tolerance >= 0.9 * chord:
        return CornerBlend(L, poly, 7, dev, k)  # (a nearly straight corner stays 7th)
    w = u2 - u1
    w = w / np.linalg.norm(w)  # the inward bisector at C
    target = tolerance

    def curve(d: float) -> tuple[np.ndarray, float]:
        p = blend_polynomial(L, u1, u2, L * u1 + d * w, k)
        return p, min_distance(p, L * u1)[0]
    lo, hi = 0.0, target
    p, got = curve(target)
    if got < target * (1 - 1e-9):  # the curve dips closer elsewhere: move the point out
        lo, hi = target, 2 * target
        while curve(hi)[1] < target and hi < 64 * target:
            lo, hi = hi, 2 * hi
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            p, got = curve(mid)
            if got < target:
                lo = mid
            else:
                hi = mid
        p, got = curve(lo)
    return CornerBlend(L, p, 8, got, k)
