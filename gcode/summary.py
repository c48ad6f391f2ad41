"""What a program amounts to (pure): block count, path length, exact bounding box."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcode.blocks import Arc, Block, Dwell, Line


@dataclass
class ProgramSummary:
    blocks: int = 0
    moves: int = 0
    arcs: int = 0
    length: float = 0.0  # mm, feeds and rapids
    dwell: float = 0.0  # s
    low: list = field(default_factory=lambda: [math.inf] * 3)
    high: list = field(default_factory=lambda: [-math.inf] * 3)

    def add(self, block: Block) -> None:
        self.blocks += 1
        if isinstance(block, Line):  # plain floats: this runs at the interpreter's pace
            self.moves += 1
            self.length += math.dist(block.start, block.end)
            for i in range(3):
                a, b = block.start[i], block.end[i]
                lo, hi = (a, b) if a <= b else (b, a)
                if lo < self.low[i]:
                    self.low[i] = lo
                if hi > self.high[i]:
                    self.high[i] = hi
        elif isinstance(block, Arc):
            self.arcs += 1
            self.length += arc_length(block)
            pts = arc_extremes(block)
            self.low = np.minimum(self.low, pts.min(axis=0)).tolist()
            self.high = np.maximum(self.high, pts.max(axis=0)).tolist()
        elif isinstance(block, Dwell):
            self.dwell += block.seconds

    @property
    def bbox(self) -> tuple[list[float], list[float]] | None:
        if not all(math.isfinite(x) for x in self.low):
            return None
        return [float(x) for x in self.low], [float(x) for x in self.high]


@dataclass
class TimeBound:
    """A lower bound of any plan's cycle time (``snapcnc check`` without ``--time``):
    every move at its top speed from end to end — the feed (or the rapid velocity),
    capped by the path's velocity limit and, for a line, each axis's along its
    direction — with no time to accelerate; plus the dwells."""

    rapid: float  # mm/s
    path_v: float
    axis_v: tuple[float, float, float]
    seconds: float = 0.0

    @classmethod
    def of(cls, cfg) -> "TimeBound":
        return cls(cfg.section("machine")["rapid_velocity"], cfg.path_limits[0],
                   tuple(ax.limits[0] for ax in cfg.axes))

    def add(self, block: Block) -> None:
        if isinstance(block, Line):
            length = math.dist(block.start, block.end)
            if length <= 0:
                return
            v = min(self.rapid if block.kind == "rapid" else block.feed, self.path_v)
            for i in range(3):
                d = abs(block.end[i] - block.start[i])
                if d > 0:
                    v = min(v, self.axis_v[i] * length / d)
            self.seconds += length / v
        elif isinstance(block, Arc):
            self.seconds += arc_length(block) / min(block.feed, self.path_v)
        elif isinstance(block, Dwell):
            self.seconds += block.seconds


def arc_radius(arc: Arc) -> float:
    d = np.subtract(arc.start, arc.center)
    n = np.asarray(arc.normal)
    return float(np.linalg.norm(d - n * np.dot(d, n)))


def arc_length(arc: Arc) -> float:
    rise = float(np.dot(np.subtract(arc.end, arc.start), arc.normal))
    return math.hypot(arc_radius(arc) * arc.sweep, rise)


def arc_extremes(arc: Arc) -> np.ndarray:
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
