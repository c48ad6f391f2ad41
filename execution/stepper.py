"""Trajectory -> per-period step counts (pure), on the path clock, and what the reference did.

Entry k carries the steps from t = k·T_s to t = (k+1)·T_s; the position is evaluated
exactly at the period boundaries and rounded as an absolute, so the steps sum to the
rounded end point with no drift.  Times are k·T_s from an integer k, never accumulated.
The trajectory is evaluated at the path time τ(t) of :class:`motion.timescale.PathClock`
(τ = t until the operator holds or overrides the feed) and its derivatives composed
with the clock's, so the limits are checked on the motion the machine is sent.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from motion.profiles import DERIVATIVES
from motion.steps import absolute_steps, step_increments
from motion.timescale import PathClock, compose
from motion.trajectory import TimedMove, Trajectory

HISTORY = 8192  # status samples kept (one per ``HISTORY_EVERY`` periods)
HISTORY_EVERY = 8
REWIND_PERIODS = 65536  # how far back production can be rewound (8 s at 125 µs)


class Stepper:
    def __init__(self, origin: np.ndarray, steps_per_mm: np.ndarray, period_s: float,
                 chunk: int = 4096) -> None:
        self.trajectory = Trajectory(origin)
        self.clock = PathClock()
        self.steps_per_mm = np.asarray(steps_per_mm, dtype=float)
        self.period_s = period_s
        self.chunk = chunk
        self.next_period = 0  # the next entry to produce
        self.last_abs = absolute_steps(np.asarray(origin, float)[:, None],
                                       self.steps_per_mm)[:, 0]
        self.origin_steps = self.last_abs.copy()
        self.max_abs = np.zeros((4, 3))  # |v|, |a|, |j|, |snap| per axis at sample times
        self.path_max = np.zeros(4)  # the same, of the vector magnitudes
        self.position = np.asarray(origin, dtype=float).copy()
        self.velocity = np.zeros(3)
        self.tau = 0.0  # path time at the end of the last entry produced
        # (period, τ, x, v, a, j, snap per axis) every HISTORY_EVERY periods, for status
        self.history = np.zeros((HISTORY, 17))
        self.history_n = 0
        self.abs_log: list[tuple[int, np.ndarray]] = []  # (first period, absolute steps)

    def add(self, piece: TimedMove) -> None:
        self.trajectory.append(piece)

    def count_until(self, tau_limit: float, count: int, crossing: bool = False,
                    offset: int = 0) -> int:
        """How many of the ``count`` entries after the next ``offset`` end at path time
        ≤ ``tau_limit`` (``crossing``: and the first one past it, to reach an end)."""
        t = (self.next_period + offset + 1 + np.arange(count)) * self.period_s
        tau = self.clock.at(t)[0]
        n = int(np.searchsorted(tau, tau_limit + 1e-9 * max(1.0, abs(tau_limit)),
                                side="right"))
        return min(count, n + 1) if crossing and n < count else n

    def periods_until(self, t: float, limit: int = 1 << 26) -> int:
        """Entries until the path time reaches ``t`` (at rate 1: floor(t/T_s) − k); at
        most ``limit`` (a held clock never gets there)."""
        total, block = 0, 4096
        while total < limit:
            k = self.count_until(t, block, offset=total)
            total += k
            if k < block:
                break
        return min(total, limit)

    def produce(self, count: int) -> tuple[int, np.ndarray]:
        """The next ``count`` entries: (first period, step counts (3, count) int16)."""
        first = self.next_period
        parts = []
        for lo in range(0, count, self.chunk):
            n = min(self.chunk, count - lo)
            k = np.arange(first + lo + 1, first + lo + 1 + n)
            parts.append(self._steps_at(k))
        self.next_period += count
        self.clock.prune(self.next_period * self.period_s - REWIND_PERIODS * self.period_s)
        return first, (np.concatenate(parts, axis=1) if parts
                       else np.zeros((3, 0), dtype=np.int16))

    def skip(self, count: int) -> None:
        """``count`` periods pass with the axes held (a dwell entry covers them); at rate 1
        the path clock moves on with them."""
        self.next_period += count
        self.tau = float(self.clock.at(np.array([self.next_period * self.period_s]))[0, 0])

    def remaining(self) -> int:
        """Entries left to reach the end of the trajectory (at rate 1)."""
        end = int(math.ceil(self.trajectory.end_time / self.period_s - 1e-9))
        return max(0, end - self.next_period)

    def state_at(self, period: int) -> np.ndarray:
        """The latest status sample at or before ``period``: (period, τ, x, v, a, j, snap
        per axis) — what the machine is doing now, not what is being produced."""
        n = min(self.history_n, HISTORY)
        if n == 0:
            return np.concatenate(([0, self.tau], self.position, np.zeros(12)))
        rows = self.history[:n] if self.history_n <= HISTORY else np.roll(
            self.history, -(self.history_n % HISTORY), axis=0)
        i = int(np.searchsorted(rows[:, 0], period, side="right")) - 1
        return rows[max(i, 0)]

    def _steps_at(self, k: np.ndarray) -> np.ndarray:
        t = k * self.period_s
        d = self.clock.at(t)
        state = compose(self.trajectory.evaluate(d[0]), d)  # (5, 3, N)
        np.maximum(self.max_abs, np.abs(state[1:]).max(axis=2), out=self.max_abs)
        np.maximum(self.path_max, np.linalg.norm(state[1:], axis=1).max(axis=1),
                   out=self.path_max)
        self.position, self.velocity = state[0, :, -1].copy(), state[1, :, -1].copy()
        self.tau = float(d[0, -1])
        self._record(k, d[0], state)
        absolute = absolute_steps(state[0], self.steps_per_mm)
        inc = step_increments(absolute, self.last_abs)
        self.last_abs = absolute[:, -1]
        self.abs_log.append((int(k[0]) - 1, absolute))
        while len(self.abs_log) > 2 and self.abs_log[1][0] < k[0] - REWIND_PERIODS:
            self.abs_log.pop(0)
        return inc

    def rewind(self, period: int, rebuild: Callable[[float], Trajectory]) -> None:
        """Back to the end of entry ``period`` − 1 (the machine's ring ends there; what
        came after was cut): the trajectory (``rebuild``: the one to evaluate from a path
        time on), the clock, the steps and the status history as they were then, so
        production continues from there exactly."""
        if period >= self.next_period:
            return
        t = period * self.period_s
        self.clock.truncate(t)
        tau = float(self.clock.at(np.array([t]))[0, 0])
        self.trajectory = rebuild(tau)
        self.last_abs = self._abs_at(period)
        self.next_period, self.tau = period, tau
        state = self.trajectory.evaluate(np.array([tau]), 2)
        self.position, self.velocity = state[0, :, 0].copy(), np.zeros(3)
        n = min(self.history_n, HISTORY)
        if n:  # drop the status rows of the periods cut
            rows = (self.history_n - 1 - np.arange(n)) % HISTORY  # newest first
            newer = self.history[rows, 0] > period
            self.history_n -= n if newer.all() else int(np.argmin(newer))

    def _abs_at(self, period: int) -> np.ndarray:
        """Absolute steps after ``period`` entries, from the log of what was produced."""
        if period == 0:
            return self.origin_steps.copy()
        for first, absolute in reversed(self.abs_log):
            if first <= period - 1 < first + absolute.shape[1]:
                return absolute[:, period - 1 - first].copy()
        raise RuntimeError(f"cannot rewind to period {period}: no longer logged")

    def _record(self, k: np.ndarray, tau: np.ndarray, state: np.ndarray) -> None:
        pick = np.flatnonzero(k % HISTORY_EVERY == 0)[-HISTORY:]
        if not pick.size:
            return
        rows = np.column_stack([k[pick], tau[pick]] + [state[r][:, pick].T for r in range(5)])
        idx = (self.history_n + np.arange(len(rows))) % HISTORY
        self.history[idx] = rows
        self.history_n += len(rows)

    def violations(self, axis_limits: np.ndarray, path_limits: np.ndarray,
                   rel: float = 1e-6, order: int = 4) -> list[str]:
        """Limits the sampled reference exceeded (relative slack ``rel`` for rounding),
        up to the derivative ``order`` the job's profiles limit (a trapezoid limits v, a)."""
        out = []
        for r, name in enumerate(DERIVATIVES[:order]):
            for i, axis in enumerate("xyz"):
                if self.max_abs[r, i] > axis_limits[r, i] * (1 + rel):
                    out.append(f"{axis} |{name}| {self.max_abs[r, i]:.6g} > "
                               f"{axis_limits[r, i]:.6g}")
            if self.path_max[r] > path_limits[r] * (1 + rel):
                out.append(f"path |{name}| {self.path_max[r]:.6g} > {path_limits[r]:.6g}")
        return out
