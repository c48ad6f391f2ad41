"""The Hermite thesis's baselines: 4-3-4 and 3-5-3 polynomial trajectories (Appendix A4).

Three polynomial segments in their own local times, through four points, at rest (zero v
and a) at both ends, positions given at the two inner points, v and a continuous there:
14 conditions for the 5 + 4 + 5 (4-3-4) or 4 + 6 + 4 (3-5-3) coefficients, one linear
system.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import polynomial as P


def _row(n: list[int], off: np.ndarray, seg: int, k: int, t: float) -> np.ndarray:
    r = np.zeros(int(off[-1]))
    for m in range(k, n[seg]):
        r[off[seg] + m] = math.factorial(m) / math.factorial(m - k) * t ** (m - k)
    return r


def segments(points: list[float], times: list[float], degrees: tuple[int, int, int]
             ) -> list[np.ndarray]:
    """Coefficients (lowest power first, local time) of each segment."""
    n = [d + 1 for d in degrees]
    off = np.concatenate(([0], np.cumsum(n)))
    rows, rhs = [], []
    last = len(degrees) - 1
    for k, val in ((0, points[0]), (1, 0.0), (2, 0.0)):
        rows.append(_row(n, off, 0, k, 0.0))
        rhs.append(val)
    for k, val in ((0, points[-1]), (1, 0.0), (2, 0.0)):
        rows.append(_row(n, off, last, k, times[last]))
        rhs.append(val)
    for i in range(last):
        rows += [_row(n, off, i, 0, times[i]), _row(n, off, i + 1, 0, 0.0)]
        rhs += [points[i + 1], points[i + 1]]
        for k in (1, 2):
            rows.append(_row(n, off, i, k, times[i]) - _row(n, off, i + 1, k, 0.0))
            rhs.append(0.0)
    c = np.linalg.solve(np.array(rows), np.array(rhs))
    return [c[off[i]:off[i + 1]] for i in range(len(degrees))]


def _extreme(coeffs: np.ndarray, T: float, fn) -> float:
    cand = [0.0, T]
    d = P.polyder(coeffs)
    if len(d) > 1 and np.any(d):
        cand += [float(r.real) for r in np.roots(d[::-1]) if abs(r.imag) < 1e-9
                 and 0 < r.real < T]
    return fn(P.polyval(np.array(cand), coeffs))


def extremes(segs: list[np.ndarray], times: list[float]) -> dict[str, float]:
    """Exact v_min, v_max and max |a| (from the roots of the next derivative)."""
    v = [P.polyder(s) for s in segs]
    a = [P.polyder(s, 2) for s in segs]
    return {"v_min": min(_extreme(c, T, np.min) for c, T in zip(v, times)),
            "v_max": max(_extreme(c, T, np.max) for c, T in zip(v, times)),
            "a_max": max(max(abs(_extreme(c, T, np.min)), abs(_extreme(c, T, np.max)))
                         for c, T in zip(a, times))}


def sampled_extremes(segs: list[np.ndarray], times: list[float], dt: float
                     ) -> dict[str, float]:
    """The same read off samples every ``dt`` s of the whole trajectory."""
    knots = np.concatenate(([0.0], np.cumsum(times)))
    t = np.arange(0.0, knots[-1] + 1e-9, dt)
    v, a = np.zeros_like(t), np.zeros_like(t)
    for i, s in enumerate(segs):
        m = (t >= knots[i]) & (t <= knots[i + 1])
        v[m] = P.polyval(t[m] - knots[i], P.polyder(s))
        a[m] = P.polyval(t[m] - knots[i], P.polyder(s, 2))
    return {"v_min": float(v.min()), "v_max": float(v.max()), "a_max": float(np.abs(a).max())}
