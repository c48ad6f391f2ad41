"""A 2-D (XY) toolpath on braille cells: the programmed path (rapids apart), the
machine's position trail and the measured (encoder) position, zoomed to fit.

Each terminal cell is a 2×4 braille dot matrix, so a 60×20 panel draws 120×80 points.
Before a program starts its path is the interpreter's preview (its ``check`` at open);
while it runs, the program's canonical blocks on the bus (lines; arcs sampled along
their sweep); the trail comes from the status telemetry.
"""
from __future__ import annotations

import math

import numpy as np
from rich.text import Text
from textual.widget import Widget

from protocol.messages import Block

BRAILLE = 0x2800
DOTS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))  # [row][col] bits
TRAIL = 4000  # trail points kept


def block_points(b: Block) -> np.ndarray:
    """XY points along a block: a line's two ends, an arc sampled every 2°."""
    if b.kind != "arc" or b.center is None:
        return np.array([b.start[:2], b.end[:2]], float)
    c, s, e = (np.asarray(v, float) for v in (b.center, b.start, b.end))
    n = np.asarray(b.normal, float)
    u = s - c - n * np.dot(s - c, n)
    r = np.linalg.norm(u)
    if r == 0:
        return np.array([s[:2], e[:2]])
    u /= r
    w = np.cross(n, u)
    sweep = float(b.sweep)
    phi = np.linspace(0.0, sweep, max(8, int(math.degrees(sweep) / 2)))
    lam = phi / sweep
    pts = c + r * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w) \
        + lam[:, None] * (e - (c + r * (math.cos(sweep) * u + math.sin(sweep) * w)))
    return pts[:, :2]


RAPID, FEED, TRAIL, HERE = 1, 2, 3, 4  # what a dot shows (the highest wins a cell)
STYLES = {0: "", RAPID: "blue", FEED: "grey50", TRAIL: "green", HERE: "bold yellow"}


class Toolpath(Widget):
    """Programmed path (feeds dim grey, rapids blue), trail (green), current position
    (bright dot)."""

    DEFAULT_CSS = "Toolpath { height: 1fr; min-height: 8; }"

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.segments: list[tuple[int, np.ndarray]] = []  # (RAPID or FEED, XY points)
        self.trail = np.zeros((0, 2))
        self.here: np.ndarray | None = None
        self.measured: np.ndarray | None = None

    def clear_path(self) -> None:
        self.segments = []
        self.trail = np.zeros((0, 2))
        self.refresh()

    def add_block(self, b: Block) -> None:
        self.segments.append((RAPID if b.kind == "rapid" else FEED, block_points(b)))
        self.refresh()

    def preview(self, polylines: list[dict]) -> None:
        """The program's path before it runs (the interpreter's ``check``: polylines of
        ``rapid`` or ``feed`` points), in place of what was drawn."""
        self.segments = [(RAPID if p["kind"] == "rapid" else FEED,
                          np.asarray(p["points"], float)[:, :2]) for p in polylines
                         if p.get("points")]
        self.trail = np.zeros((0, 2))
        self.refresh()

    def move_to(self, xy: np.ndarray, measured: np.ndarray | None) -> None:
        xy = np.asarray(xy[:2], float)
        if self.here is None or not np.array_equal(xy, self.here):
            self.trail = np.vstack((self.trail, xy))[-TRAIL:]
        self.here, self.measured = xy, measured
        self.refresh()

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        pts = [p for _, p in self.segments] + [self.trail]
        if self.here is not None:
            pts.append(self.here[None, :])
        allp = np.vstack([p for p in pts if len(p)] or [np.zeros((1, 2))])
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        span = np.maximum(hi - lo, 1.0)
        return lo - 0.05 * span, hi + 0.05 * span

    def render(self) -> Text:
        w, h = max(1, self.size.width), max(1, self.size.height)
        W, H = 2 * w, 4 * h
        lo, hi = self.bounds()
        scale = min((W - 1) / (hi[0] - lo[0]), (H - 1) / (hi[1] - lo[1]) * 1.0)
        grid = np.zeros((H, W), np.uint8)  # 0 empty, else what the dot shows

        def plot(pts: np.ndarray, value: int) -> None:
            if not len(pts):
                return
            if len(pts) > 1:  # dense along each segment: a dot per dot column or row
                d = np.diff(pts, axis=0)
                n = np.maximum(1, (np.abs(d).max(axis=1) * scale).astype(int) + 1)
                seg = np.repeat(np.arange(len(d)), n)
                frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / n[seg]
                pts = np.vstack((pts[seg] + d[seg] * frac[:, None], pts[-1:]))
            c = ((pts[:, 0] - lo[0]) * scale).round().astype(int)
            r = (H - 1 - (pts[:, 1] - lo[1]) * scale).round().astype(int)
            ok = (c >= 0) & (c < W) & (r >= 0) & (r < H)
            grid[r[ok], c[ok]] = np.maximum(grid[r[ok], c[ok]], value)

        for kind, pts in self.segments:
            plot(pts, kind)
        plot(self.trail, TRAIL)
        for p in (self.measured, self.here):
            if p is not None:
                plot(np.asarray(p[:2], float)[None, :], HERE)
        cells = grid.reshape(h, 4, w, 2)
        codes = ((cells > 0) * np.array(DOTS)[None, :, None, :]).sum(axis=(1, 3))
        tops = cells.max(axis=(1, 3))
        text = Text()
        for row in range(h):
            chars = "".join(chr(BRAILLE + c) if c else " " for c in codes[row].tolist())
            start = 0
            for col in range(1, w + 1):  # runs of one style
                if col == w or tops[row, col] != tops[row, start]:
                    text.append(chars[start:col], STYLES[int(tops[row, start])])
                    start = col
            if row < h - 1:
                text.append("\n")
        return text
