"""Point-to-point polynomial laws (polynomial-blends paper; spec/MOTION.md §5), pure.

A law is a normalised S(τ), τ = t/T ∈ [0, 1], S(0) = 0, S(1) = 1, at rest at both ends:
3-4-5 (zero v, a at the ends), 4-5-6-7 (and zero jerk), and the 9th-order law with zero v,
a, j and snap at both ends.  **Erratum:** the paper prints the 9th-order coefficients as
68, −307, 528, −412, 124 (τ⁵…τ⁹); they sum to 1 but do not bring the move to rest:
at τ = 1 they leave S′ = 14, S″ = 182, S‴ = 2184, S⁗ = 23976 (spec/MOTION.md's "snap −48"
does not come out of them either).  The exact law — the unique degree-9 polynomial with
S(0) = 0, S(1) = 1 and zero v, a, j, snap at both ends — is
126τ⁵ − 420τ⁶ + 540τ⁷ − 315τ⁸ + 70τ⁹.

Scaled to a move of length Δx and duration T, the k-th derivative is Δx·S⁽ᵏ⁾(τ)/Tᵏ, so
the shortest T within v̄, ā, j̄, d̄ is the largest of (Δx·max|S⁽ᵏ⁾|/limit_k)^(1/k); the
maxima are exact (roots of the next derivative).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

from motion.profiles import DERIVATIVES, InfeasibleProfile, Limits

LAWS = {  # lowest power first
    "poly5": np.array([0, 0, 0, 10, -15, 6], dtype=float),
    "poly7": np.array([0, 0, 0, 0, 35, -84, 70, -20], dtype=float),
    "poly9": np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float),
}
PRINTED_POLY9 = np.array([0, 0, 0, 0, 0, 68, -307, 528, -412, 124], dtype=float)  # as printed
PUBLISHED = {"poly5": (1.875, 5.7735, 60.0), "poly7": (2.1875, 7.5132, 52.5),
             "poly9": (2.4609, 9.3720, 78.75)}  # spec/EXPERIMENTS.md P1, P2: max S′, S″, S‴


def peak(coeffs: np.ndarray, k: int) -> float:
    """max over [0, 1] of |S⁽ᵏ⁾|, exactly (the ends and the real roots of S⁽ᵏ⁺¹⁾)."""
    dk = P.polyder(coeffs, k) if k else coeffs
    cand = [0.0, 1.0]
    nxt = P.polyder(dk)
    if len(nxt) > 1 and np.any(nxt):
        cand += [float(r.real) for r in np.roots(nxt[::-1])
                 if abs(r.imag) < 1e-9 and 0 < r.real < 1]
    return float(np.max(np.abs(P.polyval(np.array(cand), dk))))


@functools.lru_cache(maxsize=None)
def law_peak(law: str, k: int) -> float:
    return peak(LAWS[law], k)


ORDER = {"poly5": 3, "poly7": 4, "poly9": 4}  # derivatives bounded: 3-4-5's jerk steps
# at its ends (an impulse of snap), the others' jerk starts at zero and their snap is finite


@dataclass(frozen=True)
class LawProfile:
    """A law scaled to ``dx`` over ``duration``; ``bound`` names the limit that set T.
    Offers the interface of :class:`motion.profiles.Profile` the planner and the
    executor use (one piece; its message rows are [dx])."""
    law: str
    dx: float
    duration: float
    bound: str

    @property
    def order(self) -> int:
        return ORDER[self.law]

    @property
    def knots(self) -> np.ndarray:
        return np.array([0.0, self.duration])

    @property
    def durations(self) -> np.ndarray:
        return np.array([self.duration])

    @property
    def coeffs(self) -> np.ndarray:
        return np.array([[self.dx]])

    @property
    def periods(self) -> dict[str, float]:
        return {}

    @property
    def peak_velocity(self) -> float:
        return self.dx * law_peak(self.law, 1) / self.duration if self.duration else 0.0

    def evaluate(self, t: np.ndarray, nderiv: int = 5) -> np.ndarray:
        """x and its derivatives at times ``t`` (clamped to [0, T]; no motion outside
        [0, T), like a profile)."""
        t = np.asarray(t, dtype=float)
        tau = np.clip(t / self.duration, 0.0, 1.0) if self.duration > 0 else np.ones_like(t)
        c = LAWS[self.law]
        out = np.zeros((nderiv,) + t.shape)
        for k in range(nderiv):
            dk = P.polyder(c, k) if k else c
            out[k] = self.dx * P.polyval(tau, dk) / (self.duration ** k if k else 1.0)
        outside = (t < 0.0) | (t >= self.duration)
        out[1:, outside] = 0.0
        return out


def plan_law(law: str, dx: float, limits: Limits) -> LawProfile:
    """The shortest duration of ``law`` over ``dx`` within the limits (those finite, up
    to the law's order: 3-4-5 leaves snap unbounded, as a trapezoid leaves jerk)."""
    if law not in LAWS:
        raise InfeasibleProfile(f"unknown law {law!r} (one of {', '.join(LAWS)})")
    if not math.isfinite(dx):
        raise InfeasibleProfile(f"distance must be finite, got {dx!r}")
    dist = abs(dx)
    if dist == 0:
        return LawProfile(law, dx, 0.0, "distance")
    best, bound = 0.0, "distance"
    for k, name in enumerate(DERIVATIVES[:ORDER[law]], start=1):
        lim = getattr(limits, name)
        if not (lim > 0):
            raise InfeasibleProfile(f"limit {name} must be positive, got {lim!r}")
        if math.isfinite(lim):
            t = (dist * law_peak(law, k) / lim) ** (1.0 / k)
            if t > best:
                best, bound = t, name
    if best == 0.0:
        raise InfeasibleProfile("a law needs at least one finite limit")
    return LawProfile(law, dx, best, bound)
