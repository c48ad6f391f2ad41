"""The coprocessor and its plant, as plain data and functions (no I/O, no clock).

The ring holds ``buffer_entries`` 16-byte entries (protocol.frames.ENTRY).  ``write``
fills free entries and marks them ready; ``execute`` runs the oldest ready entries in
order (executing, then free) and returns the encoder samples taken meanwhile.  The plant
of this slice is ideal: the carriage is exactly where the summed steps put it.  Encoders
read the carriage position (not the steps) at their own resolution.
"""
from __future__ import annotations

import numpy as np

from protocol import frames


class Overrun(RuntimeError):
    """More entries were written than the ring has free: the producer ignored its credits."""


class Machine:
    def __init__(self, buffer_entries: int, steps_per_mm: np.ndarray,
                 encoder_axes: list[int], counts_per_mm: np.ndarray,
                 sample_every: int) -> None:
        self.ring = np.zeros(buffer_entries, dtype=frames.ENTRY)
        self.head = 0  # next entry to execute
        self.ready = 0  # ready entries from head on
        self.steps_per_mm = np.asarray(steps_per_mm, dtype=float)
        self.encoder_axes = list(encoder_axes)
        self.counts_per_mm = np.asarray(counts_per_mm, dtype=float)
        self.sample_every = sample_every
        self.reset_job(np.zeros(3, dtype=np.int64))

    def reset_job(self, origin_steps: np.ndarray) -> None:
        self.origin_steps = np.asarray(origin_steps, dtype=np.int64)
        self.steps = np.zeros(frames.STEP_AXES, dtype=np.int64)  # summed this job
        self.period = 0  # periods executed this job
        self.entries = 0

    @property
    def free(self) -> int:
        return len(self.ring) - self.ready

    def write(self, entries: np.ndarray) -> None:
        n = len(entries)
        if n > self.free:
            raise Overrun(f"{n} entries written with {self.free} free")
        idx = (self.head + self.ready + np.arange(n)) % len(self.ring)
        self.ring[idx] = entries
        self.ring["state"][idx] = frames.WRITING
        self.ring["state"][idx] = frames.READY
        self.ready += n

    def execute(self, n: int) -> np.ndarray:
        """Run up to ``n`` ready entries; encoder samples (period, counts) taken meanwhile."""
        n = min(n, self.ready)
        idx = (self.head + np.arange(n)) % len(self.ring)
        self.ring["state"][idx] = frames.EXECUTING
        batch = self.ring[idx]
        motion = batch["cmd"] == frames.CMD_MOTION
        steps = np.where(motion[:, None], batch["steps"], 0).astype(np.int64)
        before = self.steps.copy()
        cumulative = before[None, :] + np.cumsum(steps, axis=0)  # after each entry
        self.steps = cumulative[-1] if n else before
        periods = self.period + 1 + np.arange(n)
        take = periods % self.sample_every == 0
        samples = np.zeros(int(take.sum()), dtype=frames.encoder_sample(len(self.encoder_axes)))
        samples["period"] = periods[take]
        samples["counts"] = self._counts(cumulative[take])
        self.ring["state"][idx] = frames.FREE
        self.head = (self.head + n) % len(self.ring)
        self.ready -= n
        self.period += n
        self.entries += n
        return samples

    def carriage_mm(self, steps: np.ndarray) -> np.ndarray:
        """Ideal plant: carriage position (mm) from summed steps, (N, 7) -> (N, 3)."""
        return (self.origin_steps[None, :] + steps[:, :3]) / self.steps_per_mm[None, :]

    def _counts(self, steps: np.ndarray) -> np.ndarray:
        pos = self.carriage_mm(steps)[:, self.encoder_axes]
        return np.rint(pos * self.counts_per_mm[self.encoder_axes][None, :]).astype(np.int32)

    def encoder_counts(self) -> np.ndarray:
        return self._counts(self.steps[None, :])[0]
