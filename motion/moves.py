"""Straight 3-D moves with path and per-axis limits (snap-limited thesis §4.1).

The 1-D profile is planned along the path length s and axis i sits at start_i + û_i·s(t);
this equals the seed's principal-axis construction (eqs. 4.2-4.8) and is simpler.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motion.profiles import Limits, Profile, plan_profile

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class LineMove:
    """A planned straight move: start point, unit direction and its 1-D profile."""

    start: np.ndarray  # (3,) mm
    unit: np.ndarray  # (3,)
    length: float  # mm
    profile: Profile
    limits: Limits  # the path limits after eq. 4.1 and the feed cap

    @property
    def duration(self) -> float:
        return self.profile.duration

    @property
    def end(self) -> np.ndarray:
        return self.start + self.unit * self.length

    def displacement(self, tau: np.ndarray, nderiv: int = 5) -> np.ndarray:
        """Axis displacement from ``start`` and its derivatives at local times: (nderiv, 3, N)."""
        s = self.profile.evaluate(tau, nderiv)  # (nderiv, N)
        return s[:, None, :] * self.unit[None, :, None]


def line_limits(unit: np.ndarray, path: Limits, axes: list[Limits]) -> Limits:
    """Eq. 4.1: each path limit q becomes min(q, min_i q_i/|û_i|) over the moving axes."""
    out = list(path.as_tuple())
    for u, ax in zip(unit.tolist(), axes):
        u = abs(u)
        if u > 0:
            out = [min(q, qa / u) for q, qa in zip(out, ax.as_tuple())]
    return Limits(*out)


def plan_line(start: np.ndarray, end: np.ndarray, order: int | str, path: Limits,
              axes: list[Limits], feed: float = math.inf) -> LineMove:
    """Plan a rest-to-rest line from ``start`` to ``end`` at most at ``feed`` mm/s;
    ``order``: a profile order, or any profile name of :mod:`motion.families`."""
    start = np.asarray(start, dtype=float)
    delta = np.asarray(end, dtype=float) - start
    dx, dy, dz = delta.tolist()
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    unit = delta / length if length > 0 else np.zeros(3)
    lim = line_limits(unit, path, axes)
    if feed < lim.v:
        lim = Limits(feed, lim.a, lim.j, lim.d)
    return LineMove(start, unit, length, plan_path(order, length, lim), lim)


def plan_path(order: int | str, length: float, lim: Limits):
    """The 1-D profile along the path: an order (2–4) or a profile name."""
    if isinstance(order, str):
        from motion.families import plan_1d
        return plan_1d(order, length, lim)
    return plan_profile(order, length, lim)
