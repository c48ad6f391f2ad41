"""What a program amounts to (pure): block count, path length, exact bounding box, a
lower bound of its cycle time, and a preview of its path (bounded in size)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcode.blocks import Arc, Block, Dwell, Line
from gcode.plain import LineRun


@dataclass
class ProgramSummary:
    blocks: int = 0
    moves: int = 0
    arcs: int = 0
    length: float = 0.0  # mm, feeds and rapids
    dwell: float = 0.0  # s
    low: list = field(default_factory=lambda: [math.inf] * 3)
    high: list = field(default_factory=lambda: [-math.inf] * 3)

    def add(self, block: Block | LineRun) -> None:
        if isinstance(block, LineRun):
            return self.add_run(block)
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

    def add_run(self, run: LineRun) -> None:
        """A run of plain lines at once (its moves as :meth:`add` takes them one by one;
        the length summed in another order, so equal to its last bits)."""
        if not run.moves:
            return
        self.blocks += run.moves
        self.moves += run.moves
        self.length += float(np.sqrt(((run.end - run.start) ** 2).sum(axis=1)).sum())
        self.low = np.minimum(self.low, np.minimum(run.start.min(axis=0),
                                                   run.end.min(axis=0))).tolist()
        self.high = np.maximum(self.high, np.maximum(run.start.max(axis=0),
                                                     run.end.max(axis=0))).tolist()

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

    def add(self, block: Block | LineRun) -> None:
        if isinstance(block, LineRun):
            return self.add_run(block)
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

    def add_run(self, run: LineRun) -> None:
        """A run of plain lines at once, as :meth:`add` takes each of its moves."""
        if not run.moves:
            return
        delta = np.abs(run.end - run.start)
        length = np.sqrt((delta ** 2).sum(axis=1))
        v = np.minimum(np.where(run.rapid, self.rapid, run.feed), self.path_v)
        with np.errstate(divide="ignore"):
            for i in range(3):
                v = np.minimum(v, np.where(delta[:, i] > 0, self.axis_v[i] * length / delta[:, i],
                                           np.inf))
        self.seconds += float((length / v).sum())


def arc_radius(arc: Arc) -> float:
    d = np.subtract(arc.start, arc.center)
    n = np.asarray(arc.normal)
    return float(np.linalg.norm(d - n * np.dot(d, n)))


def arc_length(arc: Arc) -> float:
    rise = float(np.dot(np.subtract(arc.end, arc.start), arc.normal))
    return math.hypot(arc_radius(arc) * arc.sweep, rise)


def _arc_frame(arc: Arc):
    """(centre, normal, unit radial at the start, direction of travel there, radius,
    rise along the normal); the radial and the direction are None for a zero radius."""
    n = np.asarray(arc.normal, dtype=float)
    c = np.asarray(arc.center, dtype=float)
    u = np.subtract(arc.start, c)
    u -= n * np.dot(u, n)
    r = float(np.linalg.norm(u))
    rise = float(np.dot(np.subtract(arc.end, arc.start), n))
    if r == 0:
        return c, n, None, None, 0.0, rise
    u /= r
    return c, n, u, np.cross(n, u), r, rise


def arc_points(arc: Arc, step: float) -> np.ndarray:
    """Points along the arc (or helix) at most ``step`` rad apart, its ends exact."""
    c, n, u, v, r, rise = _arc_frame(arc)
    if u is None:
        return np.array([arc.start, arc.end], dtype=float)
    t = np.linspace(0.0, arc.sweep, max(2, int(math.ceil(arc.sweep / step)) + 1))
    pts = c + r * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v) \
        + n * (rise * t / arc.sweep)[:, None]
    pts[0], pts[-1] = arc.start, arc.end
    return pts


def arc_extremes(arc: Arc) -> np.ndarray:
    """Start, end and every axis-aligned extreme the arc passes (exact, not sampled)."""
    c, n, u, v, r, rise = _arc_frame(arc)
    pts = [arc.start, arc.end]
    if u is None:
        return np.array(pts)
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


PREVIEW_POINTS = 4000  # at most, in a path preview (a UI draws it on a few thousand dots)
PREVIEW_STEP = math.radians(5.0)  # an arc's points in a preview at most this far apart


@dataclass
class PathPreview:
    """The programmed path as polylines of one kind each (``rapid`` or ``feed``: arcs
    sampled), about ``PREVIEW_POINTS`` points: when more come, every run keeps every
    other point (and its ends), so the memory is bounded on a program of any length (past
    ``PREVIEW_POINTS`` runs — rapids and feeds alternating that often — the rest is left
    out: ``truncated``)."""

    runs: list = field(default_factory=list)  # [kind, [points]]
    points: int = 0
    truncated: bool = False  # more runs than points allowed: the rest is left out

    def add(self, block: Block) -> None:
        if self.truncated:
            return
        if isinstance(block, Line):
            kind, pts = ("rapid" if block.kind == "rapid" else "feed"), [block.start,
                                                                         block.end]
        elif isinstance(block, Arc):
            kind, pts = "feed", arc_points(block, PREVIEW_STEP).tolist()
        else:
            return
        last = self.runs[-1] if self.runs else None
        if last is not None and last[0] == kind and last[1][-1] == list(pts[0]):
            last[1].extend(list(p) for p in pts[1:])
            self.points += len(pts) - 1
        else:
            self.runs.append([kind, [list(p) for p in pts]])
            self.points += len(pts)
        while self.points > 2 * PREVIEW_POINTS:
            if len(self.runs) > PREVIEW_POINTS:  # (thinning keeps each run's ends)
                self.truncated = True
                return
            self._thin()

    def _thin(self) -> None:
        self.points = 0
        for run in self.runs:
            pts = run[1]
            if len(pts) > 2:
                run[1] = pts[:-1:2] + [pts[-1]]
            self.points += len(run[1])

    def polylines(self) -> list[dict]:
        """The runs, ``PREVIEW_POINTS`` points at most, as plain data (JSON)."""
        while self.points > PREVIEW_POINTS and any(len(r[1]) > 2 for r in self.runs):
            self._thin()
        return [{"kind": k, "points": [[float(x) for x in p] for p in pts]}
                for k, pts in self.runs]
