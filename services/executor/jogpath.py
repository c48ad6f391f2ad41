"""A jog's trajectory as re-planned, and a re-plan on its way to the producer (data the
job keeps; :mod:`services.executor.jogging` makes them)."""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from motion.trajectory import TimedMove, Trajectory

KEPT_VERSIONS = 64  # a jog's re-plans kept to rewind into (a cut reaches back < 0.6 s)


class JogPath:
    """A jog's trajectory as re-planned: from each re-plan's time on, the position then
    and the moves.  A re-plan replaces the trajectory in place and what has been
    evaluated cannot be evaluated again; this can, from any time."""

    def __init__(self, origin: np.ndarray, first: TimedMove) -> None:
        self.versions: list[tuple[float, np.ndarray, list[TimedMove]]] = [
            (0.0, np.asarray(origin, float).copy(), [first])]

    def add(self, t: float, here: np.ndarray, pieces: list[TimedMove]) -> None:
        """From ``t`` on, ``pieces`` (later versions are superseded)."""
        self.versions = [v for v in self.versions if v[0] < t][-KEPT_VERSIONS:]
        self.versions.append((t, np.asarray(here, float).copy(), list(pieces)))

    @property
    def last_time(self) -> float:
        return self.versions[-1][0]

    def after(self, t: float, until: float) -> list[tuple[float, np.ndarray, list[TimedMove]]]:
        """The versions that begin in (``t``, ``until``)."""
        return [v for v in self.versions if t < v[0] < until]

    def trajectory_from(self, t: float) -> Trajectory:
        """The trajectory of the version in force at ``t``, to evaluate from ``t`` on."""
        t0, here, pieces = next(v for v in reversed(self.versions) if v[0] <= t)
        tr = Trajectory(np.zeros(3))
        tr.replace(t0, here, pieces)
        return tr


@dataclass
class Replan:
    """A jog's new motion from ``t`` on, handed to the producer (the only sender)."""
    t: float
    here: np.ndarray
    pieces: list[TimedMove]
    applied: bool = False  # False once done: the machine had passed ``t`` (or the jog ended)
    done: threading.Event = field(default_factory=threading.Event)


@dataclass
class JogState:
    """What a jog job keeps beyond a program's: its trajectory as re-planned, the re-plan
    on its way to the producer, those to swap in at their times, and the one answered
    once its cut is refilled (the re-plan, the period sent up to which)."""
    path: JogPath
    replan: Replan | None = None
    swaps: list[tuple] = field(default_factory=list)
    refill: tuple | None = None
