"""Rest-to-rest 1-D profiles of order 2, 3 and 4 (snap-limited thesis ch. 3).

A profile is defined by a square wave in its highest limited derivative (acceleration,
jerk or snap).  The period formulas give the piece durations; the polynomial is then built
by *integrating* the piecewise-constant top derivative piece by piece (never from the
Appendix A closed forms, which contain typos), re-anchoring the cruise piece at
a = j = d = 0 so that no residual derivative is integrated over a long cruise.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

ORDERS = {"trapezoid": 2, "jerk": 3, "snap": 4}
ORDER_NAMES = {v: k for k, v in ORDERS.items()}
N_DERIVS = 5  # x, v, a, j, snap
DERIVATIVES = ("v", "a", "j", "d")  # the limited derivatives' names (d: snap)
CHUNK = 8192  # samples evaluated at a time
_FACT = np.array([1.0, 1.0, 2.0, 6.0, 24.0])


class InfeasibleProfile(ValueError):
    """The limits do not admit a profile (non-positive or non-finite limit)."""


@dataclass(frozen=True)
class Limits:
    """Path limits: velocity, acceleration, jerk, snap (inf where not limited)."""

    v: float
    a: float
    j: float = math.inf
    d: float = math.inf

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.v, self.a, self.j, self.d)


@dataclass(frozen=True)
class Profile:
    """An exact piecewise polynomial x(t) of one rest-to-rest move.

    ``coeffs[k]`` holds x, v, a, j, snap at the start of piece k; the entry of the top
    derivative is the piece's constant value and higher entries are zero, so the state
    anywhere is a Taylor polynomial of degree ``order`` from the piece start.
    """

    order: int
    durations: np.ndarray
    coeffs: np.ndarray
    periods: dict[str, float] = field(default_factory=dict)
    bound: str = "distance"  # which limit capped the peak: distance, v, a, j, d

    @property
    def knots(self) -> np.ndarray:
        return np.concatenate(([0.0], np.cumsum(self.durations)))

    @property
    def duration(self) -> float:
        return float(self.knots[-1])  # the same float the evaluator uses as the end

    @property
    def peak_velocity(self) -> float:
        mid = len(self.durations) // 2
        return float(self.coeffs[mid, 1]) if len(self.durations) else 0.0

    @functools.cached_property
    def _columns(self) -> np.ndarray:
        """The piece-start states by derivative, contiguous for gathering."""
        return np.ascontiguousarray(self.coeffs.T)

    @functools.cached_property
    def _knots(self) -> np.ndarray:
        return self.knots

    def evaluate(self, t: np.ndarray, nderiv: int = N_DERIVS) -> np.ndarray:
        """x and its derivatives at times ``t`` (clamped to [0, duration]): shape (nderiv, N).

        Each derivative is its Taylor polynomial from the piece start, with the powers of
        dt shared by all of them.
        """
        t = np.asarray(t, dtype=float)
        shape = t.shape
        t = t.ravel()
        out = np.zeros((nderiv, t.size))
        if len(self.durations) == 0:
            return out.reshape((nderiv,) + shape)
        for lo in range(0, t.size, CHUNK):  # cache-sized temporaries, reused
            self._evaluate_into(t[lo:lo + CHUNK], out[:, lo:lo + CHUNK], nderiv)
        return out.reshape((nderiv,) + shape)

    def _evaluate_into(self, t: np.ndarray, out: np.ndarray, nderiv: int) -> None:
        knots = self._knots
        idx = np.searchsorted(knots, t, side="right") - 1
        np.minimum(idx, len(self.durations) - 1, out=idx)  # (np.clip: 3x the overhead)
        np.maximum(idx, 0, out=idx)
        dur = self.durations[idx]
        dt = t - knots[idx]
        np.maximum(dt, 0.0, out=dt)
        np.minimum(dt, dur, out=dt)
        end = t >= knots[-1]
        if end.any():
            dt[end] = dur[end]  # the end state, exactly
        cols = self._columns
        top = min(self.order, N_DERIVS - 1)
        c = [cols[k][idx] for k in range(top + 1)]  # derivatives above the order are 0
        powers = [None, dt]
        for m in range(2, top + 1):
            powers.append(powers[-1] * dt / m)
        for r in range(min(nderiv, top + 1)):
            acc = out[r]
            acc[:] = c[r]
            for m in range(1, top + 1 - r):
                acc += c[r + m] * powers[m]
        # outside [0, duration) the move contributes its end (or start) offset and no
        # motion: at rest for a rest-to-rest profile, and a profile that ends at speed
        # hands that speed to the move that starts there (superposition adds them)
        outside = end | (t < 0.0)
        if outside.any():
            out[1:, outside] = 0.0


def _integrate(order: int, durations: list[float], tops: list[float], cruise: int,
               v_cruise: float, v0: float = 0.0) -> np.ndarray:
    """Piece-start states from speed ``v0`` (rest by default), integrating the constant
    top derivative exactly (plain floats: this runs once per planned move)."""
    rows = []
    x = a = j = 0.0
    v = v0
    for k, (dt, top) in enumerate(zip(durations, tops)):
        if k == cruise:  # re-anchor: exactly zero a and j at the cruise piece
            v, a, j = v_cruise, 0.0, 0.0
        if order == 2:
            a, j, d = top, 0.0, 0.0
        elif order == 3:
            j, d = top, 0.0
        else:
            d = top
        rows.append((x, v, a, j, d))
        if dt == 0.0:  # empty periods (t_j, t_a or t_v of 0) leave the state as it is
            continue
        dt2 = dt * dt
        dt3 = dt2 * dt
        x += v * dt + a * dt2 / 2 + j * dt3 / 6 + d * dt3 * dt / 24
        v += a * dt + j * dt2 / 2 + d * dt3 / 6
        a += j * dt + d * dt2 / 2
        j += d * dt
    return np.array(rows, dtype=float).reshape(len(durations), N_DERIVS)


def _positive(name: str, value: float) -> float:
    if not (value > 0 and math.isfinite(value) or value == math.inf):
        raise InfeasibleProfile(f"limit {name} must be positive, got {value!r}")
    return value


def trapezoid_periods(dx: float, v: float, a: float) -> tuple[float, float]:
    """(t_a, t_v) of the acceleration-limited profile."""
    t_a = math.sqrt(dx / a)
    if a * t_a > v:
        t_a = v / a
    t_v = max(0.0, (dx - a * t_a * t_a) / (a * t_a))
    return t_a, t_v


def jerk_periods(dx: float, v: float, a: float, j: float) -> tuple[float, float, float]:
    """(t_j, t_a, t_v) of the 7-segment profile, eqs. 3.4-3.9."""
    t_j = (dx / (2.0 * j)) ** (1.0 / 3.0)
    if j * t_j * t_j > v:
        t_j = math.sqrt(v / j)
    if j * t_j > a:
        t_j = a / j
    # t_a = sqrt(t_j^2/4 + dx/(j t_j)) - 1.5 t_j, in a cancellation-free form
    disc = t_j * t_j / 4.0 + dx / (j * t_j)
    t_a = max(0.0, (disc - 2.25 * t_j * t_j) / (math.sqrt(disc) + 1.5 * t_j))
    if j * (t_j * t_j + t_j * t_a) > v:
        t_a = max(0.0, v / (j * t_j) - t_j)
    t_v = max(0.0, (dx - 2 * j * t_j**3 - 3 * j * t_j**2 * t_a - j * t_j * t_a**2)
              / (j * (t_j * t_j + t_j * t_a)))
    return t_j, t_a, t_v


def _cubic_tj(t_d: float, rhs: float) -> float:
    """Non-negative root of (t_j + t_d)(t_j + 2 t_d)^2 = rhs (the corrected eq. 3.14)."""
    f = lambda x: (x + t_d) * (x + 2 * t_d) ** 2 - rhs  # noqa: E731
    if f(0.0) >= 0.0:
        return 0.0
    hi = max(rhs ** (1.0 / 3.0), t_d)  # f(hi) >= 0 since (hi+t_d)(hi+2t_d)^2 > hi^3
    lo, x = 0.0, hi
    for _ in range(200):  # Newton, safeguarded by bisection on [lo, hi]
        fx = f(x)
        if abs(fx) <= 1e-15 * rhs or hi - lo <= 1e-15 * hi:
            break
        if fx > 0:
            hi = x
        else:
            lo = x
        dfx = (x + 2 * t_d) ** 2 + 2 * (x + t_d) * (x + 2 * t_d)
        step = x - fx / dfx
        x = step if lo < step < hi else 0.5 * (lo + hi)
    return x


def snap_periods(dx: float, v: float, a: float, j: float, d: float
                 ) -> tuple[float, float, float, float]:
    """(t_d, t_j, t_a, t_v) of the 15-segment profile, eqs. 3.10-3.21 with the errata."""
    t_d = (dx / (8.0 * d)) ** 0.25
    if 2 * d * t_d**3 > v:
        t_d = (v / (2.0 * d)) ** (1.0 / 3.0)
    if d * t_d**2 > a:
        t_d = math.sqrt(a / d)
    if d * t_d > j:
        t_d = j / d
    t_j = _cubic_tj(t_d, dx / (2.0 * d * t_d))
    if d * (2 * t_d**3 + 3 * t_d**2 * t_j + t_d * t_j**2) > v:
        # t_j = -1.5 t_d + sqrt(t_d^2/4 + v/(d t_d)), cancellation-free (erratum 6)
        disc = t_d * t_d / 4.0 + v / (d * t_d)
        t_j = max(0.0, (disc - 2.25 * t_d * t_d) / (math.sqrt(disc) + 1.5 * t_d))
    if d * (t_d**2 + t_d * t_j) > a:
        t_j = max(0.0, a / (d * t_d) - t_d)  # erratum 7
    A = t_d**2 + t_d * t_j
    B = 6 * t_d**3 + 9 * t_d**2 * t_j + 3 * t_d * t_j**2
    C = 8 * t_d**4 + 16 * t_d**3 * t_j + 10 * t_d**2 * t_j**2 + 2 * t_d * t_j**3 - dx / d
    t_a = -2.0 * C / (B + math.sqrt(B * B - 4 * A * C)) if C < 0 else 0.0
    v_base = 2 * t_d**3 + 3 * t_d**2 * t_j + t_d * t_j**2
    if d * (v_base + A * t_a) > v:
        t_a = max(0.0, (v / d - v_base) / A)
    v_hat = d * (v_base + A * t_a)
    x_acc = d * A * (2 * t_d + t_j + t_a) * (4 * t_d + 2 * t_j + t_a)
    t_v = max(0.0, (dx - x_acc) / v_hat)
    return t_d, t_j, t_a, t_v


def _bound(order: int, coeffs: np.ndarray, durations: list[float], limits: Limits) -> str:
    """The lowest-order limit the profile reaches (v, a, j, d); the move length otherwise."""
    if durations[len(durations) // 2] > 0:
        return "v"
    rows = coeffs.tolist()
    for r, name in enumerate(DERIVATIVES, start=1):
        if r <= order and max(abs(row[r]) for row in rows) >= getattr(limits, name) * (1 - 1e-9):
            return name
    return "distance"


def plan_profile(order: int, dx: float, limits: Limits) -> Profile:
    """Time-parameterized rest-to-rest profile of order 2, 3 or 4 covering ``dx``.

    Negative ``dx`` is planned as |dx| and mirrored; ``dx == 0`` is an empty profile.
    """
    if order not in ORDER_NAMES:
        raise InfeasibleProfile(f"profile order must be 2, 3 or 4, got {order!r}")
    if not math.isfinite(dx):
        raise InfeasibleProfile(f"distance must be finite, got {dx!r}")
    names = DERIVATIVES[:order]
    for name in names:
        _positive(name, getattr(limits, name))
        if not math.isfinite(getattr(limits, name)) and name != "v":
            raise InfeasibleProfile(f"order {order} needs a finite {name} limit")
    sign, dist = (1.0 if dx >= 0 else -1.0), abs(dx)
    if dist == 0.0:
        return Profile(order, np.zeros(0), np.zeros((0, N_DERIVS)),
                       {"t_d": 0.0, "t_j": 0.0, "t_a": 0.0, "t_v": 0.0}, "distance")
    v, a, j, d = limits.as_tuple()
    if order == 2:
        t_a, t_v = trapezoid_periods(dist, v, a)
        periods = {"t_d": 0.0, "t_j": 0.0, "t_a": t_a, "t_v": t_v}
        durations, tops = [t_a, t_v, t_a], [a, 0.0, -a]
        v_cruise = a * t_a
    elif order == 3:
        t_j, t_a, t_v = jerk_periods(dist, v, a, j)
        periods = {"t_d": 0.0, "t_j": t_j, "t_a": t_a, "t_v": t_v}
        durations = [t_j, t_a, t_j, t_v, t_j, t_a, t_j]
        tops = [j, 0.0, -j, 0.0, -j, 0.0, j]
        v_cruise = j * (t_j * t_j + t_j * t_a)
    else:
        t_d, t_j, t_a, t_v = snap_periods(dist, v, a, j, d)
        periods = {"t_d": t_d, "t_j": t_j, "t_a": t_a, "t_v": t_v}
        durations = [t_d, t_j, t_d, t_a, t_d, t_j, t_d, t_v,
                     t_d, t_j, t_d, t_a, t_d, t_j, t_d]
        signs = [1, 0, -1, 0, -1, 0, 1, 0, -1, 0, 1, 0, 1, 0, -1]
        tops = [s * d for s in signs]
        v_cruise = d * (2 * t_d**3 + 3 * t_d**2 * t_j + t_d * t_j**2
                        + (t_d**2 + t_d * t_j) * t_a)
    cruise = len(durations) // 2
    coeffs = _integrate(order, durations, [sign * x for x in tops], cruise, sign * v_cruise)
    bound = _bound(order, coeffs, durations, limits)
    return Profile(order, np.asarray(durations, dtype=float), coeffs, periods, bound)


def profile_from_pieces(order: int, durations: list[float], coeffs: list[list[float]],
                        periods: dict[str, float] | None = None, bound: str = "distance"
                        ) -> Profile:
    """Rebuild a profile sent over the bus (exact: JSON floats round-trip)."""
    c = np.asarray(coeffs, dtype=float).reshape(len(durations), N_DERIVS)
    return Profile(order, np.asarray(durations, dtype=float), c, dict(periods or {}), bound)


# ---- profiles between speeds (the polynomial corner blend's lines) -------------------

def _phase(order: int, dv: float, limits: Limits) -> tuple[list[float], list[float]]:
    """Durations and top-derivative values of the time-optimal speed change by ``dv``
    (> 0, rising): the acceleration half of a rest-to-rest profile whose peak is ``dv``."""
    v, a, j, d = limits.as_tuple()
    bound = dv / a + (a / j if math.isfinite(j) else 0.0) + (j / d if math.isfinite(d) else 0.0)
    big = 16.0 * dv * bound + 1.0  # long enough that the profile cruises at dv
    if order == 2:
        return [dv / a], [a]
    if order == 3:
        t_j, t_a, _ = jerk_periods(big, dv, a, j)
        return [t_j, t_a, t_j], [j, 0.0, -j]
    t_d, t_j, t_a, _ = snap_periods(big, dv, a, j, d)
    return [t_d, t_j, t_d, t_a, t_d, t_j, t_d], [d, 0.0, -d, 0.0, -d, 0.0, d]


def change_distance(order: int, limits: Limits, v_from: float, v_to: float) -> float:
    """Distance a time-optimal speed change from ``v_from`` to ``v_to`` covers (the
    change is point-symmetric, so its mean speed is the mean of the two)."""
    if v_from == v_to:
        return 0.0
    durations, _ = _phase(order, abs(v_to - v_from), limits)
    return 0.5 * (v_from + v_to) * math.fsum(durations)


def change_time(order: int, limits: Limits, v_from: float, v_to: float) -> float:
    """Time a speed change takes beyond covering its distance at ``v_from``: what slowing
    down to ``v_to`` and back costs, per change."""
    if v_from == v_to or v_from <= 0:
        return 0.0
    durations, _ = _phase(order, abs(v_to - v_from), limits)
    t = math.fsum(durations)
    return t - 0.5 * (v_from + v_to) * t / v_from


def _largest(ok, lo: float, hi: float, rounds: int = 64) -> float:
    """The largest x in [lo, hi] with ok(x), ok monotone and ok(lo) true."""
    if ok(hi):
        return hi
    for _ in range(rounds):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def reachable_speed(order: int, limits: Limits, v0: float, dx: float) -> float:
    """The highest speed (≤ the v limit) reachable from ``v0`` within ``dx`` (≥ v0); from
    rest it is also the highest speed that can stop within ``dx``."""
    return _largest(lambda v1: change_distance(order, limits, v0, v1) <= dx, v0, limits.v)


def plan_profile_between(order: int, dx: float, limits: Limits, v0: float, v1: float
                         ) -> Profile:
    """A profile over ``dx`` > 0 that starts at speed ``v0`` and ends at ``v1`` (both
    ≤ the v limit): speed up to the highest cruise that fits, cruise, change to ``v1``;
    exact piecewise polynomial like the rest-to-rest ones.  Raises InfeasibleProfile
    when the speed change alone needs more than ``dx``."""
    if not (dx > 0 and math.isfinite(dx)):
        raise InfeasibleProfile(f"distance must be positive and finite, got {dx!r}")
    vmax = limits.v
    if not (0 <= v0 <= vmax * (1 + 1e-12) and 0 <= v1 <= vmax * (1 + 1e-12)):
        raise InfeasibleProfile(f"end speeds {v0!r}, {v1!r} outside [0, {vmax!r}]")
    v0, v1 = min(v0, vmax), min(v1, vmax)

    def total(vc: float) -> float:
        return change_distance(order, limits, v0, vc) + change_distance(order, limits, vc, v1)
    lo = max(v0, v1)
    if total(lo) > dx * (1 + 1e-12):
        raise InfeasibleProfile(f"a speed change from {v0:.6g} to {v1:.6g} needs "
                                f"{total(lo):.6g} > {dx:.6g}")
    vc = _largest(lambda v: total(v) <= dx, lo, vmax)
    durations: list[float] = []
    tops: list[float] = []
    if vc > v0:
        d_a, t_a = _phase(order, vc - v0, limits)
        durations += d_a
        tops += t_a
    cruise = len(durations)
    durations.append(max(0.0, dx - total(vc)) / vc if vc > 0 else 0.0)
    tops.append(0.0)
    if vc > v1:
        d_d, t_d = _phase(order, vc - v1, limits)
        durations += d_d
        tops += [-x for x in t_d]
    coeffs = _integrate(order, durations, tops, cruise, vc, v0)
    periods = {"v0": v0, "v1": v1, "v_cruise": vc}
    return Profile(order, np.asarray(durations, dtype=float), coeffs, periods,
                   "v" if vc >= vmax else "distance")


def top_share(limits: Limits, order: int, share: float) -> Limits:
    """``limits`` with the top derivative of ``order`` scaled by ``share``."""
    q = list(limits.as_tuple())
    q[order - 1] *= share
    return Limits(*q)
