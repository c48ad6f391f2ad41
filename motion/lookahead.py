"""The look-ahead planner (pure): straight pieces in, filtered pulse trains out, streaming.

Design (ARCHITECTURE.md, "Look-ahead"): the program's path, arcs as chords, is run as a
pulse train V(t) — each piece at its own constant velocity — through the box filters of
:mod:`motion.fir`, one kernel per stretch (a run of blendable moves between two stops the
program requires).  The kernel is sized for a velocity step of the stretch's top speed,
so a start or a stop is one step and *any* speed can stop within the kernel's length:
the window always covers the stopping distance (pitfall 5) and speed changes span move
boundaries by construction (pitfall 1).  Under jerk and snap it may instead be sized for
half that step (``STEP_SHARES``, where an estimate of the stretch's time finds it sooner:
a shorter kernel averages a curve less); starts and stops are then staircases of steps a
kernel apart (:func:`stair`), and the window is as long as such a stop.  What the planner
chooses is the speed of each piece:

1. each piece at its cap (feed, path and axis velocity, eq. 4.1);
2. at each vertex turning by θ, a corner speed v_c that keeps the filtered corner within
   the tolerance (v_c·spread·sin θ ≤ ε) and its velocity step within the kernel's
   capacity; it holds over a *zone* of ±v_c·w of path around the vertex (w = T_K/2,
   T_K where the turn exceeds 60°), so the kernel's window sees only the slow pieces;
   with no tolerance left the vertex is a stop (a rest of T_K: the moves meet at rest);
3. then the filtered motion is checked exactly — the differences of V against a, j, d
   (path and axes, :func:`motion.fir.difference_peaks`) and the distance of the filtered
   path from the programmed pieces, sampled — and the pieces under a violation are slowed
   and the plan repeated; what still fails becomes a stop, which always holds.

Streaming: pieces accumulate; every ``PLAN_EVERY`` kernels of new path time the open
window is planned as if the program stopped after its last piece, checked up to what may
be committed, and the pieces more than ``LAG`` kernels before its end are committed —
only where a stop right after them would keep every limit, so a later plan that cannot
fit falls back to that stop (a stop's path stays on the last pieces, within the tolerance
but for the averaging of a curve the kernel was already allowed), or where the plan held
to its end, whose uncommitted rest is then the fallback (the only one with staircases, whose
every plan is checked to its end).  Repairs made for a plan's hypothetical stop are
forgotten at the next plan.  Committed pulses never change
(pitfall 6); memory is the window, not the program.

Naming: positions in mm, speeds mm/s, ``tau`` path time in s (before the kernel's delay),
``eps`` a tolerance in mm.
"""
from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from motion.arcs import HelixGeometry
from motion.fir import (FilteredMove, Kernel, difference_peaks, kernel_for, precompensated,
                        pulse_knots)
from motion.profiles import Limits

STEP_ROOM = 1.1  # the kernel takes a step this much above the stretch's top speed
CORNER_ROOM = 0.95  # of the kernel's step a corner's own step may take: a hold's ramp
# composed with motion at a limit cannot fit until that motion has passed
ZONE_MARGIN = 1.0 + 1e-6  # a zone's time a hair over its width: no step shares a window
BASELINE_PIECES = 100  # at most, either side, for the curvature a kernel sees
RATE_SHARE = 0.5  # of the kernel's step capacity speed changes may use per first box
# of a, j, d a steady curve may use: its normal acceleration and a speed change's
# tangential one add in quadrature, 0.8² + 0.5² < 1 (the exact checks hold the rest)
CURVE_SHARE = 0.8
CURVE_MARGIN = 0.97  # of the curvature rule's speed (the rule is for a steady arc)
LAG = 3.0  # kernels of path time kept open behind the newest piece
PLAN_EVERY = 4.0  # kernels of new path time between two plans of the window: each plan
# covers LAG more and commits about this much (every kernel, each piece was planned about
# four times: 4 → the wandering 600 lines' snap plan 3.5 → 1.2 CPU-s, docs/lookahead.md)
REPAIRS = 16  # slow-down rounds before a violation becomes a stop
PLAIN_AFTER = 2  # rounds after which a limit still exceeded drops the curve offset there
REPAIR_POWER = 0.7  # a repair slows what the kernel saw by excess ** -REPAIR_POWER,
REPAIR_LEAST = 0.005  # and by at least this share
LEAST_SCALE = 1.0 / 16.0  # a piece the repairs would slow further stops either side instead
# (a crawl takes longer than the stops, and a window of it is long to check)
SLACK = 1.0 - 1e-9  # limits are held to within rounding
STOP_SHARE = 0.5  # beyond SHARP a corner slower than this share of its legs' speed stops
SHARP = math.radians(60.0)  # beyond this turn a corner's zone is a whole kernel wide
MIN_TURN = 1e-9  # rad: straighter than this is collinear
NEIGHBOURS = 3  # pieces kept before the context's first (its geometry)
DEVIATION_CHUNK = 1024  # samples whose candidate segments are measured at once (each up
# to CANDIDATES: a few MB)
CANDIDATES = 64  # runs of pieces searched around a filtered point, at most
AVERAGING_LEFT = 0.25  # of the kernel's averaging of a curve left once the train is moved
# out by it (:func:`motion.fir.precompensated`): the curve rules take ε / this (the exact
# checks hold the rest)
KEEP_SHARE = 0.25  # of the tolerance the averaging may still cut a curve by (a shorter path)
OFFSET_RAMP = 0.25  # of the kernel's length over which a curve's offset sets in and fades
START_LEFT = 0.05  # the same of a start or a stop on a curve, one step from rest
SIZES = 3  # speeds the kernel's size is estimated for: the pieces' fastest caps ...
SIZE_FLOOR = 0.5  # ... down to this share of the top one
STEP_SHARES = (1.0, 0.5)  # of the top speed a kernel may be sized for (below a half,
# measured slower on the benchmark programs: more steps, and slower corners)


@dataclass
class Piece:
    """A straight piece of the programmed path, with what may be spent on it."""

    start: np.ndarray
    end: np.ndarray
    speed: float  # mm/s cap: feed, path and axis velocity (eq. 4.1)
    line: int
    eps: float  # mm of deviation the filter may add here (tolerance less merge/chord error)
    unit: np.ndarray = None  # type: ignore[assignment]
    length: float = 0.0

    def __post_init__(self) -> None:
        self.start = np.asarray(self.start, dtype=float)
        self.end = np.asarray(self.end, dtype=float)
        d = self.end - self.start
        self.length = math.sqrt(float(d @ d))
        self.unit = d / self.length if self.length > 0 else np.zeros(3)


@dataclass(frozen=True)
class Unplanned:
    """A move left to the look-ahead: its geometry and speed cap (mm/s: the feed or the
    rapid velocity, within the path velocity; eq. 4.1 is applied per piece), no profile."""

    kind: str  # rapid | feed | arc
    start: np.ndarray
    end: np.ndarray
    speed: float
    order: int  # the profile's: 2 trapezoid, 3 jerk, 4 snap
    arc: Optional[HelixGeometry] = None

    @functools.cached_property
    def length(self) -> float:
        if self.arc is not None:
            return self.arc.length
        d = self.end - self.start
        return math.sqrt(float(d @ d))

    def point(self, phi: np.ndarray) -> np.ndarray:
        """Points of the arc at angles ``phi`` (the programmed end at the sweep)."""
        g = self.arc
        f = (phi / g.sweep)[:, None]
        return (g.center + g.radius * (np.cos(phi)[:, None] * g.u + np.sin(phi)[:, None] * g.w)
                + g.normal * g.rise * f + g.drift * f)


@dataclass
class Committed:
    """Pulses handed out, kept for the checks of what follows (their last ~2 kernels)."""

    start: np.ndarray  # position at the first kept pulse's start
    durations: np.ndarray
    velocities: np.ndarray
    pieces: np.ndarray  # index into LookAhead.pieces of each pulse
    tau0: float  # path time of the first kept pulse
    raw_start: np.ndarray  # the same on the programmed path (before the curve offsets)
    raw: np.ndarray  # the velocities before the curve offsets
    zero: np.ndarray  # knots (pulses + 1) where no offset may be: rests and corners


def _cut(cuts: list, ends: np.ndarray, a: float, b: float, cap: float) -> None:
    """Cap the speed at ``cap`` on the path from arc length ``a`` to ``b``: a cut
    (start, end, cap) in piece coordinates on every piece it touches (piece q spans
    ``ends[q]`` … ``ends[q + 1]``)."""
    n = len(cuts)
    i0 = max(int(np.searchsorted(ends, a, side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(ends, b, side="left")), n)
    for q in range(i0, i1):
        lo, hi = max(a, ends[q]) - ends[q], min(b, ends[q + 1]) - ends[q]
        if hi > lo:
            cuts[q].append((lo, hi, cap))


def _cut_pulses(length: float, speed: float, cuts: list) -> tuple[list, list]:
    """Durations and speeds of a piece at ``speed`` but where ``cuts`` (start, end, cap)
    cap it (in the piece's arc length)."""
    marks = sorted({0.0, length, *(c[0] for c in cuts), *(c[1] for c in cuts)})
    durations, speeds = [], []
    for s0, s1 in zip(marks[:-1], marks[1:]):
        if s1 - s0 <= 1e-12 * max(1.0, length):
            continue
        mid = 0.5 * (s0 + s1)
        vs = min([speed] + [c[2] for c in cuts if c[0] <= mid <= c[1]])
        durations.append((s1 - s0) / vs)
        speeds.append(vs)
    return durations, speeds


def _peak(values: np.ndarray) -> float:
    return float(values.max()) if values.size else 0.0


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (N, 3) to segments a→b (N, 3)."""
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    t = np.where(den > 0, np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + ab * t[:, None]
    return np.linalg.norm(p - q, axis=1)


def stair(length: float, speed: float, step: float, hold: float
          ) -> tuple[list[float], list[float]]:
    """Durations and speeds of a straight piece of ``length`` run from rest to rest at up
    to ``speed`` in steps of at most ``step``, each level held ``hold`` (a kernel and a
    hair): a kernel's window sees one step, or the top level's rise and fall together
    when it is held shorter, each then at most half a step (so their differences stay
    within one step's).  One level when ``speed`` ≤ ``step``."""
    levels: list[float] = []
    used = 0.0
    while (len(levels) + 1) * step < speed:
        level = (len(levels) + 1) * step
        if used + 2.0 * level * hold > length:
            break
        levels.append(level)
        used += 2.0 * level * hold
    base = levels[-1] if levels else 0.0
    rest = length - used
    top = min(speed, base + step)
    if rest < top * hold:
        top = min(top, max(rest / hold, base + 0.5 * step))
    durations = [hold] * len(levels) + ([rest / top] if rest > 0 else []) + [hold] * len(levels)
    speeds = levels + ([top] if rest > 0 else []) + levels[::-1]
    return durations, speeds


class LookAhead:
    """One stretch at a time: ``add`` pieces, ``stop`` where the program requires it.

    Both return ``(t0, FilteredMove)`` parts now final; ``clock`` is where the next
    stretch may start (the last part's end); ``committed`` the path time up to which the
    motion is final."""

    def __init__(self, order: int, path: Limits, axes: list[Limits],
                 origin: np.ndarray, clock: float = 0.0) -> None:
        self.order = order
        self.path, self.axes = path, axes
        # the kernel holds for the path and every axis (an axis with no limit to give,
        # 0, cannot move at all: the planner refuses its moves)
        def least(name: str) -> float:
            vals = [getattr(q, name) for q in [path] + list(axes)]
            return min([x for x in vals if x > 0] or [getattr(path, name)])
        self.bounding = Limits(least("v"), least("a"), least("j"), least("d"))
        # the kernel is sized once the first kernels' worth of pieces is known (their top
        # speed: a slow program gets a short kernel); until then the longest one counts
        self.kernel: Kernel = kernel_for(order, self.bounding.v, self.bounding)
        self.sized = False
        self.top_speed = self.bounding.v
        self.pieces: list[Piece] = []  # every piece from ``first`` on (index − first)
        self.first = 0  # global index of pieces[0]
        self.open_from = 0  # global index of the first piece not committed
        self.scale: dict[int, float] = {}  # slow-downs found by repair, by piece index
        self.corner_scale: dict[int, float] = {}  # the same, of corner speeds (by vertex)
        self.stops: set[int] = set()  # vertices after piece i that must stop
        self.plain: set[int] = set()  # pieces run without the curve offset (repairs)
        self.tau = clock  # path time where the open pieces start
        self.position = np.asarray(origin, dtype=float).copy()
        self.offset = np.zeros(3)  # position − its programmed point (a curve's offset)
        self._comp: tuple = ()  # the last plan's raw start, raw velocities, zero knots, offsets
        self.context: Optional[Committed] = None
        self.provisional_from = 0  # repairs from this piece on were for a hypothetical stop
        self.since_plan = 0.0  # path time added since the last plan (estimate)
        self.max_deviation = 0.0
        self.low_speed = math.inf  # the lowest pulse speed inside the stretch
        self.repairs = 0
        self.defer = False  # hold every piece until told (the caller compares plans)
        self.remainder: Optional[tuple] = None  # the last plan checked whole, past commits
        self._size(self.bounding.v)

    def _size(self, top_speed: float, share: float = 1.0, room: float = STEP_ROOM) -> None:
        """Choose the stretch's kernel for a velocity step of ``share`` of ``top_speed``
        (below 1, starts and stops are staircases of such steps: :func:`stair`), with
        ``room`` beyond it for the turns the kernel sees meanwhile."""
        self.top_speed = max(min(top_speed, self.bounding.v), 1e-9)
        self.share = share
        self.kernel = kernel_for(self.order, room * share * self.top_speed, self.bounding)
        lim = np.array([[q.a, q.j, q.d] for q in [self.path] + list(self.axes)])  # (4, 3)
        self.caps = lim[:, :len(self.kernel.boxes)]
        self.step_cap = self._step_cap(self.kernel)
        # a start or a stop at the top speed is one step, or a staircase of them
        self.stair_step = CORNER_ROOM * self.step_cap
        self.stairs = 0.0 < self.step_cap < self.top_speed
        # path time kept open: ``LAG`` kernels, or what a stop from the top speed takes
        # at the rate speed changes are spread by (a plan's hypothetical stop must not
        # reach back into what it commits)
        self.lag = self.kernel.length * max(
            LAG, LAG + self.top_speed / (RATE_SHARE * self.step_cap) if self.stairs else 0.0)

    def _step_cap(self, kernel: Kernel) -> float:
        """The largest velocity step ``kernel`` takes within the path's and every axis's
        limits."""
        return min([kernel.capacity(self.path)] + [kernel.capacity(a) for a in self.axes])

    # ---- the interface ---------------------------------------------------------------
    def add(self, piece: Piece) -> list[tuple[float, FilteredMove]]:
        if piece.length <= 0:
            return []
        if self.sized:
            piece.speed = min(piece.speed, self.top_speed)
        self.pieces.append(piece)
        self.since_plan += piece.length / max(piece.speed, 1e-9)
        if self.defer:
            return []
        if not self.sized:
            if self.since_plan < (LAG + 1.0) * self.kernel.length and len(self.pieces) < 4096:
                return []
            self._size_from_pieces()
        elif self.since_plan < PLAN_EVERY * self.kernel.length and len(self.pieces) < 4096:
            return []
        self.since_plan = 0.0
        return self._plan_and_commit(final=False)

    def stop(self) -> list[tuple[float, FilteredMove]]:
        """The program stops here: everything open is planned to rest and handed out."""
        if not self.sized:
            self._size_from_pieces(whole=True)
        out = self._plan_and_commit(final=True) if self.open_from < self._end else []
        self.context_break()  # the filtered motion comes to rest a kernel later
        return out

    def _size_from_pieces(self, whole: bool = False) -> None:
        """Size the kernel from the pieces known: for their top speed, as one step or a
        staircase of ``STEP_SHARES`` of it, whichever the estimate below finds sooner —
        a shorter kernel averages a curve less (its cap √(2ε/(σ²κ)) rises as 1/T_K) but
        takes more steps to start and stop.  When the pieces are the whole stretch
        (``whole``), a single step may also be sized for less than their top speed: a
        short stretch never reaches its feed.  The estimate is
        Σ L_i / min(v_i, curve cap_i, v) + stops·steps·T_K + the slow corners' zones
        (stops: the rests at corners, and the start and the stop when ``whole``)."""
        self.sized = True
        if not self.pieces:
            return
        lengths = np.array([p.length for p in self.pieces])
        caps = np.array([p.speed for p in self.pieces])
        ends = np.concatenate(([0.0], np.cumsum(lengths)))
        top = float(caps.max())
        best = (math.inf, top, 1.0)
        # pieces that do not turn need no room for turns (a hair, for rounding: a step
        # of exactly the capacity meets the limit); a turn later is the checks' to fit
        units = np.array([p.unit for p in self.pieces])
        cos = np.einsum("ij,ij->i", units[:-1], units[1:])
        room = 1.0 + 1e-6 if bool(np.all(cos >= math.cos(MIN_TURN))) else STEP_ROOM
        # the trapezoid's one box accelerates no faster in a staircase (a = Δv/T either
        # way), and its corners are slower under a shorter box: one step there
        # the trapezoid's box sized for the top speed, or for a slower one the pieces run
        # at (a short rapid before a stretch of feeds: a box for the rapid slows every
        # corner of the feeds, one for the feed slows the rapid a little; the butterfly
        # 27.562 → 27.420 s).  Not under jerk and snap: there a kernel for the feed made
        # the butterfly's first window's repairs fail to converge (a 1 % excess left
        # after 16 rounds), and its stops ran 167 s instead of 41
        sizes = sorted({float(c) for c in caps if c >= SIZE_FLOOR * top}, reverse=True) \
            if self.order == 2 else [top]
        for share, size in itertools.product(STEP_SHARES if self.order > 2 else (1.0,),
                                             sizes[:SIZES]):
            self._size(size, share, room)
            curve = self._curve_caps(self.first, self._end, lengths, ends)
            reach = np.minimum(caps, curve)
            # a start and a stop of a stretch known whole (else the pieces are a sample
            # of what is to come: a start's cost is not theirs alone), a rest at each
            # corner that stops, and the time of each slow corner's zone
            vcap, width = self._vertex_caps(self.first, self._end - 1)
            stops = (1.0 if whole else 0.0) + int(np.count_nonzero(vcap <= 0.0))
            slow = np.isfinite(vcap) & (vcap > 0.0) & (vcap < size)
            zones = float(np.sum(2.0 * width[slow] * (1.0 - vcap[slow] / size)))
            speeds = size * np.geomspace(1.0 / 256.0, 1.0, 49) \
                if whole and share == 1.0 and size == top else [size]
            for v in speeds:
                k = kernel_for(self.order, room * share * v, self.bounding)
                steps = math.ceil(v / (CORNER_ROOM * self._step_cap(k)) - 1e-9)
                t = float(np.sum(lengths / np.minimum(reach, v))) + stops * steps * k.length \
                    + zones
                if t < best[0]:
                    best = (t, float(v), share)
        self._size(best[1], best[2], room)
        for p in self.pieces:
            p.speed = min(p.speed, self.top_speed)

    @property
    def clock(self) -> float:
        return self.tau + (self.kernel.length if self.context is not None else 0.0)

    @property
    def _end(self) -> int:
        return self.first + len(self.pieces)

    def piece(self, i: int) -> Piece:
        return self.pieces[i - self.first]

    # ---- planning one window -----------------------------------------------------------
    def _vertex_caps(self, first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
        """Corner speed and zone half-width (path time) at the vertices after pieces
        first … last−1: inf where the pieces are in line, 0 where the corner stops."""
        n = last - first
        if n <= 0:
            return np.zeros(0), np.zeros(0)
        k = self.kernel
        pieces = [self.piece(i) for i in range(first, last + 1)]
        units = np.array([p.unit for p in pieces])
        eps = np.array([p.eps for p in pieces])
        speed = np.array([p.speed for p in pieces])
        theta = np.arccos(np.clip(np.einsum("ij,ij->i", units[:-1], units[1:]), -1.0, 1.0))
        e = np.minimum(eps[:-1], eps[1:])
        du = units[1:] - units[:-1]
        room = CORNER_ROOM
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.sin(theta)
            cap = np.where(s > 1e-12, e / (k.spread * s), math.inf)
            cap = np.minimum(cap, room * self.step_cap / np.maximum(
                np.linalg.norm(du, axis=1), 1e-300))
            for x in range(3):
                cx = room * self.kernel.capacity(self.axes[x]) / np.abs(du[:, x])
                cap = np.minimum(cap, np.where(np.abs(du[:, x]) > 1e-300, cx, math.inf))
        scale = np.array([self.corner_scale.get(i, 1.0) for i in range(first, last)])
        cap = cap * scale
        width = np.where(theta > SHARP, k.length, 0.5 * k.length) * ZONE_MARGIN
        stop = (e <= 0) | ((theta > SHARP) & (cap < STOP_SHARE * np.minimum(speed[:-1], speed[1:])))
        stops = np.array([i in self.stops for i in range(first, last)])
        cap = np.where(stop | stops, 0.0, cap)
        width = np.where(stop | stops, 0.0, width)
        straight = (theta <= MIN_TURN) & ~stops
        return np.where(straight, math.inf, cap), np.where(straight, 0.0, width)

    def _curve_caps(self, lo: int, hi: int, lengths: np.ndarray, ends: np.ndarray
                    ) -> np.ndarray:
        """Speed caps where short pieces sample a curve: the kernel averages the path
        over its window and pulls a curve of curvature κ in by v²σ²κ/2 (σ² the kernel's
        variance), so v ≤ √(2ε/(σ²κ)), κ ≈ turn / piece length; spread as a running
        minimum over the kernel's window of path either side (isolated corners, between
        pieces longer than a quarter window, follow the corner rule instead)."""
        n = hi - lo
        caps = np.full(n, math.inf)
        self._kappa = np.zeros(n)  # the larger curvature at each piece's ends
        self._corner = np.zeros(max(n - 1, 0), dtype=bool)  # vertices no offset crosses
        self._curve_cuts: list[list[tuple[float, float, float]]] = [[] for _ in range(n)]
        if n < 2:
            return caps
        k = self.kernel
        var = sum(t * t for t in k.boxes) / 12.0
        units = np.array([self.piece(i).unit for i in range(lo, hi)])
        eps = np.array([self.piece(i).eps for i in range(lo, hi)])
        turn = np.arccos(np.clip(np.einsum("ij,ij->i", units[:-1], units[1:]), -1.0, 1.0))
        ell = 0.5 * (lengths[:-1] + lengths[1:])
        # the curvature the kernel sees: the turn over a baseline of a quarter of its
        # window either side (CAM chords rounded to 0.1 µm turn as much by rounding as
        # by the curve; the filter averages over its window anyway)
        pts = np.array([self.piece(i).start for i in range(lo, hi)] + [self.piece(hi - 1).end])
        span = 0.25 * self.top_speed * k.length
        w = int(min(BASELINE_PIECES, max(1, round(span / max(float(np.median(lengths)),
                                                                1e-12)))))
        m = np.arange(1, n)
        # a baseline ends at a sharp corner (a rest, or the corner rule's): the curve
        # beyond it is another one
        sharp = np.flatnonzero(turn > SHARP) + 1  # their points
        left, right = np.maximum(m - w, 0), np.minimum(m + w, n)
        if sharp.size:
            i = np.searchsorted(sharp, m, side="left")
            left = np.maximum(left, np.where(i > 0, sharp[np.maximum(i - 1, 0)], 0))
            i = np.searchsorted(sharp, m, side="right")
            right = np.minimum(right, np.where(i < sharp.size,
                                               sharp[np.minimum(i, sharp.size - 1)], n))
        a_ = pts[left]
        c_ = pts[m]
        b_ = pts[right]
        u1, u2 = c_ - a_, b_ - c_
        l1, l2 = np.linalg.norm(u1, axis=1), np.linalg.norm(u2, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            cosw = np.einsum("ij,ij->i", u1, u2) / (l1 * l2)
        kappa = np.where((l1 > 0) & (l2 > 0),
                         np.arccos(np.clip(cosw, -1.0, 1.0)) / (0.5 * (l1 + l2)), turn / ell)
        kappa = np.nan_to_num(kappa, nan=0.0)
        kappa = np.where(turn > SHARP, 0.0, kappa)  # a corner's, not a curve's
        self._kappa[:-1] = kappa
        self._kappa[1:] = np.maximum(self._kappa[1:], kappa)
        e = np.minimum(eps[:-1], eps[1:])
        lim = self.bounding
        tops = (lim.a, lim.j, lim.d)[:len(k.boxes)]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            vcap = np.where(kappa > 0, CURVE_MARGIN * np.sqrt(
                2.0 * e / (AVERAGING_LEFT * var * kappa)), math.inf)
            # the steady curve's own a, j, d (κv², κ²v³, κ³v⁴) take at most CURVE_SHARE
            # of each limit, leaving the rest for speed changes and the chords' steps
            for r, q in enumerate(tops, start=1):
                vcap = np.minimum(vcap, np.where(kappa > 0, (CURVE_SHARE * q / kappa ** r)
                                                 ** (1.0 / (r + 1)), math.inf))
            # where the curvature changes (arcs of other radii or the other way round
            # meeting), the normal acceleration κv² changes by Δκ·v² within the first
            # box's window: jerk Δκv²/T1, snap Δκv²/(T1T2) — the same share of each
            change = self._curvature_change(u1, u2, l1, l2, w)
            prod = 1.0
            for r in range(1, len(tops)):
                prod *= k.boxes[r - 1]
                vcap = np.minimum(vcap, np.where(change > 0, np.sqrt(
                    CURVE_SHARE * tops[r] * prod / change), math.inf))
        dense = ell < 0.25 * np.minimum(vcap, self.top_speed) * k.length
        # a curve is made of small turns: a sharper one is a corner (the corner rule)
        curve = dense & (turn > MIN_TURN) & (turn <= SHARP)
        self._corner = (turn > MIN_TURN) & ~curve
        vcap = np.where(curve, vcap, math.inf)
        if not np.isfinite(vcap).any():
            return caps
        # vertex m sits at arc ends[m + 1]; each piece takes the lowest cap within
        # ± cap·T_K/2 of path (a running minimum, both directions)
        at = ends[1:-1]
        reach = 0.5 * np.where(np.isfinite(vcap), vcap, 0.0) * k.length
        lo_s, hi_s = at - reach, at + reach
        # pieces wholly within a vertex's reach take its cap (painted in ascending cap
        # order, each piece once); a long piece only partly within gets a cut there
        whole_from = np.searchsorted(ends, lo_s, side="left")
        whole_to = np.searchsorted(ends, hi_s, side="right") - 1
        touch_from = np.maximum(np.searchsorted(ends, lo_s, side="right") - 1, 0)
        touch_to = np.minimum(np.searchsorted(ends, hi_s, side="left"), n)
        fin = np.flatnonzero(np.isfinite(vcap))
        first, last = whole_from[fin], np.minimum(whole_to[fin], n)
        count = np.maximum(last - first, 0)
        if count.sum():  # each piece the lowest cap of the vertices reaching over it
            rows = np.repeat(np.arange(fin.size), count)
            cols = first[rows] + np.arange(int(count.sum())) - np.repeat(
                np.cumsum(count) - count, count)
            np.minimum.at(caps, cols, vcap[fin][rows])
        for side in (touch_from[fin], touch_to[fin] - 1):  # a piece only partly reached
            ok = (side >= 0) & (side < n) & ~((first <= side) & (side < last))
            q = side[ok]
            m = fin[ok]
            s0 = np.maximum(lo_s[m], ends[q]) - ends[q]
            s1 = np.minimum(hi_s[m], ends[np.minimum(q + 1, n)]) - ends[q]
            for k in np.flatnonzero(s1 > s0):
                self._curve_cuts[int(q[k])].append((float(s0[k]), float(s1[k]),
                                                    float(vcap[m[k]])))
        return caps

    @staticmethod
    def _curvature_change(u1: np.ndarray, u2: np.ndarray, l1: np.ndarray, l2: np.ndarray,
                          w: int) -> np.ndarray:
        """|Δκ| (1/mm) at each vertex: the curvature vectors (the turn of the baselines
        either side over their mean length) ``w`` vertices after and before it, apart."""
        with np.errstate(divide="ignore", invalid="ignore"):
            vec = (u2 / l2[:, None] - u1 / l1[:, None]) / (0.5 * (l1 + l2))[:, None]
        vec = np.nan_to_num(vec, nan=0.0, posinf=0.0, neginf=0.0)
        n = vec.shape[0]
        if n == 0:
            return np.zeros(0)
        m = np.arange(n)
        return np.linalg.norm(vec[np.minimum(m + w, n - 1)] - vec[np.maximum(m - w, 0)], axis=1)

    def _rate_limited(self, speed: np.ndarray, lengths: np.ndarray, first: np.ndarray,
                      rest_after: np.ndarray, from_rest: bool) -> np.ndarray:
        """Speed changes between pieces spread so that the first box's window (T1) sees
        at most ``RATE_SHARE`` (c) of the step capacity of them (forward for rises,
        backward for falls): v_i ≤ v_{i−1} + c·min(1, d_{i−1}/T1) — steps of c at least
        T1 apart, or a ramp of slope c/T1, keep the first difference within 2c, the
        capacity, and the others as a single step's; the exact checks hold what the
        turns add (it was c per whole kernel: half or less that slope under jerk and
        snap).  A start or a stop on a straight piece stays one step; on a curve,
        where one step would average the curve from one side by more than the
        tolerance, it ramps from ``first`` (a piece's speed next to a rest; inf: one
        step of any size)."""
        c = RATE_SHARE * self.step_cap
        t1 = self.kernel.boxes[0]
        v = speed.copy()
        n = v.size
        if n and from_rest:
            v[0] = min(v[0], first[0])
        for i in range(1, n):
            if rest_after[i - 1]:  # a rest a kernel long: the piece starts afresh
                v[i] = min(v[i], first[i])
                continue
            d = lengths[i - 1] / v[i - 1]
            v[i] = min(v[i], v[i - 1] + c * min(1.0, d / t1))
        if n:
            v[-1] = min(v[-1], first[-1])
        for i in range(n - 2, -1, -1):
            if rest_after[i]:
                v[i] = min(v[i], first[i])
                continue
            d = lengths[i + 1] / v[i + 1]
            v[i] = min(v[i], v[i + 1] + c * min(1.0, d / t1))
        return v

    def _pulses(self, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Durations, velocities and piece index of the pulses of pieces lo … hi−1 (the
        vertex before lo too, when committed pulses lead into it)."""
        n = hi - lo
        lengths = np.array([self.piece(i).length for i in range(lo, hi)])
        speed = np.array([self.piece(i).speed for i in range(lo, hi)])
        ends = np.concatenate(([0.0], np.cumsum(lengths)))  # arc length at piece starts
        curve = self._curve_caps(lo, hi, lengths, ends)
        # repairs scale what the caps allow, so a repair always slows the piece
        scale = np.array([self.scale.get(i, 1.0) for i in range(lo, hi)])
        speed = np.minimum(speed, curve) * scale
        # a start or stop step on a curve averages it from one side, off by about
        # κv²(σ² + μ²)/2: beyond the step that keeps that within the tolerance, it ramps
        k = self.kernel
        moment = sum(t * t for t in k.boxes) / 12.0 + k.delay ** 2
        eps = np.array([self.piece(i).eps for i in range(lo, hi)])
        with np.errstate(divide="ignore", invalid="ignore"):
            one_step = np.where(np.isfinite(curve) & (self._kappa > 0),
                                np.sqrt(2.0 * eps / (START_LEFT * self._kappa * moment)),
                                math.inf)
        # where it does not, the piece next to the rest starts the ramp of speed changes
        # (v ≤ c·min(1, d/T1) with d = L/v its own time, so v ≤ min(c, √(c·L/T1))),
        # scaled by the repairs so that they always slow it
        c = RATE_SHARE * self.step_cap
        first = np.where(speed > one_step, np.minimum(
            c, np.sqrt(c * lengths / k.boxes[0])) * scale, math.inf)
        first_vertex = lo - 1 if self.context is not None and lo - 1 >= self.first else lo
        vcap, vwidth = self._vertex_caps(first_vertex, hi - 1)
        caps = {i: (float(vcap[i - first_vertex]), float(vwidth[i - first_vertex]))
                for i in range(first_vertex, hi - 1)}
        rest_after = np.zeros(n, dtype=bool)
        if n > 1:
            rest_after[max(first_vertex, lo) - lo:n - 1] = vcap[max(lo - first_vertex, 0):] <= 0.0
        rest_after[-1] = True  # the window ends at rest
        speed = self._rate_limited(speed, lengths, first, rest_after,
                                   self.context is None)
        cuts = self._curve_cuts  # parts of long pieces near a curve, at its speed
        rests = np.zeros(n)  # a rest after piece lo + j: a stop at that vertex
        self._zoned: list[int] = []  # vertices slowed by a zone (after piece i)
        zones = []  # (from, to, speed): corner zones (their repairs are corner_scale's)
        for i in range(first_vertex, hi - 1):
            vc, width = caps[i]
            j = i - lo  # −1: the junction with the committed pulses
            near = speed[j + 1] if j < 0 else min(speed[j], speed[j + 1])
            if vc >= near:
                continue
            if vc <= 0.0:
                if j >= 0:
                    rests[j] = self.kernel.length * ZONE_MARGIN
                continue
            self._zoned.append(i)
            z = vc * width
            zones.append((ends[j + 1] - z, ends[j + 1] + z, vc))
        if self.stairs:
            self._stair_cuts(cuts, ends, np.flatnonzero(rests > 0))
        # the repairs slow a piece's curve and staircase caps with it (a stop on a tight
        # curve adds the curve's turning to a staircase's steps)
        for q in np.flatnonzero(scale < 1.0):
            cuts[q] = [(a, b, cap * scale[q]) for a, b, cap in cuts[q]]
        for a, b, vc in zones:
            _cut(cuts, ends, a, b, vc)
        # pieces run whole at their speed, as arrays; those cut (zones, curves, stairs)
        # or followed by a rest, one by one
        units = np.array([self.piece(i).unit for i in range(lo, hi)]).reshape(-1, 3)
        for q in range(n):  # a cut no lower than the piece's speed changes nothing
            if cuts[q]:
                cuts[q] = [c for c in cuts[q] if c[2] < speed[q]]
        special = [q for q in range(n) if cuts[q] or rests[q] > 0]
        dur, vel, idx = [], [], []
        prev = 0
        for q in special + [n]:
            if q > prev:
                dur.append(lengths[prev:q] / speed[prev:q])
                vel.append(units[prev:q] * speed[prev:q, None])
                idx.append(np.arange(lo + prev, lo + q, dtype=np.int64))
            if q == n:
                break
            prev = q + 1
            d_q, v_q = _cut_pulses(float(lengths[q]), float(speed[q]), cuts[q])
            if rests[q] > 0:
                d_q.append(float(rests[q]))
                v_q.append(0.0)
            dur.append(np.array(d_q))
            vel.append(units[q] * np.array(v_q)[:, None])
            idx.append(np.full(len(d_q), lo + q, dtype=np.int64))
        if not dur:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        return np.concatenate(dur), np.concatenate(vel), np.concatenate(idx)

    def _stair_cuts(self, cuts: list, ends: np.ndarray, rest_after: np.ndarray) -> None:
        """Where the window starts from rest, stops at a corner (after the pieces
        ``rest_after``) or ends, the path near it capped as a staircase (:func:`stair`):
        level k·step over k·step·hold of path, a kernel's time at that level."""
        step, hold = self.stair_step, self.kernel.length * ZONE_MARGIN
        edges = [(ends[j + 1], side) for j in rest_after for side in (-1.0, 1.0)]
        edges.append((ends[-1], -1.0))
        if self.context is None:
            edges.append((0.0, 1.0))
        reach, k = 0.0, 1
        while k * step < self.top_speed:
            width = k * step * hold
            for at, side in edges:
                a, b = sorted((at + side * reach, at + side * (reach + width)))
                _cut(cuts, ends, a, b, k * step)
            reach += width
            k += 1

    def _assemble(self, lo: int, hi: int):
        """Context pulses + the window's: (start, tau0, durations, velocities, pieces,
        index of the first window pulse).  The window's pulses are moved out where the
        path curves, so that the filter's averaging brings them back onto it
        (:func:`motion.fir.precompensated`), and stretched in time where that would take
        them past the path's or an axis's velocity."""
        d, raw, idx = self._pulses(lo, hi)
        zero = self._zero_knots(raw, idx, lo)
        c = self.context
        if c is None:
            start, tau0, f = self.position, self.tau, 0
            raw_start = self.position - self.offset
            fixed = self.position[None, :]
        else:
            start, tau0, f = c.start, c.tau0, c.durations.size
            raw_start = c.raw_start
            fixed = c.start + np.concatenate((np.zeros((1, 3)), np.cumsum(
                c.velocities * c.durations[:, None], axis=0)))
            zero[0] |= bool(c.zero[-1])
            zero = np.concatenate((c.zero[:-1], zero))
            d = np.concatenate((c.durations, d))
            raw = np.concatenate((c.raw, raw))
            idx = np.concatenate((c.pieces, idx))
        if not d.size:
            self._comp = (raw_start, raw, zero, np.zeros((1, 3)))
            return start, tau0, d, raw, idx, f
        eps = np.array([self.piece(int(i)).eps for i in np.clip(idx, self.first,
                                                                  self._end - 1)])
        keep = KEEP_SHARE * np.minimum(np.r_[eps[:1], eps], np.r_[eps, eps[-1:]])
        v, applied = precompensated(self.kernel, raw_start, d, raw, zero, f, fixed,
                                    OFFSET_RAMP * self.kernel.length, keep)
        ratio = np.linalg.norm(v[f:], axis=1) / self.path.v
        for x, ax in enumerate(self.axes):
            if ax.v > 0:
                ratio = np.maximum(ratio, np.abs(v[f:, x]) / ax.v)
        over = np.flatnonzero(ratio > 1.0) + f
        if over.size:
            r = ratio[over - f]
            d, v, raw = d.copy(), v.copy(), raw.copy()
            d[over] *= r
            v[over] /= r[:, None]
            raw[over] /= r[:, None]
        self._comp = (raw_start, raw, zero, applied)
        return start, tau0, d, v, idx, f

    def _zero_knots(self, v: np.ndarray, idx: np.ndarray, lo: int) -> np.ndarray:
        """Knots (pulses + 1) of the window's train where it may take no curve offset:
        its ends, either side of a rest or of a piece repairs left ``plain``, and the
        corners (vertices the curve rules do not take for a curve's, or slowed by a
        corner's zone)."""
        zero = np.zeros(v.shape[0] + 1, dtype=bool)
        zero[0] = zero[-1] = True
        rest = ~np.any(v != 0.0, axis=1)
        if self.plain:
            rest |= np.isin(idx, list(self.plain))
        zero[:-1] |= rest
        zero[1:] |= rest
        if v.shape[0] > 1:
            vertex = idx[:-1] - lo  # the knot between pulses m and m + 1
            corner = self._corner.copy()
            zoned = np.array(self._zoned, dtype=np.int64) - lo
            corner[zoned[(zoned >= 0) & (zoned < corner.size)]] = True
            turn = (idx[1:] != idx[:-1]) & (vertex >= 0) & (vertex < corner.size)
            zero[1:-1][turn] |= corner[vertex[turn]]
        return zero

    def _violations(self, start, tau0, d, v, idx, first_new: int):
        """(path time relative to tau0, excess ratio > 1) wherever a limit or the
        tolerance is exceeded, and the sampled deviation (times, distances)."""
        knots = pulse_knots(d)
        t_from = knots[first_new]
        bad = self._limit_excess(d, v, t_from)
        self._limit_times = {t for t, _ in bad}
        dev, t_dev, eps_at = self._deviation(start, d, v, idx, t_from)
        allowed = eps_at * SLACK + 1e-12
        over = dev > allowed
        bad.extend(zip(t_dev[over].tolist(), (dev[over] / allowed[over]).tolist()))
        return bad, (t_dev, dev)

    def _deviation(self, start, d, v, idx, t_from: float):
        """Distance of the filtered path (sampled) from the programmed pieces nearby."""
        k = self.kernel
        move = FilteredMove(start, k, d, v, np.zeros(d.size), self.path)
        knots = pulse_knots(d)
        span = knots[-1] + k.length
        step = min(1e-3, k.length / 16.0)
        t = np.arange(t_from, span, step)
        # the instants a corner is passed (the train's vertex times, delayed by the mean)
        t = np.unique(np.concatenate((t, knots[knots >= t_from] + k.delay, [span])))
        t = t[(t >= t_from) & (t <= span)]
        run_of, run_a, run_b, eps = self._geometry()
        if run_a.shape[0] == 1:  # one straight run: the filter averages along it
            return np.zeros(t.size), t, np.full(t.size, np.inf)
        pos = move.displacement(t, 1)[0].T + start
        eps_at = np.full(t.size, np.inf)
        # the nearest programmed point, pieces in line taken as one run (searching only
        # some runs gives an upper bound of the true distance: never too lenient); the
        # filtered point lies across the path from the train's point at the *filtered
        # arc length* (the train's own arc length through the same boxes, on a grid of
        # ``step``), so the runs within a margin of that arc length are searched — the
        # ones a window's average can be near, also where it stops from speed over many
        # short pieces
        speed = np.linalg.norm(v, axis=1)
        arc = np.concatenate(([0.0], np.cumsum(speed * d)))
        grid = np.arange(t[0] - k.length - step, t[-1] + step, step)
        s_f = np.interp(grid, knots, arc)
        for box in k.boxes:
            area = np.concatenate(([0.0], np.cumsum(0.5 * (s_f[1:] + s_f[:-1]) * step)))
            s_f = (area - np.interp(grid - box, grid, area, left=0.0)) / box
        s_f = np.interp(t, grid, s_f)
        margin = 2.0 * float(eps.max()) + step * float(speed.max()) if eps.size else 0.0
        pulse = np.clip(np.searchsorted(arc, s_f, side="right") - 1, 0, d.size - 1)
        pid = np.clip(idx[pulse], self.first, self._end - 1) - self.first
        for off in (-1, 0, 1):
            eps_at = np.minimum(eps_at, eps[np.clip(pid + off, 0, eps.size - 1)])
        run = lambda x: run_of[np.clip(idx[np.clip(np.searchsorted(arc, x, side="right") - 1,
                                                     0, d.size - 1)], self.first,
                                        self._end - 1) - self.first]
        last = run_a.shape[0] - 1
        r_lo = np.maximum(run(s_f - margin) - 1, 0)
        r_hi = np.minimum(run(s_f + margin) + 1, last)
        mid = run(s_f)
        r_lo = np.maximum(r_lo, mid - CANDIDATES // 2)
        r_hi = np.minimum(r_hi, mid + CANDIDATES // 2)
        count = r_hi - r_lo + 1
        best = np.zeros(t.size)
        for lo in range(0, t.size, DEVIATION_CHUNK):  # (bounded memory)
            hi = min(lo + DEVIATION_CHUNK, t.size)
            c = count[lo:hi]
            sample = np.repeat(np.arange(hi - lo), c)
            first = np.cumsum(c) - c
            q = r_lo[lo:hi][sample] + np.arange(int(c.sum())) - np.repeat(first, c)
            dist = _segment_distance(pos[lo + sample], run_a[q], run_b[q])
            best[lo:hi] = np.minimum.reduceat(dist, first)
        return best, t, eps_at

    def _geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The pieces kept as runs of pieces in line (one segment each): the run of each
        piece, the runs' starts and ends, and each piece's tolerance (cached)."""
        key = (self.first, len(self.pieces))
        if getattr(self, "_geo_key", None) != key:
            starts = np.array([p.start for p in self.pieces]).reshape(-1, 3)
            ends = np.array([p.end for p in self.pieces]).reshape(-1, 3)
            units = np.array([p.unit for p in self.pieces]).reshape(-1, 3)
            cos = np.einsum("ij,ij->i", units[:-1], units[1:])
            new_run = np.concatenate(([True], cos < math.cos(MIN_TURN) - 1e-15))
            run_of = np.cumsum(new_run) - 1
            first = np.flatnonzero(new_run)
            last = np.append(first[1:] - 1, len(self.pieces) - 1)
            self._geo = (run_of, starts[first], ends[last],
                         np.array([p.eps for p in self.pieces]))
            self._geo_key = key
        return self._geo

    def _repair(self, bad: list[tuple[float, float]], tau_knots: np.ndarray,
                idx: np.ndarray, lo: int, rounds: int) -> None:
        """Slow the pieces the kernel saw around each violation, by its excess — each
        piece, and each corner zone, by the largest slow-down any violation asks of it
        this round (after ``REPAIRS`` rounds, make their vertices stops)."""
        k = self.kernel
        n = idx.size
        t = np.array([b_[0] for b_ in bad])
        f = np.clip(np.array([b_[1] for b_ in bad]) ** -REPAIR_POWER, 0.5, 1.0 - REPAIR_LEAST)
        a = np.maximum(np.searchsorted(tau_knots, t - k.length, side="right") - 1, 0)
        b = np.minimum(np.maximum(np.searchsorted(tau_knots, t, side="right"), 1), n)
        # a rest that ended before t isolates what came before it; rests themselves are
        # no one's speed
        resting = self._resting
        last_rest = np.maximum.accumulate(np.where(resting, np.arange(n), -1))
        ended = np.minimum(np.searchsorted(tau_knots, t, side="right") - 2, b - 1)
        r = np.where(ended >= 0, last_rest[np.clip(ended, 0, n - 1)], -1)
        a = np.minimum(np.where(r >= a, r + 1, a), b - 1)
        count = b - a
        v = np.repeat(np.arange(t.size), count)  # (violation, pulse) pairs
        q = a[v] + np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        moving = ~resting[q]
        any_moving = np.zeros(t.size, dtype=bool)
        any_moving[v[moving]] = True
        keep = moving | ~any_moving[v]
        v, piece = v[keep], idx[q[keep]].astype(np.int64)
        # a corner zone that fails is slowed once; after that it stops (slowing a zone
        # stretches it in time, which a stop bounds)
        zoned = np.array(sorted(set(self._zoned)), dtype=np.int64)
        if zoned.size:
            first_seen = np.full(t.size, np.iinfo(np.int64).max)
            np.minimum.at(first_seen, v, piece)
            cand_v = np.concatenate((v, np.arange(t.size)))
            cand = np.concatenate((piece, first_seen - 1))
            hit = np.isin(cand, zoned) & (cand >= lo - 1)
            for i in np.unique(cand[hit]).tolist():
                if rounds >= REPAIRS // 2:
                    self.stops.add(i)
                else:  # the zone keeps its time: only its speed drops
                    self.corner_scale[i] = self.corner_scale.get(i, 1.0) * float(
                        f[cand_v[hit][cand[hit] == i]].min())
        mine = piece >= lo
        if not mine.any():  # only committed pulses are involved: stop right after them
            self.stops.add(lo - 1)
            return
        # a limit the slow-downs do not bring back: the offset's own velocity changes,
        # where a curve's speed steps (a staircase on a tight curve)
        if rounds >= PLAIN_AFTER:
            limit = np.isin(t, np.array(sorted(self._limit_times)))
            self.plain.update(np.unique(piece[mine & limit[v]]).tolist())
        pieces = np.unique(piece[mine])
        least = np.full(pieces.size, 1.0)
        np.minimum.at(least, np.searchsorted(pieces, piece[mine]), f[v[mine]])
        for i, f_i in zip(pieces.tolist(), least.tolist()):
            scale = self.scale.get(i, 1.0) * f_i
            if rounds >= REPAIRS or scale < LEAST_SCALE:
                self.stops.add(i)
                self.stops.add(i - 1)
            else:
                self.scale[i] = scale

    def _plan(self, lo: int, hi: int, until: Optional[float]):
        """Plan pieces lo … hi−1 after the context (stopping after hi−1), repairing until
        every check up to path time ``until`` holds (None: up to the last ``lag`` less a
        kernel); None when ``REPAIRS`` rounds were not enough.  The plan's last item says
        whether it holds to its end (no check failed anywhere)."""
        for rounds in range(REPAIRS + 4):
            if self.context is not None and lo - 1 >= self.first and \
                    self._vertex_caps(lo - 1, lo)[0][0] <= 0.0 and \
                    not self._context_rests():
                if self.remainder is not None:
                    return None  # the committed motion goes on by the last plan's end
                self.context_break()
            start, tau0, d, v, idx, first_new = self._assemble(lo, hi)
            bad, (t_dev, devs) = self._violations(start, tau0, d, v, idx, first_new)
            whole = not bad
            stop_at = until if until is not None else \
                pulse_knots(d)[-1] - self.lag + self.kernel.length
            bad = [b_ for b_ in bad if b_[0] <= stop_at]
            if not bad:
                return start, tau0, d, v, idx, first_new, (t_dev, devs), whole
            self.repairs += 1
            self._resting = ~np.any(v != 0.0, axis=1)
            self._repair(bad, pulse_knots(d), idx, lo, rounds)
        return None

    def _plan_stops(self, lo: int, hi: int):
        """Every piece on its own, from rest to rest: within the limits, as rests a
        kernel long keep the pieces apart and a window sees at most one piece's start
        and stop — each within the kernel's step on its own, or together when the piece
        is run at no more than half of it (a piece shorter than a kernel in time)."""
        self.stops.update(range(lo - 1, hi))
        self.context_break()
        dur, vel, idx = [], [], []
        hold = self.kernel.length * ZONE_MARGIN
        for i in range(lo, hi):
            p = self.piece(i)
            length, unit = p.length, p.unit
            if i == lo and np.any(self.offset):  # back from a curve's offset
                gap = p.end - self.position
                length = float(np.linalg.norm(gap))
                unit = gap / length if length > 0 else np.zeros(3)
            ds, vs = stair(length, p.speed, self.stair_step, hold)
            dur += ds + [hold]
            vel += [unit * v for v in vs] + [np.zeros(3)]
            idx += [i] * (len(ds) + 1)
        d, v_ = np.array(dur[:-1]), np.array(vel[:-1]).reshape(-1, 3)
        self._comp = (self.position, v_, np.ones(d.size + 1, dtype=bool),
                      np.zeros((d.size + 1, 3)))
        return (self.position, self.tau, d, v_, np.array(idx[:-1], dtype=np.int64), 0,
                (np.zeros(0), np.zeros(0)), True)

    def _context_rests(self) -> bool:
        """The committed pulses end with a rest a kernel long (a stop already made)."""
        c = self.context
        return c is not None and c.durations.size > 0 and \
            not np.any(c.velocities[-1]) and c.durations[-1] >= self.kernel.length

    def context_break(self) -> None:
        """Stop after the committed pulses: the new ones start a kernel later, from rest."""
        if self.context is not None:
            self.context = None
            self.tau += self.kernel.length

    def _plan_and_commit(self, final: bool) -> list[tuple[float, FilteredMove]]:
        """Plan the open window; hand out what is final.  Short of ``final`` the plan's
        stop after its last piece is hypothetical: only what may be committed is
        checked, and repairs near its end are forgotten at the next plan."""
        lo, hi = self.open_from, self._end
        if lo >= hi:
            return []
        self._forget_provisional()
        # a staircase's stop cannot follow the committed motion at once: every plan is
        # then checked to its end, the one that may be followed when the next cannot fit
        until = math.inf if final or self.stairs else None
        out: list[tuple[float, FilteredMove]] = []
        plan = self._plan(lo, hi, until)
        if plan is None and self.remainder is not None:
            out += self._commit_remainder()  # the last plan, to its stop
            lo = self.open_from
            if lo >= hi:
                return out
            plan = self._plan(lo, hi, until)
        if plan is None and self.context is not None:
            self.context_break()  # stop after what is committed (the commit rule held)
            plan = self._plan(lo, hi, until)
        if plan is None:
            plan = self._plan_stops(lo, hi)
        start, tau0, d, v, idx, first_new, (t_dev, devs), whole = plan
        knots = pulse_knots(d)
        new_idx = idx[first_new:]
        applied = self._comp[3]
        n = new_idx.size if final else self._commit_count(start, d, v, idx, first_new, whole)
        # repairs within two kernels of the plan's end answered its hypothetical stop
        tail = int(np.searchsorted(knots, knots[-1] - self.lag + self.kernel.length)) - 1
        self.provisional_from = hi if final else \
            int(idx[min(max(tail, first_new), idx.size - 1)])
        if n <= 0:
            if whole and not final:
                self.remainder = (d[first_new:], v[first_new:], new_idx, _peak(devs),
                                  applied[-1])
            return out
        committed_until = knots[first_new + n] + self.kernel.length
        seen = devs[t_dev <= committed_until]
        dev = float(seen.max()) if seen.size else 0.0
        self.max_deviation = max(self.max_deviation, dev)
        self.remainder = (d[first_new + n:], v[first_new + n:], new_idx[n:],
                          _peak(devs[t_dev > knots[first_new + n]]), applied[-1]) \
            if whole and not final and n < new_idx.size else None
        out += self._commit(d[first_new:first_new + n], v[first_new:first_new + n],
                            new_idx[:n], dev, applied[first_new + n])
        self._keep_context(start, tau0, d, v, idx, first_new + n)
        self._forget()
        return out

    @property
    def last_piece(self) -> int:
        return self._end - 1

    def rest_on_remainder(self) -> list[tuple[float, FilteredMove]]:
        """Stop after the last piece as the last plan did (it covers every piece and held
        to its end): its rest committed, nothing planned."""
        return self._commit_remainder()

    def _commit_remainder(self) -> list[tuple[float, FilteredMove]]:
        """Commit the rest of the last plan checked whole: it ends at rest after the
        pieces it knew, from where the stretch starts afresh."""
        d, v, idx, dev, offset = self.remainder
        self.remainder = None
        self.max_deviation = max(self.max_deviation, dev)
        out = self._commit(d, v, idx, dev, offset)
        # the stretch starts afresh a kernel later (with or without a context kept)
        self.context = None
        self.tau += self.kernel.length
        self._forget()
        return out

    def _commit_count(self, start, d, v, idx, first_new: int, whole: bool) -> int:
        """How many of the window's pulses become final: whole pieces ending more than
        ``LAG`` kernels before the window's end, where the plan holds to its end
        (``whole``: the rest of it is the fallback if the next plan cannot fit) or a stop
        right after them would keep every limit and the tolerance (then that stop is:
        it rests where the curve's offset put the train)."""
        knots = pulse_knots(d)
        horizon = knots[-1] - self.lag
        new_idx = idx[first_new:]
        ends = np.flatnonzero(np.diff(new_idx) != 0)  # the last pulse of a piece
        ends = ends[knots[first_new + ends + 1] <= horizon]
        if whole and ends.size:
            return int(ends[-1]) + 1
        for e in ends[::-1][:8]:
            n = int(e) + 1
            m = first_new + n
            tail = knots[m] - 1.5 * self.kernel.length
            if self._limit_excess(d[:m], v[:m], tail):
                continue
            dev, _, eps_at = self._deviation(start, d[:m], v[:m], idx[:m], tail)
            if np.all(dev <= eps_at * SLACK + 1e-12):
                return n
        return 0

    def _limit_excess(self, d, v, t_from: float) -> list[tuple[float, float]]:
        """(path time, ratio > 1) wherever a difference of the train exceeds its limit,
        path or any axis, from ``t_from`` on."""
        out: list[tuple[float, float]] = []
        for r, (t, val) in enumerate(difference_peaks(d, v, self.kernel, t_from)):
            if not t.size:
                continue
            ratio = np.linalg.norm(val, axis=1) / (self.caps[0, r] * SLACK)
            for i in range(3):
                ratio = np.maximum(ratio, np.abs(val[:, i]) / (self.caps[1 + i, r] * SLACK))
            over = ratio > 1.0
            out.extend(zip(t[over].tolist(), ratio[over].tolist()))
        return out

    def _commit(self, d, v, idx, dev: float, offset: np.ndarray
                ) -> list[tuple[float, FilteredMove]]:
        """Hand out pulses as a part starting at the current path time (``offset``: the
        curve's offset where they end)."""
        if not d.size:
            return []
        moving = np.linalg.norm(v, axis=1)
        if (moving > 0).any():
            self.low_speed = min(self.low_speed, float(moving[moving > 0].min()))
        lines = np.array([self.piece(int(i)).line for i in idx])
        part = FilteredMove(self.position, self.kernel, d, v, lines, self.path, dev)
        t0 = self.tau
        self.position = part.end
        self.offset = np.array(offset, dtype=float)
        self.tau = t0 + part.span
        self.open_from = int(idx[-1]) + 1
        return [(t0, part)]

    def _forget_provisional(self) -> None:
        """Forget repairs made for a hypothetical stop (pieces from ``provisional_from``)."""
        cut = self.provisional_from
        self.scale = {i: s for i, s in self.scale.items() if i < cut}
        self.corner_scale = {i: s for i, s in self.corner_scale.items() if i < cut}
        self.stops = {i for i in self.stops if i < cut}
        self.plain = {i for i in self.plain if i < cut}
        self.provisional_from = self._end

    def _keep_context(self, start, tau0, d, v, idx, upto: int) -> None:
        """Keep the last two kernels of committed pulses for the next window's checks."""
        knots = pulse_knots(d[:upto])
        keep_from = int(np.searchsorted(knots, knots[-1] - 2.0 * self.kernel.length,
                                        side="right")) - 1
        keep_from = max(keep_from, 0)
        pos = start + np.sum(v[:keep_from] * d[:keep_from, None], axis=0)
        raw_start, raw, zero, _ = self._comp
        raw_pos = raw_start + np.sum(raw[:keep_from] * d[:keep_from, None], axis=0)
        self.context = Committed(pos, d[keep_from:upto].copy(), v[keep_from:upto].copy(),
                                 idx[keep_from:upto].copy(), tau0 + knots[keep_from],
                                 raw_pos, raw[keep_from:upto].copy(),
                                 zero[keep_from:upto + 1].copy())

    def _forget(self) -> None:
        """Drop pieces neither open nor seen by the context (bounded memory)."""
        keep = self.open_from
        if self.context is not None and self.context.pieces.size:
            keep = min(keep, int(self.context.pieces.min()))
        keep = max(self.first, keep - NEIGHBOURS)
        if keep > self.first:
            del self.pieces[:keep - self.first]
            self.first = keep
            self.scale = {i: s for i, s in self.scale.items() if i >= keep}
            self.corner_scale = {i: s for i, s in self.corner_scale.items() if i >= keep - 1}
            self.stops = {i for i in self.stops if i >= keep - 1}
            self.plain = {i for i in self.plain if i >= keep}
