"""Time scaling (pure): the executor runs the planned trajectory X(τ) on a path clock τ(t)
whose rate r = dτ/dt the operator changes — hold (r → 0), resume (→ 1), feed override
(→ f) — so the machine slows, stops and restarts *on the programmed path*, blends
included, without re-planning anything.

A rate change is a ramp r(t) = r₀ + (r₁ − r₀)·S((t − t₀)/T) with S the exact 9th-order
law (motion.laws: zero first to fourth derivative at both ends), so τ̇, τ̈, τ⃛ and τ⁗ stay
continuous and the motion's derivatives follow by the chain rule (:func:`compose`):

    v = X′τ̇,   a = X″τ̇² + X′τ̈,   j = X‴τ̇³ + 3X″τ̇τ̈ + X′τ⃛,
    d = X⁗τ̇⁴ + 6X‴τ̇²τ̈ + X″(3τ̈² + 4τ̇τ⃛) + X′τ⁗.

With r ≤ 1 held constant every derivative only shrinks (by r^k); during a ramp the terms
in τ̈, τ⃛, τ⁗ add to them, so the ramp's duration is the shortest on a ladder of
candidates for which the composed motion, sampled at every control period (exactly what
the machine is sent), keeps every axis and path limit (:func:`fit_ramp`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.polynomial import polynomial as P

from motion.laws import LAWS

_S = LAWS["poly9"]
_DS = [P.polyder(_S, k) for k in range(1, 4)]  # S′, S″, S‴
_IS = P.polyint(_S)  # ∫₀ᵘ S
RAMP_LADDER = tuple(0.02 * 1.25 ** i for i in range(25))  # 20 ms … 4.2 s


@dataclass(frozen=True)
class Segment:
    """From ``t0`` the rate goes from ``r0`` to ``r1`` over ``T`` (0: a constant rate),
    then stays at ``r1``; ``tau0`` is the path time at ``t0``."""

    t0: float
    tau0: float
    r0: float
    r1: float
    T: float = 0.0

    @property
    def t1(self) -> float:
        return self.t0 + self.T

    def at(self, t: np.ndarray) -> np.ndarray:
        """τ, τ̇, τ̈, τ⃛, τ⁗ at times ``t`` ≥ t0: shape (5, N)."""
        t = np.asarray(t, dtype=float)
        out = np.zeros((5, t.size))
        dt = t - self.t0
        if self.T <= 0:
            out[0] = self.tau0 + self.r1 * dt
            out[1] = self.r1
            return out
        u = np.clip(dt / self.T, 0.0, 1.0)
        dr = self.r1 - self.r0
        inside = dt < self.T
        out[0] = self.tau0 + self.r0 * np.minimum(dt, self.T) + dr * self.T * P.polyval(u, _IS)
        out[0] += np.where(inside, 0.0, self.r1 * (dt - self.T))
        out[1] = self.r0 + dr * P.polyval(u, _S)
        for k, d in enumerate(_DS, start=2):
            out[k] = np.where(inside, dr * P.polyval(u, d) / self.T ** (k - 1), 0.0)
        return out

    def tau_end(self) -> float:
        """Path time at the end of the ramp."""
        return self.tau0 + self.T * (self.r0 + (self.r1 - self.r0) * P.polyval(1.0, _IS))


class PathClock:
    """τ(t) as a sequence of segments; evaluated forward (the executor's periods)."""

    def __init__(self, rate: float = 1.0) -> None:
        self.segments = [Segment(0.0, 0.0, rate, rate)]

    @property
    def last(self) -> Segment:
        return self.segments[-1]

    def rate_after(self) -> float:
        """The rate once every ramp has run."""
        return self.last.r1

    def ramping_until(self) -> float:
        return self.last.t1

    def steady(self, t: float) -> float | None:
        """The constant rate from ``t`` on (None while a ramp still runs then)."""
        return self.last.r1 if self.last.t1 <= t else None

    def at(self, t: np.ndarray) -> np.ndarray:
        """τ and its time derivatives at increasing times ``t``: (5, N)."""
        t = np.asarray(t, dtype=float)
        out = np.empty((5, t.size))
        starts = np.array([s.t0 for s in self.segments])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, None)
        for i in np.unique(idx):
            sel = idx == i
            out[:, sel] = self.segments[i].at(t[sel])
        return out

    def change(self, t0: float, r1: float, T: float) -> Segment:
        """From ``t0`` (at or after the last ramp's end) ramp to ``r1`` over ``T``."""
        last = self.last
        if t0 < last.t1 - 1e-12:
            raise ValueError(f"a ramp is running until t = {last.t1:.6f} s")
        tau0 = float(last.at(np.array([t0]))[0, 0])
        seg = Segment(t0, tau0, last.r1, r1, T if r1 != last.r1 else 0.0)
        self.segments.append(seg)
        return seg

    def freeze(self, t0: float) -> None:
        """Stop the path clock at ``t0`` at once (e-stop; a program that never started):
        what comes after is dropped, τ stays where it is at ``t0``."""
        tau0 = float(self.at(np.array([t0]))[0, 0])
        self.segments = [s for s in self.segments if s.t0 < t0]
        self.segments.append(Segment(t0, tau0, 0.0, 0.0))

    def truncate(self, t: float) -> None:
        """Forget the segments that start after ``t`` (production rewound to ``t``)."""
        self.segments = [s for s in self.segments if s.t0 <= t] or self.segments[:1]

    def prune(self, t: float) -> None:
        """Forget the segments that ended before ``t``."""
        while len(self.segments) > 1 and self.segments[1].t0 <= t:
            self.segments.pop(0)


def compose(X: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Time derivatives of x(τ(t)) from the path derivatives ``X`` (5, 3, N: x, X′ … X⁗
    in τ) and ``d`` (5, N: τ, τ̇ … τ⁗)."""
    t1, t2, t3, t4 = d[1], d[2], d[3], d[4]
    out = np.empty_like(X)
    out[0] = X[0]
    out[1] = X[1] * t1
    out[2] = X[2] * t1 ** 2 + X[1] * t2
    out[3] = X[3] * t1 ** 3 + 3 * X[2] * t1 * t2 + X[1] * t3
    out[4] = (X[4] * t1 ** 4 + 6 * X[3] * t1 ** 2 * t2 + X[2] * (3 * t2 ** 2 + 4 * t1 * t3)
              + X[1] * t4)
    return out


def excess(state: np.ndarray, axis_limits: np.ndarray, path_limits: np.ndarray,
           order: int) -> float:
    """The largest ratio of a sampled derivative to its limit (≤ 1: within), over each
    axis and the path, v … up to ``order``."""
    worst = 0.0
    for r in range(order):
        comp = np.abs(state[r + 1]).max(axis=1) / axis_limits[r]
        mag = np.linalg.norm(state[r + 1], axis=0).max() / path_limits[r]
        worst = max(worst, float(comp.max()), float(mag))
    return worst


def fit_ramp(evaluate: Callable[[np.ndarray], np.ndarray], t0: float, tau0: float,
             r0: float, r1: float, period_s: float, axis_limits: np.ndarray,
             path_limits: np.ndarray, order: int, known_until: float = math.inf,
             ladder: tuple[float, ...] = RAMP_LADDER, slack: float = 1e-6
             ) -> float | None:
    """The shortest ramp duration on ``ladder`` from rate ``r0`` to ``r1`` starting at
    (``t0``, ``tau0``) whose motion keeps the limits at every period (None: none does).
    ``evaluate(τ)`` gives the path derivatives (5, 3, N) at increasing τ, known up to
    ``known_until``; a ramp needing path beyond it is not taken."""
    for T in ladder:
        seg = Segment(t0, tau0, r0, r1, T)
        if seg.tau_end() > known_until:
            return None
        n = max(2, int(math.ceil(T / period_s)) + 1)
        # every COARSE-th period first: a rung that fails there fails (a subset of the
        # periods); only one that passes is checked at every period
        if all(_within(seg, evaluate, t0 + period_s * np.arange(0, n, step), axis_limits,
                       path_limits, order, slack) for step in (COARSE, 1)):
            return T
    return None


COARSE = 16


def _within(seg: Segment, evaluate, t: np.ndarray, axis_limits, path_limits, order: int,
            slack: float) -> bool:
    d = seg.at(t)
    return excess(compose(evaluate(d[0]), d), axis_limits, path_limits, order) <= 1 + slack


def allowed_rate(state_at_unit_rate: np.ndarray, axis_limits: np.ndarray,
                 path_limits: np.ndarray, order: int) -> float:
    """The largest constant rate r at which the sampled motion keeps the limits: the
    k-th derivative scales as r^k."""
    best = math.inf
    for r in range(order):
        k = r + 1
        comp = np.abs(state_at_unit_rate[k]).max(axis=1)
        mag = np.linalg.norm(state_at_unit_rate[k], axis=0).max()
        for value, lim in list(zip(comp, axis_limits[r])) + [(mag, path_limits[r])]:
            if value > 0:
                best = min(best, (lim / value) ** (1.0 / k))
    return best
