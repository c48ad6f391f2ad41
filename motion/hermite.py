"""Hermite cubic trajectories (Hermite thesis; MOTION.md §6), pure.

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

import math
from dataclasses import dataclass

import numpy as np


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
    """The lift-off, travel and set-down pieces from rest to rest."""
    t1, t2, t3 = durations
    if min(durations) <= 0:
        raise HermiteError(f"piece durations must be positive, got {durations!r}")
    k_max = 3 * (3 * t2 / t1 + 1)
    if not 3 <= K <= k_max:
        raise HermiteError(f"K = {K:g} outside [3, {k_max:.6g}] for these durations")
    dx = x_end - x_start
    dx1 = dx / (1 + K * t2 / t1 + t3 / t1)
    dx3 = dx1 * t3 / t1  # equal mean speeds on the end pieces
    dx2 = dx - dx1 - dx3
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
       7: (101.70, 72.94), 8: (113.26, 90.48)}  # EXPERIMENTS.md: v_max, a_max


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


def tables() -> dict:
    """H44 (x −200 → −350, Δt 1, 1, 1) and H62 (−100 → 100 in 4.5 s: Δt 1, 2.5, 1, the
    split under which the published K = 3 row is the constant-speed travel it must be),
    and the baselines of H61 and H62."""
    out = {"H44": [], "H62": [], "baselines": baseline_rows(), "PCH-4": []}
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
