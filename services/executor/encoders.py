"""The encoder batches of the job the executor runs, collected from the bus as they arrive
(a zenoh callback adds them; the job's end waits for all of them)."""
from __future__ import annotations

import threading
import time

import numpy as np

from protocol import frames


class EncoderLog:
    """Encoder batches of one job, collected from the bus (a zenoh callback adds them)."""

    def __init__(self, job: int) -> None:
        self.job = job
        self.batches: dict[int, np.ndarray] = {}
        self.arrived = threading.Condition()

    def add(self, frame: frames.Frame) -> None:
        if frame.job != self.job:
            return
        with self.arrived:
            self.batches[frame.seq] = frame.data.copy()
            self.arrived.notify_all()

    def wait(self, count: int, timeout: float = 2.0) -> np.ndarray | None:
        """All ``count`` batches in order, or None if some did not arrive in time."""
        deadline = time.monotonic() + timeout
        with self.arrived:
            while len(self.batches) < count:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.arrived.wait(left)
        if count == 0:
            return None
        return np.concatenate([self.batches[i] for i in range(count)])
