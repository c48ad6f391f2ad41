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
from motion.moves import LineMove

WINDOW = 0.05  # s each side of a sample in which its nearest reference point is sought
REF_STEP = 2.5e-4  # s between reference polyline points (12.5 µm apart at 50 mm/s)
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
    raise TypeError(f"no tangent for {type(move).__name__}")


def corners(moves: list, axes: list[int], min_turn: float = MIN_TURN) -> np.ndarray:
    """Programmed junctions (K, len(axes)) between consecutive moves whose paths, seen in
    the plane of ``axes``, turn by more than ``min_turn`` (a move with no motion in that
    plane, a plunge, makes no corner there)."""
    out = []
    for a, b in zip(moves, moves[1:]):
        ta, tb = tangents(a)[1][axes], tangents(b)[0][axes]
        na, nb = float(np.linalg.norm(ta)), float(np.linalg.norm(tb))
        if na < 1e-9 or nb < 1e-9:
            continue
        if math.acos(max(-1.0, min(1.0, float(ta @ tb) / (na * nb)))) > min_turn:
            out.append(np.asarray(b.start, float)[axes])
    return np.array(out).reshape(-1, len(axes))


def _nearest(points: np.ndarray, poly: np.ndarray, allowed: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point (N, C) to the segments of polyline ``poly`` (M, C) that
    ``allowed`` (N, M-1) permits, and the nearest point on them."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    ap = points[:, None, :] - a[None, :, :]
    u = np.einsum("nij,ij->ni", ap, ab) / np.where(den > 0, den, 1.0)
    u = np.clip(u, 0.0, 1.0)
    foot = a[None] + u[..., None] * ab[None]
    off = points[:, None] - foot
    d2 = np.where(allowed, np.einsum("nij,nij->ni", off, off), np.inf)
    best = np.argmin(d2, axis=1)
    rows = np.arange(len(points))
    return np.sqrt(d2[rows, best]), foot[rows, best]


def contour_errors(path_times: np.ndarray, path: np.ndarray, times: np.ndarray,
                   reference: np.ndarray, quantized: np.ndarray, measured: np.ndarray,
                   corner_points: np.ndarray, *, window: float = WINDOW,
                   radius: float = CORNER_RADIUS, chunk: int = 64) -> ContourErrors:
    """Errors of ``measured`` (N, C) at ``times`` (increasing): ``path`` (M, C) is the
    reference polyline at ``path_times`` (increasing, evenly spaced), ``reference`` and
    ``quantized`` (N, C) the free and the commanded positions at ``times``;
    ``corner_points`` (K, C) in the same axes."""
    times = np.asarray(times, float)
    contour = np.zeros(len(times))
    foot = np.zeros_like(measured, dtype=float)
    step = float(path_times[1] - path_times[0]) if len(path_times) > 1 else 1.0
    seg_t = path_times[:-1]
    for lo in range(0, len(times), chunk):
        hi = min(lo + chunk, len(times))
        j0 = max(0, int(np.searchsorted(seg_t, times[lo] - window - step)))
        j1 = min(len(seg_t), int(np.searchsorted(seg_t, times[hi - 1] + window + step)) + 1)
        if j1 <= j0:  # a single reference point: the distance to it
            contour[lo:hi] = np.linalg.norm(measured[lo:hi] - path[-1:], axis=1)
            foot[lo:hi] = path[-1]
            continue
        near = np.abs(seg_t[None, j0:j1] - times[lo:hi, None]) <= window + step
        contour[lo:hi], foot[lo:hi] = _nearest(measured[lo:hi], path[j0:j1 + 1], near)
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
