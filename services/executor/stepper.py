"""Trajectory -> per-period step counts (pure), and what the reference did.

Entry k carries the steps from t = k·T_s to t = (k+1)·T_s; the position is evaluated
exactly at the period boundaries and rounded as an absolute, so the steps sum to the
rounded end point with no drift.  Times are k·T_s from an integer k, never accumulated.
"""
from __future__ import annotations

import math

import numpy as np

from motion.steps import absolute_steps, step_increments
from motion.trajectory import TimedMove, Trajectory

DERIVS = ("v", "a", "j", "d")


class Stepper:
    def __init__(self, origin: np.ndarray, steps_per_mm: np.ndarray, period: float,
                 chunk: int = 4096) -> None:
        self.trajectory = Trajectory(origin)
        self.steps_per_mm = np.asarray(steps_per_mm, dtype=float)
        self.period = period
        self.chunk = chunk
        self.next_period = 0  # the next entry to produce
        self.last_abs = absolute_steps(np.asarray(origin, float)[:, None],
                                       self.steps_per_mm)[:, 0]
        self.origin_steps = self.last_abs.copy()
        self.max_abs = np.zeros((4, 3))  # |v|, |a|, |j|, |snap| per axis at sample times
        self.path_max = np.zeros(4)  # the same, of the vector magnitudes
        self.position = np.asarray(origin, dtype=float).copy()
        self.velocity = np.zeros(3)

    def add(self, piece: TimedMove) -> None:
        self.trajectory.append(piece)

    def periods_until(self, t: float) -> int:
        """Entries whose end time lies at or before ``t``."""
        return max(0, int(math.floor(t / self.period + 1e-9)) - self.next_period)

    def produce(self, count: int) -> tuple[int, np.ndarray]:
        """The next ``count`` entries: (first period, step counts (3, count) int16)."""
        first = self.next_period
        parts = []
        for lo in range(0, count, self.chunk):
            n = min(self.chunk, count - lo)
            k = np.arange(first + lo + 1, first + lo + 1 + n)
            parts.append(self._steps_at(k * self.period))
        self.next_period += count
        return first, (np.concatenate(parts, axis=1) if parts
                       else np.zeros((3, 0), dtype=np.int16))

    def skip(self, count: int) -> None:
        """``count`` periods pass with the axes held (a dwell entry covers them)."""
        self.next_period += count

    def remaining(self) -> int:
        """Entries left to reach the end of the trajectory."""
        end = int(math.ceil(self.trajectory.end_time / self.period - 1e-9))
        return max(0, end - self.next_period)

    def _steps_at(self, t: np.ndarray) -> np.ndarray:
        state = self.trajectory.evaluate(t)  # (5, 3, N)
        np.maximum(self.max_abs, np.abs(state[1:]).max(axis=2), out=self.max_abs)
        np.maximum(self.path_max, np.linalg.norm(state[1:], axis=1).max(axis=1),
                   out=self.path_max)
        self.position, self.velocity = state[0, :, -1].copy(), state[1, :, -1].copy()
        absolute = absolute_steps(state[0], self.steps_per_mm)
        inc = step_increments(absolute, self.last_abs)
        self.last_abs = absolute[:, -1]
        return inc

    def violations(self, axis_limits: np.ndarray, path_limits: np.ndarray,
                   rel: float = 1e-6, order: int = 4) -> list[str]:
        """Limits the sampled reference exceeded (relative slack ``rel`` for rounding),
        up to the derivative ``order`` the job's profiles limit (a trapezoid limits v, a)."""
        out = []
        for r, name in enumerate(DERIVS[:order]):
            for i, axis in enumerate("xyz"):
                if self.max_abs[r, i] > axis_limits[r, i] * (1 + rel):
                    out.append(f"{axis} |{name}| {self.max_abs[r, i]:.6g} > "
                               f"{axis_limits[r, i]:.6g}")
            if self.path_max[r] > path_limits[r] * (1 + rel):
                out.append(f"path |{name}| {self.path_max[r]:.6g} > {path_limits[r]:.6g}")
        return out
