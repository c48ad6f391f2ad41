"""Motion as a filtered velocity pulse train (spec/LOOKAHEAD.md §2): the look-ahead's trajectory.

The programmed path is a chain of straight pieces; each piece i is run at a constant
velocity vector W_i for d_i seconds: a *pulse train* V(t), piecewise constant, whose
integral P(t) is the path itself traversed with corners.  The machine is sent
x = K * P, where K is a chain of normalized box filters of lengths T1 ≥ T2 (≥ T3), one
box per derivative the profile limits above velocity (trapezoid 1, jerk 2, snap 3).

Why this holds every limit, exactly:

- each box b_T has derivative (δ(t) − δ(t − T))/T, so the top derivative of x is
  Δ1…Δn V/(T1…Tn), a finite difference of V — piecewise constant, known exactly — and
  every lower one is that difference of fewer boxes smoothed by the remaining ones;
  a normalized non-negative kernel never raises a sup-norm, so
  |a| ≤ sup|Δ1 V|/T1, |j| ≤ sup|Δ1Δ2 V|/(T1T2), |s| ≤ sup|Δ1Δ2Δ3 V|/(T1T2T3), per axis
  and for the vector magnitude alike (:func:`difference_peaks`);
- the kernel is the one of the time-optimal speed change by ``dv`` (:func:`kernel_for`:
  T3 = t_d, T2 = t_d + t_j, T1 = 2t_d + t_j + t_a of the 15-segment phase), so a single
  velocity step of ``dv`` meets the limits exactly and T1 ≥ T2 + T3 keeps every
  difference of one step within that step;
- |v| ≤ max |W_i|, since the kernel averages.

x is an exact piecewise polynomial (degree order): the top derivative jumps by
±ΔW_k/(T1…Tn) at τ_k + every subset sum of the boxes, and integrating it piece by piece
gives the rest, re-anchored at rest-like instants so that no rounding is carried across
a long cruise (:class:`FilteredMove`).  A train filtered in parts adds up to the train
filtered whole (linearity), which is how the blender streams it: consecutive parts are
rest-to-rest moves that overlap by the kernel's length.
"""
from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from motion.profiles import Limits, _phase

_FACT = (1.0, 1.0, 2.0, 6.0, 24.0, 120.0)


@dataclass(frozen=True)
class Kernel:
    """Box filters of lengths ``boxes`` (s), longest first (T1 ≥ T2 + T3, T2 ≥ T3)."""

    boxes: tuple[float, ...]

    @property
    def order(self) -> int:
        """The profile order: 2 trapezoid, 3 jerk, 4 snap."""
        return len(self.boxes) + 1

    @property
    def length(self) -> float:
        return math.fsum(self.boxes)

    @property
    def delay(self) -> float:
        """The kernel's mean: the filtered motion lags the pulse train by this."""
        return 0.5 * self.length

    @functools.cached_property
    def subsets(self) -> tuple[np.ndarray, np.ndarray]:
        """Offsets (every subset sum of the boxes) and their signs (−1)^|subset|."""
        offsets, signs = [], []
        for pick in itertools.product((0, 1), repeat=len(self.boxes)):
            offsets.append(math.fsum(t for t, p in zip(self.boxes, pick) if p))
            signs.append(-1.0 if sum(pick) % 2 else 1.0)
        return np.array(offsets), np.array(signs)

    @functools.cached_property
    def scale(self) -> float:
        """1/(T1…Tn): the top derivative's jump per unit velocity step."""
        return 1.0 / math.prod(self.boxes)

    def capacity(self, lim: Limits) -> float:
        """The largest single velocity step whose filtered motion keeps ``lim``'s a, j, d."""
        caps, prod = [], 1.0
        for t, q in zip(self.boxes, (lim.a, lim.j, lim.d)):
            prod *= t
            caps.append(q * prod)
        return min(caps)

    def ramp(self, t: float) -> float:
        """The filtered position of a unit-speed start at 0 (∫ of the step response)."""
        n = len(self.boxes)
        offsets, signs = self.subsets
        r = np.maximum(t - offsets, 0.0) ** (n + 1)
        return float(self.scale * (signs @ r) / _FACT[n + 1])

    @functools.cached_property
    def spread(self) -> float:
        """E[max(Z, 0)] of the centred kernel Z: a corner run at speed v on both sides,
        turning by θ, passes v·spread·sin θ from the programmed legs (the ramp at the
        mean: E[(μ − S)⁺] = ∫₀^μ F_K)."""
        return self.ramp(self.delay)


def kernel_for(order: int, dv: float, lim: Limits) -> Kernel:
    """The kernel of the time-optimal speed change by ``dv`` under ``lim``'s a, j, d:
    one velocity step of ``dv`` then reaches (at most) each limit."""
    if not (dv > 0 and math.isfinite(dv)):
        raise ValueError(f"kernel step must be positive and finite, got {dv!r}")
    durations, _ = _phase(order, dv, Limits(dv, lim.a, lim.j, lim.d))
    if order == 2:
        return Kernel((durations[0],))
    if order == 3:
        t_j, t_a, _ = durations
        return Kernel((t_j + t_a, t_j))
    t_d, t_j, _, t_a = durations[:4]
    return Kernel((2 * t_d + t_j + t_a, t_d + t_j, t_d))


# ---- the pulse train and its exact piecewise polynomial ---------------------------------

def pulse_knots(durations: np.ndarray) -> np.ndarray:
    """τ_0 = 0, τ_k = d_0 + … + d_{k−1}: where the velocity steps."""
    return np.concatenate(([0.0], np.cumsum(durations)))


def velocity_steps(velocities: np.ndarray) -> np.ndarray:
    """ΔW_k = W_k − W_{k−1} at τ_k, from rest and back to rest: (m + 1, 3)."""
    z = np.zeros((1, 3))
    return np.diff(np.concatenate((z, velocities, z)), axis=0)


def _integrate(dt: np.ndarray, top: np.ndarray, p: int, x0: np.ndarray, v0: np.ndarray
               ) -> np.ndarray:
    """States (derivatives 0 … p−1, per axis) at every breakpoint of one group, from
    (x0, v0, a = j = 0) at its first, the p-th derivative ``top`` constant between."""
    states = np.zeros((dt.size + 1, p, 3))
    init = [x0, v0] + [np.zeros(3)] * (p - 2)
    powers = [np.ones_like(dt)] + [dt ** k / _FACT[k] for k in range(1, p + 1)]
    for r in range(p - 1, -1, -1):
        inc = top * powers[p - r][:, None]
        for q in range(r + 1, p):
            inc = inc + states[:-1, q] * powers[q - r][:, None]
        states[0, r] = init[r]
        states[1:, r] = init[r] + np.cumsum(inc, axis=0)
    return states


@dataclass
class FilteredMove:
    """A part of a pulse train, filtered by ``kernel``: a rest-to-rest move (the Move
    protocol of :mod:`motion.trajectory`) lasting its pulses plus the kernel's length.

    ``velocities`` (m, 3) mm/s for ``durations`` (m,) s; ``lines`` the program line of
    each pulse; ``limits`` the path limits it was planned within (for the record)."""

    start: np.ndarray
    kernel: Kernel
    durations: np.ndarray
    velocities: np.ndarray
    lines: np.ndarray
    limits: Limits
    deviation: float = 0.0  # the largest path deviation the planner measured (mm)
    _pp: tuple = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.start = np.asarray(self.start, dtype=float)
        self.durations = np.asarray(self.durations, dtype=float)
        self.velocities = np.asarray(self.velocities, dtype=float).reshape(-1, 3)
        self.lines = np.asarray(self.lines, dtype=np.int64)

    @property
    def order(self) -> int:
        return self.kernel.order

    @functools.cached_property
    def span(self) -> float:
        """The pulses' own length (the next part's pulses start here)."""
        return float(pulse_knots(self.durations)[-1])

    @property
    def duration(self) -> float:
        return self.span + self.kernel.length

    @functools.cached_property
    def end(self) -> np.ndarray:
        d = self.velocities * self.durations[:, None]
        return self.start + np.array([math.fsum(d[:, i]) for i in range(3)])

    @functools.cached_property
    def length(self) -> float:
        return float(np.sum(np.linalg.norm(self.velocities, axis=1) * self.durations))

    @property
    def peak_speed(self) -> float:
        return float(np.linalg.norm(self.velocities, axis=1).max()) if self.durations.size \
            else 0.0

    def line_at(self, tau: float) -> int:
        """The program line the machine is on at local time ``tau`` (the train lags by
        the kernel's mean)."""
        if not self.lines.size:
            return 0
        k = int(np.searchsorted(pulse_knots(self.durations), tau - self.kernel.delay,
                                side="right")) - 1
        return int(self.lines[min(max(k, 0), self.lines.size - 1)])

    def _build(self) -> tuple:
        """Breakpoints, states at them and the top derivative between: the exact
        piecewise polynomial, integrated group by group from rest-like anchors."""
        k = self.kernel
        p = k.order
        tau = pulse_knots(self.durations)
        steps = velocity_steps(self.velocities)
        offsets, signs = k.subsets
        cum = np.concatenate((np.zeros((1, 3)),
                              np.cumsum(self.velocities * self.durations[:, None], axis=0)))
        # a step whose predecessor has settled (τ_{k−1} + T_K ≤ τ_k) starts a group at rest
        # velocity W_{k−1}: state exact there, so no rounding is integrated across cruises
        settled = np.ones(tau.size, dtype=bool)
        settled[1:] = tau[:-1] + k.length <= tau[1:]
        starts = np.flatnonzero(settled)
        bounds = np.append(starts, tau.size)
        breaks_all, states_all, tops_all = [], [], []
        for g0, g1 in zip(bounds[:-1], bounds[1:]):
            b = (tau[g0:g1, None] + offsets[None, :]).ravel()
            jumps = (steps[g0:g1, None, :] * (signs[None, :, None] * k.scale)).reshape(-1, 3)
            order = np.argsort(b, kind="stable")
            b, jumps = b[order], jumps[order]
            top = np.cumsum(jumps, axis=0)[:-1]
            x0 = self.start + cum[g0] - (self.velocities[g0 - 1] * k.delay if g0 > 0 else 0.0)
            v0 = self.velocities[g0 - 1] if g0 > 0 else np.zeros(3)
            states = _integrate(np.diff(b), top, p, x0, v0)
            # the group ends settled: exactly at W_{g1−1} (rest after the last pulse),
            # a = j = 0, where P(τ − μ) puts it
            last = g1 - 1
            w = self.velocities[last] if last < self.velocities.shape[0] else np.zeros(3)
            states[-1, 0] = self.start + cum[last] + w * k.delay
            states[-1, 1] = w
            states[-1, 2:] = 0.0
            breaks_all.append(b)
            states_all.append(states)
            tops_all.append(np.vstack((top, np.zeros((1, 3)))))
        breaks = np.concatenate(breaks_all)
        states = np.concatenate(states_all)
        tops = np.concatenate(tops_all)
        # between groups the motion cruises at W (a = j = top = 0): the last state of a
        # group, extrapolated linearly, meets the next group's exact anchor
        return breaks, states, tops

    def displacement(self, tau: np.ndarray, nderiv: int = 5) -> np.ndarray:
        """Displacement from ``start`` and its derivatives at local times: (nderiv, 3, N)."""
        if self._pp is None:
            self._pp = self._build()
        breaks, states, tops = self._pp
        tau = np.asarray(tau, dtype=float)
        p = self.kernel.order
        out = np.zeros((nderiv, 3, tau.size))
        if not self.durations.size:
            return out
        tc = np.minimum(tau, self.duration)
        i = np.clip(np.searchsorted(breaks, tc, side="right") - 1, 0, breaks.size - 1)
        dt = np.maximum(tc - breaks[i], 0.0)
        s, top = states[i], tops[i]  # (N, p, 3), (N, 3)
        for r in range(min(nderiv, p + 1)):
            if r == p:
                val = top.copy()
            else:
                val = s[:, r].copy()
                for q in range(r + 1, p):
                    val += s[:, q] * (dt ** (q - r) / _FACT[q - r])[:, None]
                val += top * (dt ** (p - r) / _FACT[p - r])[:, None]
            out[r] = val.T
        out[0] -= self.start[:, None]
        before = tau < 0.0
        after = tau >= self.duration
        if before.any():
            out[:, :, before] = 0.0
        if after.any():
            out[0][:, after] = (self.end - self.start)[:, None]
            out[1:, :, after] = 0.0
        return out


# ---- what the limits see: finite differences of the pulse train ---------------------------

def _velocity_at(tau: np.ndarray, velocities: np.ndarray, t: np.ndarray) -> np.ndarray:
    """V(t) (right-continuous; zero outside the train): (N, 3)."""
    k = np.searchsorted(tau, t, side="right") - 1
    inside = (k >= 0) & (k < velocities.shape[0])
    out = np.zeros((t.size, 3))
    out[inside] = velocities[k[inside]]
    return out


def difference_peaks(durations: np.ndarray, velocities: np.ndarray, kernel: Kernel,
                     t_from: float = -math.inf) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each derivative above velocity (a, then j, then d up to the kernel's order):
    (times, values (N, 3)) of Δ1…Δr V / (T1…Tr) on every interval where the difference is
    constant, from ``t_from`` on — evaluated mid-interval, since at a breakpoint itself
    rounding can mix the values on either side: what bounds that derivative of the
    filtered motion, exactly for the top one, as a supremum for the others."""
    tau = pulse_knots(np.asarray(durations, dtype=float))
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    out = []
    for r in range(1, len(kernel.boxes) + 1):
        sub = Kernel(kernel.boxes[:r])
        offsets, signs = sub.subsets
        b = np.unique((tau[:, None] + offsets[None, :]).ravel())
        t = 0.5 * (b[:-1] + b[1:])
        t = t[t >= t_from]
        val = np.zeros((t.size, 3))
        for off, sg in zip(offsets, signs):
            val += sg * _velocity_at(tau, velocities, t - off)
        out.append((t, val * sub.scale))
    return out


# ---- curves: the averaging the filter would add, taken out beforehand -------------------

def cross_shortfall(kernel: Kernel, start: np.ndarray, durations: np.ndarray,
                    velocities: np.ndarray) -> np.ndarray:
    """(m + 1, 3): at each knot τ_k, how far the filtered train falls short of the
    train's own point across the path — P(τ_k) − (K_c * P)(τ_k), K_c the kernel
    centred (the filtered path at τ_k + μ), less its component along the path there.
    On a curve run at speed v it is the averaging's pull towards the centre,
    ≈ v²σ²κ/2 (σ² the kernel's variance); along the path it is only the lag."""
    durations = np.asarray(durations, dtype=float)
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    knots = pulse_knots(durations)
    points = start + np.concatenate((np.zeros((1, 3)),
                                     np.cumsum(velocities * durations[:, None], axis=0)))
    move = FilteredMove(start, kernel, durations, velocities, np.zeros(durations.size),
                        Limits(math.inf, math.inf))
    state = move.displacement(knots + kernel.delay, 2)
    short = points - (state[0].T + start)
    # along the filtered motion's own direction, which turns smoothly: the train's
    # would turn at every vertex, and its lag's share across would jump there
    speed = np.linalg.norm(state[1], axis=0)
    tangent = np.divide(state[1].T, speed[:, None], out=np.zeros_like(points),
                        where=speed[:, None] > 1e-9)
    return short - tangent * np.einsum("ij,ij->i", short, tangent)[:, None]


def precompensated(kernel: Kernel, start: np.ndarray, durations: np.ndarray,
                   velocities: np.ndarray, zero: np.ndarray, fixed: int,
                   fixed_points: np.ndarray, ramp: float, keep: np.ndarray | float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Velocities of the train (same durations) whose filtered path falls on the given
    train's path where it curves, and the offset applied at each knot: each knot moved
    out by its :func:`cross_shortfall` (the averaging then brings the motion back onto
    the curve, up to a residue of the second order, σ²/2 times the offset's own second
    derivative), weighted by w = min(1, time to the nearest ``zero`` knot / ``ramp``)
    — zero where the train rests, at a corner and at its ends, where no offset may be
    (a rest keeps its place, a corner's rounding is the corner rule's).  A shortfall
    up to ``keep`` (mm, per knot) is left, only its excess taken out: the filter may cut
    a curve by that much, a shorter path than the programmed one.  The first
    ``fixed`` + 1 knots keep ``fixed_points`` (motion already handed out); the offset
    there, a0, fades out over ``ramp`` (until the next zero knot) into the new one."""
    durations = np.asarray(durations, dtype=float)
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    knots = pulse_knots(durations)
    points = start + np.concatenate((np.zeros((1, 3)),
                                     np.cumsum(velocities * durations[:, None], axis=0)))
    short = cross_shortfall(kernel, start, durations, velocities)
    size = np.linalg.norm(short, axis=1)
    short *= np.clip(1.0 - np.divide(keep, size, out=np.full(size.size, np.inf),
                                     where=size > 0), 0.0, 1.0)[:, None]
    at = knots[zero]
    i = np.searchsorted(at, knots)
    before = np.where(i > 0, knots - at[np.maximum(i - 1, 0)], np.inf)
    after = np.where(i < at.size, at[np.minimum(i, at.size - 1)] - knots, np.inf)
    w = np.clip(np.minimum(before, after) / ramp, 0.0, 1.0) if ramp > 0 else \
        (~zero).astype(float)
    applied = w[:, None] * short
    f = fixed
    if f > 0 or np.any(fixed_points[-1] != points[f]):
        a0 = fixed_points[-1] - points[f]
        fade = np.clip(1.0 - (knots - knots[f]) / ramp, 0.0, 1.0) if ramp > 0 else \
            np.zeros(knots.size)
        later = np.flatnonzero(zero[f + 1:])
        if later.size:
            fade[f + 1 + later[0]:] = 0.0
        fade[:f] = 0.0
        applied += (a0 - applied[f])[None, :] * fade[:, None]
    moved = points + applied
    moved[:f + 1] = fixed_points
    return np.diff(moved, axis=0) / durations[:, None], applied
