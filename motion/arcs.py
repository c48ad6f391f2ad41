"""Arcs and helices with every limit held on the true 3-D motion (snap-limited thesis §4.2).

The path is planned by arc length s.  In the helix's moving frame — τ the circle's
tangent, ρ the outward radial, n the axis — with radius r, angular rate k = θ/L per unit
length and axial rate h_z = h/L (so the unit tangent is T = rk·τ + h_z·n):

    v = s'·T
    a = s''·T − r k² s'²·ρ
    j = s'''·T − 3 r k² s' s''·ρ − r k³ s'³·τ
    d = s''''·T − r k² (4 s' s''' + 3 s''²)·ρ − 6 r k³ s'² s''·τ + r k⁴ s'⁴·ρ

For a plane circle (h = 0, k = 1/r) these are the thesis's eqs. 4.10–4.13.  Planning:
cap the cruise speed by the centripetal rules (v ≤ √(ā/κ), ∛(j̄/rk³), ⁴√(d̄/rk⁴)), then
bisect for the largest tangential limits whose bounds on |v|, |a|, |j|, |d| fit.  The
bounds are rigorous — τ, ρ, n are orthonormal, |T| = |τ| = 1, and the 1-D profile never
exceeds its own limits — so they verify the true vector magnitudes, and through them
every axis component, since each moving axis's limits are folded into the arc's.  The
exact sampler :func:`peak_values` checks the same independently (the tests).  Every loop
is bounded.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motion.profiles import DERIVATIVES, InfeasibleProfile, Limits, Profile

CAP_FRACTION = 0.8  # of the centripetal caps, when they (not the feed) set the cruise speed
BISECTIONS = 24  # the tangential fraction to 6e-8
SAMPLES_PER_PIECE = 10  # then a fine window around every peak within 5 % of its limit


@dataclass(frozen=True)
class ArcMove:
    """A planned circle or helix: start, centre (in the start's plane), unit normal (the
    motion is counter-clockwise about it), sweep, rise along the normal, and its profile."""

    start: np.ndarray
    center: np.ndarray
    normal: np.ndarray
    u: np.ndarray  # unit radial at the start
    w: np.ndarray  # n × u: the direction of travel at the start
    radius: float
    sweep: float
    rise: float
    length: float
    drift: np.ndarray  # programmed end minus the helix's end, spread along s (≈ 0)
    profile: Profile
    limits: Limits  # the tangential limits the profile was planned with
    cruise_cap: float  # the cruise speed the centripetal rules allow

    @property
    def duration(self) -> float:
        return self.profile.duration

    @property
    def end(self) -> np.ndarray:
        return self._point(self.sweep) + self.drift

    def _point(self, phi: float) -> np.ndarray:
        return (self.center + self.radius * (math.cos(phi) * self.u + math.sin(phi) * self.w)
                + self.normal * self.rise * (phi / self.sweep))

    def displacement(self, tau: np.ndarray, nderiv: int = 5) -> np.ndarray:
        """Displacement from ``start`` and its time derivatives: (nderiv, 3, N)."""
        s = self.profile.evaluate(tau, nderiv)
        return frame_derivatives(s, self.radius, self.sweep / self.length,
                                 self.rise / self.length, self.u, self.w, self.normal,
                                 self.drift / self.length)


def frame_derivatives(s: np.ndarray, r: float, k: float, hz: float, u: np.ndarray,
                      w: np.ndarray, n: np.ndarray, drift: np.ndarray) -> np.ndarray:
    """The helix's displacement and derivatives from the arc-length profile rows ``s``."""
    nderiv = s.shape[0]
    phi = k * s[0]
    c, sn = np.cos(phi), np.sin(phi)
    rho = c[None, :] * u[:, None] + sn[None, :] * w[:, None]  # (3, N)
    tau = -sn[None, :] * u[:, None] + c[None, :] * w[:, None]
    tangent = r * k * tau + hz * n[:, None]
    out = np.empty((nderiv, 3, s.shape[1]))
    out[0] = r * (rho - u[:, None]) + n[:, None] * (hz * s[0]) + drift[:, None] * s[0]
    k2, k3, k4 = r * k * k, r * k ** 3, r * k ** 4
    if nderiv > 1:
        out[1] = tangent * s[1] + drift[:, None] * s[1]
    if nderiv > 2:
        out[2] = tangent * s[2] - rho * (k2 * s[1] ** 2) + drift[:, None] * s[2]
    if nderiv > 3:
        out[3] = (tangent * s[3] - rho * (3 * k2 * s[1] * s[2]) - tau * (k3 * s[1] ** 3)
                  + drift[:, None] * s[3])
    if nderiv > 4:
        out[4] = (tangent * s[4] - rho * (k2 * (4 * s[1] * s[3] + 3 * s[2] ** 2))
                  - tau * (6 * k3 * s[1] ** 2 * s[2]) + rho * (k4 * s[1] ** 4)
                  + drift[:, None] * s[4])
    return out


def frame_bounds(v: float, a: float, j: float, d: float, k2: float, k3: float, k4: float,
                 drift: float) -> tuple[float, float, float, float]:
    """Upper bounds of |v|, |a|, |j|, |d| on the helix while |s'| ≤ v, |s''| ≤ a, … :
    the ρ parts are orthogonal to the rest; ``drift`` is |δ|/L of the end correction."""
    vmax = v * (1.0 + drift)
    amax = math.hypot(a, k2 * v * v) + drift * a
    jmax = math.hypot(j + k3 * v ** 3, 3 * k2 * v * a) + drift * j
    dmax = (math.hypot(d + 6 * k3 * v * v * a, k2 * (4 * v * j + 3 * a * a) + k4 * v ** 4)
            + drift * d)
    return vmax, amax, jmax, dmax


def _allocate(order: int, vc: float, lim: Limits, k2: float, k3: float, k4: float,
              drift: float) -> Limits:
    """The largest tangential a, j, d (a common fraction of the limits) whose bounds fit."""
    margin = 1 - 1e-9  # the 1-D profile meets its limits to rounding

    def fits(f: float) -> bool:
        a = f * lim.a
        j = f * lim.j if order >= 3 else 0.0
        d = f * lim.d if order >= 4 else 0.0
        _, amax, jmax, dmax = frame_bounds(vc, a, j, d, k2, k3, k4, drift)
        return (amax <= lim.a * margin and (order < 3 or jmax <= lim.j * margin)
                and (order < 4 or dmax <= lim.d * margin))
    lo, hi = 0.0, 1.0
    if fits(1.0):
        lo = 1.0
    else:
        for _ in range(BISECTIONS):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    if lo <= 0.0:
        raise InfeasibleProfile("no tangential acceleration fits the limits on this arc")
    return Limits(vc, lo * lim.a, lo * lim.j if order >= 3 else lim.j,
                  lo * lim.d if order >= 4 else lim.d)  # unused orders: the arc's limits


def arc_limits(normal: np.ndarray, u: np.ndarray, w: np.ndarray, hz: float, path: Limits,
               axes: list[Limits]) -> Limits:
    """Path limits with each moving axis's limits folded in (components ≤ magnitudes)."""
    out = list(path.as_tuple())
    for i, ax in enumerate(axes):
        if abs(u[i]) > 1e-12 or abs(w[i]) > 1e-12 or abs(hz * normal[i]) > 1e-12:
            out = [min(q, qa) for q, qa in zip(out, ax.as_tuple())]
    return Limits(*out)


@dataclass(frozen=True)
class HelixGeometry:
    """A circle or helix from its programmed parts; the planner and the executor build it
    with the same code, so both evaluate the same floats."""

    start: np.ndarray
    center: np.ndarray
    normal: np.ndarray
    u: np.ndarray
    w: np.ndarray
    radius: float
    sweep: float
    rise: float
    length: float
    drift: np.ndarray

    @classmethod
    def build(cls, start, center, normal, sweep: float, end) -> "HelixGeometry":
        start, center = np.asarray(start, float), np.asarray(center, float)
        n = np.asarray(normal, float)
        norm = math.sqrt(n @ n)
        if not norm > 0:
            raise InfeasibleProfile("arc normal must be a non-zero vector")
        n = n / norm
        radial = start - center
        radial -= n * (radial @ n)
        r = math.sqrt(radial @ radial)
        if not (r > 0 and math.isfinite(r)):
            raise InfeasibleProfile(f"arc radius must be positive, got {r!r}")
        if not (sweep > 0 and math.isfinite(sweep)):
            raise InfeasibleProfile(f"arc sweep must be positive, got {sweep!r}")
        u = radial / r
        w = np.array([n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2],
                      n[0] * u[1] - n[1] * u[0]])
        end = np.asarray(end, float)
        rise = float((end - start) @ n)
        length = math.hypot(r * sweep, rise)
        circle_end = center + r * (math.cos(sweep) * u + math.sin(sweep) * w) + n * rise
        return cls(start, center, n, u, w, r, sweep, rise, length, end - circle_end)


def plan_arc(start, center, normal, sweep: float, end, order: int | str, path: Limits,
             axes: list[Limits], feed: float = math.inf) -> ArcMove:
    """Plan a rest-to-rest circle or helix from ``start`` around ``center``; ``order``:
    a profile order, or any profile name of :mod:`motion.families` (a law's tangential
    limits are allocated as for the profile order it bounds)."""
    from motion.moves import plan_path
    law = order
    if isinstance(order, str):
        from motion.families import order_of
        order = order_of(order)
    g = HelixGeometry.build(start, center, normal, sweep, end)
    r, length = g.radius, g.length
    k, hz = g.sweep / length, g.rise / length
    k2, k3, k4 = r * k * k, r * k ** 3, r * k ** 4
    lim = arc_limits(g.normal, g.u, g.w, hz, path, axes)
    for name in DERIVATIVES[:order]:
        q = getattr(lim, name)
        if not (q > 0 and (math.isfinite(q) or name == "v")):
            raise InfeasibleProfile(f"limit {name} must be positive and finite, got {q!r}")
    if not feed > 0:
        raise InfeasibleProfile(f"feed must be positive, got {feed!r}")
    caps = [math.sqrt(lim.a / k2)]
    if order >= 3:
        caps.append((lim.j / k3) ** (1 / 3))
    if order >= 4:
        caps.append((lim.d / k4) ** 0.25)
    cap = min(caps)
    dl = math.sqrt(g.drift @ g.drift) / length
    if dl >= 0.5:
        raise InfeasibleProfile(f"arc end is {dl * length:.6g} mm off its circle")
    vc = min(feed, lim.v * (1 - 1e-9) / (1.0 + dl), CAP_FRACTION * cap)
    tangential = _allocate(order, vc, lim, k2, k3, k4, dl)
    profile = plan_path(law, length, tangential)
    reached = abs(profile.peak_velocity)
    if 0 < reached < 0.95 * vc:  # too short to cruise: the bounds may use the speed reached
        retry = _allocate(order, reached, lim, k2, k3, k4, dl)
        second = plan_path(law, length, retry)
        if second.duration < profile.duration:
            profile, tangential = second, retry
    return arc_move(g, profile, tangential, cap)


def arc_move(g: HelixGeometry, profile: Profile, limits: Limits, cap: float) -> ArcMove:
    return ArcMove(g.start, g.center, g.normal, g.u, g.w, g.radius, g.sweep, g.rise,
                   g.length, g.drift, profile, limits, cap)


def frame_magnitudes(move, t: np.ndarray, order: int) -> np.ndarray:
    """|a|, |j|, |d| (rows 0..order-2) at times ``t``, from the frame coefficients:
    τ, ρ, n are orthonormal, so no 3-D arrays are needed (the drift term is exact too)."""
    s = move.profile.evaluate(t, order + 1)
    r, k = move.radius, move.sweep / move.length
    hz = move.rise / move.length
    rk, k2, k3, k4 = r * k, r * k * k, r * k ** 3, r * k ** 4
    dl = move.drift / move.length
    phi = k * s[0]
    c, sn = np.cos(phi), np.sin(phi)
    du, dw, dn = float(dl @ move.u), float(dl @ move.w), float(dl @ move.normal)
    d_tau, d_rho, dd = dw * c - du * sn, du * c + dw * sn, float(dl @ dl)
    s1 = s[1]
    s1s = s1 * s1
    out = np.empty((order - 1, len(t)))
    for i in range(1, order):
        sr = s[i + 1]
        if i == 1:
            al, be = rk * sr, -k2 * s1s
        elif i == 2:
            al, be = rk * sr - k3 * s1s * s1, -3 * k2 * s1 * s[2]
        else:
            al = rk * sr - 6 * k3 * s1s * s[2]
            be = k4 * s1s * s1s - k2 * (4 * s1 * s[3] + 3 * s[2] * s[2])
        ga = hz * sr
        out[i - 1] = al * al + be * be + ga * ga + sr * (sr * dd + 2 * (
            al * d_tau + be * d_rho + ga * dn))
    return np.sqrt(np.maximum(out, 0.0, out=out), out=out)


def speed_factor(move) -> float:
    """max |v| / s' exactly: |T + δ'| over every direction the tangent can take."""
    k = move.sweep / move.length
    hz = move.rise / move.length
    dl = move.drift / move.length
    du, dw, dn = float(dl @ move.u), float(dl @ move.w), float(dl @ move.normal)
    return math.sqrt(max(0.0, 1 + float(dl @ dl) + 2 * hz * dn
                         + 2 * move.radius * k * math.hypot(du, dw)))


def peak_values(move, order: int, limits: list[float] | None = None,
                near: float = 0.05) -> np.ndarray:
    """Peaks of the exact |v|, |a|, |j|, |d| up to the profile's order: |v| from the
    speed's peak, the others sampled on every piece, then refined in a fine window around
    each peak within ``near`` of its limit."""
    prof = move.profile
    peaks = np.empty(order)
    peaks[0] = abs(prof.peak_velocity) * speed_factor(move)
    if order == 1:
        return peaks
    knots = prof.knots
    live = np.flatnonzero(np.diff(knots) > 0)
    grid = np.linspace(0.0, 1.0, SAMPLES_PER_PIECE + 1)
    t = (knots[live, None] + np.diff(knots)[live, None] * grid[None, :]).ravel()
    mags = frame_magnitudes(move, t, order)
    peaks[1:] = mags.max(axis=1)
    if limits is not None:
        worst = mags.argmax(axis=1)
        step = knots[-1] / max(len(t), 1) * 2
        centers = [t[worst[r - 1]] for r in range(1, order)
                   if peaks[r] >= (1 - near) * limits[r]]
        if centers:
            offsets = np.linspace(-step, step, 25)
            tt = np.clip((np.asarray(centers)[:, None] + offsets[None, :]).ravel(),
                         0.0, knots[-1])
            peaks[1:] = np.maximum(peaks[1:], frame_magnitudes(move, tt, order).max(axis=1))
    return peaks
