"""Soft limits (pure): the box a programmed move sweeps, against each axis's travel.

A line sweeps the box of its two ends; an arc or helix the box of its points, sampled
densely along the sweep (a chord of 1/4096 turn misses at most r·3e-7 of the extreme).
Blended corners stay inside the programmed segments' hull, so checking the programmed
geometry bounds the motion too.
"""
from __future__ import annotations

import math

import numpy as np

AXES = ("x", "y", "z")
ARC_SAMPLES = 4096  # per full turn


def extent(start, end, arc: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) point per axis of a line, or of an arc given its ``center``,
    ``normal`` and ``sweep`` (radians)."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    pts = [start, end]
    if arc is not None:
        from motion.arcs import HelixGeometry
        g = HelixGeometry.build(start, arc["center"], arc["normal"], arc["sweep"], end)
        n = max(16, int(math.ceil(ARC_SAMPLES * g.sweep / (2 * math.pi))))
        phi = np.linspace(0.0, g.sweep, n + 1)
        lam = phi / g.sweep
        p = (g.center[:, None] + g.radius * (np.cos(phi) * g.u[:, None]
                                             + np.sin(phi) * g.w[:, None])
             + g.normal[:, None] * g.rise * lam + g.drift[:, None] * lam)
        pts += [p.min(axis=1), p.max(axis=1)]
    stack = np.vstack(pts)
    return stack.min(axis=0), stack.max(axis=0)


def outside(lo: np.ndarray, hi: np.ndarray, travel: list[tuple[float, float]]
            ) -> str | None:
    """Which axis the box leaves its travel on, and by how much (None: inside)."""
    for axis, (a, b), low, high in zip(AXES, travel, lo, hi):
        if low < a - 1e-9:
            return f"{axis} reaches {low:.4f} mm, below its travel {a:g} mm"
        if high > b + 1e-9:
            return f"{axis} reaches {high:.4f} mm, beyond its travel {b:g} mm"
    return None


def move_outside(start, end, arc: dict | None, travel: list[tuple[float, float]]
                 ) -> str | None:
    """Why a programmed line or arc would leave the travel (None: it stays inside)."""
    lo, hi = extent(start, end, arc)
    return outside(lo, hi, travel)
