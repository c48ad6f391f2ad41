"""What a program amounts to (pure): block count, path length, exact bounding box."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.interpreter.blocks import ArcMove, Block, Dwell, LineMove


@dataclass
class ProgramSummary:
    blocks: int = 0
    moves: int = 0
    arcs: int = 0
    length: float = 0.0  # mm, feeds and rapids
    dwell: float = 0.0  # s
    low: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    high: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))

    def add(self, block: Block) -> None:
        self.blocks += 1
        if isinstance(block, LineMove):
            self.moves += 1
            self.length += math.dist(block.start, block.end)
            self._extend(np.array([block.start, block.end]))
        elif isinstance(block, ArcMove):
            self.arcs += 1
            self.length += arc_length(block)
            self._extend(arc_extremes(block))
        elif isinstance(block, Dwell):
            self.dwell += block.seconds

    def _extend(self, pts: np.ndarray) -> None:
        self.low = np.minimum(self.low, pts.min(axis=0))
        self.high = np.maximum(self.high, pts.max(axis=0))

    @property
    def bbox(self) -> tuple[list[float], list[float]] | None:
        if not np.all(np.isfinite(self.low)):
            return None
        return self.low.tolist(), self.high.tolist()


def arc_radius(arc: ArcMove) -> float:
    d = np.subtract(arc.start, arc.center)
    n = np.asarray(arc.normal)
    return float(np.linalg.norm(d - n * np.dot(d, n)))


def arc_length(arc: ArcMove) -> float:
    rise = float(np.dot(np.subtract(arc.end, arc.start), arc.normal))
    return math.hypot(arc_radius(arc) * arc.sweep, rise)


def arc_extremes(arc: ArcMove) -> np.ndarray:
    """Start, end and every axis-aligned extreme the arc passes (exact, not sampled)."""
    n = np.asarray(arc.normal, dtype=float)
    c = np.asarray(arc.center, dtype=float)
    u = np.subtract(arc.start, c)
    u -= n * np.dot(u, n)
    r = float(np.linalg.norm(u))
    pts = [arc.start, arc.end]
    if r == 0:
        return np.array(pts)
    u /= r
    v = np.cross(n, u)  # the direction of travel at the start
    rise = float(np.dot(np.subtract(arc.end, arc.start), n))
    for axis in range(3):
        # position along axis: c + r(cos t · u + sin t · v): extremes where tan t = v/u
        if abs(u[axis]) < 1e-15 and abs(v[axis]) < 1e-15:
            continue
        t0 = math.atan2(v[axis], u[axis])
        for t in (t0, t0 + math.pi):
            t %= 2 * math.pi
            while t <= arc.sweep:
                pts.append(c + r * (math.cos(t) * u + math.sin(t) * v)
                           + n * rise * t / arc.sweep)
                t += 2 * math.pi
    return np.array(pts, dtype=float)
