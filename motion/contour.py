"""What the thesis measured (ch. 6): reference, quantised reference and encoder position,
time-aligned, and the errors between them.  Pure functions on arrays.

- **Contour error**: the distance from each measured point to the reference path (the
  free, unquantised trajectory in the encoder axes' plane), searched among the reference
  points within ``window`` seconds of the sample, so that where a path crosses itself
  (the butterfly) a sample is not measured against another pass.  The reference is a
  polyline at ``ref_step`` seconds; the distance is to its segments.
- **Tracking error**: the thesis's "instantaneous error", the root of the summed squared
  per-axis differences between the quantised reference and the measured position at the
  same instant.  It includes the lag along the path, which the contour error does not.
- **Corner error area**: ∫ e ds, the area between the measured and the reference paths,
  over the stretch of the reference path within ``radius`` of each corner, a programmed
  junction that turns by more than ``min_turn``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np

from motion.arcs import ArcMove
from motion.fir import FilteredMove
from motion.moves import LineMove
from motion.polyblend import PolyMove, derivative

WINDOW = 0.02  # s each side of a sample where its nearest reference point is sought
# (the plant lags by about 1 ms)
REF_STEP = 5e-4  # s between reference polyline points: 25 µm apart at 50 mm/s, whose
# chords stray 0.08 µm from a 1 mm radius
CORNER_RADIUS = 1.0  # mm about a corner counted in its error area
MIN_TURN = math.radians(30.0)  # a junction turning by more is a corner


@dataclass(frozen=True)
class ContourErrors:
    times: np.ndarray  # (N,) s
    reference: np.ndarray  # (N, C) mm, the free trajectory
    quantized: np.ndarray  # (N, C) mm, the commanded steps
    measured: np.ndarray  # (N, C) mm, the encoders
    contour: np.ndarray  # (N,) mm
    tracking: np.ndarray  # (N,) mm
    corner_areas: np.ndarray  # (K,) mm², one per corner

    def summary(self) -> dict:
        def stats(e: np.ndarray) -> dict:
            return ({"rms": float(np.sqrt(np.mean(e * e))), "max": float(e.max())}
                    if len(e) else {"rms": 0.0, "max": 0.0})
        areas = self.corner_areas
        return {"samples": len(self.times), "contour": stats(self.contour),
                "tracking": stats(self.tracking), "corners": len(areas),
                "corner_area_mean": float(areas.mean()) if len(areas) else 0.0,
                "corner_area_max": float(areas.max()) if len(areas) else 0.0}


def tangents(move) -> tuple[np.ndarray, np.ndarray]:
    """Unit path tangents at a move's start and end."""
    if isinstance(move, LineMove):
        return move.unit, move.unit
    if isinstance(move, ArcMove):
        k, hz = move.sweep / move.length, move.rise / move.length
        c, s = math.cos(move.sweep), math.sin(move.sweep)
        end = move.radius * k * (-s * move.u + c * move.w) + hz * move.normal
        start = move.radius * k * move.w + hz * move.normal
        return start / np.linalg.norm(start), end / np.linalg.norm(end)
    if isinstance(move, PolyMove):
        d1 = derivative(move.poly, 1)
        start, end = d1[:, 1], d1.sum(axis=1)
        return start / np.linalg.norm(start), end / np.linalg.norm(end)
    if isinstance(move, _Straight):
        return move.unit, move.unit
    raise TypeError(f"no tangent for {type(move).__name__}")


@dataclass(frozen=True)
class _Straight:
    """One pulse of a look-ahead part: the programmed piece it runs along."""
    start: np.ndarray
    unit: np.ndarray


def _pieces(moves: list) -> list:
    """The moves, a look-ahead part (motion.fir) split into its moving pulses."""
    out = []
    for m in moves:
        if isinstance(m, FilteredMove):
            pos = m.start.copy()
            for d, w in zip(m.durations, m.velocities):
                speed = float(np.linalg.norm(w))
                if speed > 0:
                    out.append(_Straight(pos.copy(), w / speed))
                pos = pos + w * d
        else:
            out.append(m)
    return out


def corners(moves: list, axes: list[int], min_turn: float = MIN_TURN) -> np.ndarray:
    """Programmed corners (K, len(axes)): junctions between consecutive moves whose
    paths, seen in the plane of ``axes``, turn by more than ``min_turn`` (a move with no
    motion in that plane, a plunge, makes no corner there), and the corners polynomial
    blends round."""
    out = [np.asarray(m.corner, float)[axes] for m in moves if isinstance(m, PolyMove)]
    moves = _pieces(moves)
    for a, b in zip(moves, moves[1:]):  # (a polynomial blend's ends are tangent)
        ta, tb = tangents(a)[1][axes], tangents(b)[0][axes]
        na, nb = float(np.linalg.norm(ta)), float(np.linalg.norm(tb))
        if na < 1e-9 or nb < 1e-9:
            continue
        if math.acos(max(-1.0, min(1.0, float(ta @ tb) / (na * nb)))) > min_turn:
            out.append(np.asarray(b.start, float)[axes])
    return np.array(out).reshape(-1, len(axes))


def _nearest(points: np.ndarray, a: np.ndarray, b: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point (N, C) to the nearest of its own segments a->b (N, K, C),
    and the nearest point on them."""
    ab = b - a
    den = np.einsum("nkc,nkc->nk", ab, ab)
    u = np.einsum("nkc,nkc->nk", points[:, None, :] - a, ab) / np.where(den > 0, den, 1.0)
    foot = a + np.clip(u, 0.0, 1.0)[..., None] * ab
    off = points[:, None, :] - foot
    d2 = np.einsum("nkc,nkc->nk", off, off)
    best = np.argmin(d2, axis=1)
    rows = np.arange(len(points))
    return np.sqrt(d2[rows, best]), foot[rows, best]


def contour_errors(path_times: np.ndarray, path: np.ndarray, times: np.ndarray,
                   reference: np.ndarray, quantized: np.ndarray, measured: np.ndarray,
                   corner_points: np.ndarray, *, window: float = WINDOW,
                   radius: float = CORNER_RADIUS, chunk: int = 4096) -> ContourErrors:
    """Errors of ``measured`` (N, C) at ``times`` (increasing): ``path`` (M, C) is the
    reference polyline at ``path_times`` (evenly spaced from 0), ``reference`` and
    ``quantized`` (N, C) the free and the commanded positions at ``times``;
    ``corner_points`` (K, C) in the same axes."""
    times = np.asarray(times, float)
    measured = np.asarray(measured, float)
    path = np.concatenate((path, path[-1:]))  # a last, empty segment: M >= 2 points
    step = float(path_times[1] - path_times[0]) if len(path_times) > 1 else 1.0
    span = int(math.ceil(window / step))
    offsets = np.arange(-span, span + 1)
    last = len(path) - 2  # the last segment's index
    contour = np.zeros(len(times))
    foot = np.zeros_like(measured)
    for lo in range(0, len(times), chunk):
        t = times[lo:lo + chunk]
        centre = np.rint(t / step).astype(np.int64)
        idx = np.clip(centre[:, None] + offsets[None, :], 0, last)
        contour[lo:lo + chunk], foot[lo:lo + chunk] = _nearest(
            measured[lo:lo + chunk], path[idx], path[idx + 1])
    tracking = np.linalg.norm(measured - quantized, axis=1)
    areas = _corner_areas(foot, contour, np.asarray(corner_points, float), radius)
    return ContourErrors(times, reference, quantized, measured, contour, tracking, areas)


def _corner_areas(foot: np.ndarray, contour: np.ndarray, corner_points: np.ndarray,
                  radius: float) -> np.ndarray:
    """∫ e ds over the reference within ``radius`` of each corner (trapezoid rule along the
    sequence of nearest reference points)."""
    if len(foot) < 2 or not len(corner_points):
        return np.zeros(len(corner_points))
    ds = np.linalg.norm(np.diff(foot, axis=0), axis=1)
    mid = 0.5 * (contour[1:] + contour[:-1])
    centre = 0.5 * (foot[1:] + foot[:-1])
    out = []
    for c in corner_points:
        near = np.linalg.norm(centre - c[None, :], axis=1) <= radius
        out.append(float(np.sum(mid[near] * ds[near])))
    return np.array(out)
