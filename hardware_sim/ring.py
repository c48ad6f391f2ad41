"""The coprocessor's step buffer: a ring of 16-byte entries and its bufferState handshake.

The producer writes an entry into a FREE slot (WRITING while it is being filled) and marks
it READY; the machine marks the oldest READY entry EXECUTING while it runs and FREE when
it is done, and the freed slots go back to the producer as credits.  Entries run strictly
in the order written, each once.
"""
from __future__ import annotations

import numpy as np

from protocol import frames


class Overrun(RuntimeError):
    """More entries were written than the ring has free: the producer ignored its credits."""


class StepRing:
    def __init__(self, size: int) -> None:
        self.slots = np.zeros(size, dtype=frames.ENTRY)
        self.head = 0  # the oldest ready (or executing) entry
        self.ready = 0  # entries written and not yet freed, from head on
        self.written = 0  # entries ever written / freed: the credit account
        self.freed = 0

    @property
    def free(self) -> int:
        return len(self.slots) - self.ready

    def write(self, entries: np.ndarray) -> None:
        n = len(entries)
        if n > self.free:
            raise Overrun(f"{n} entries written with {self.free} free")
        idx = (self.head + self.ready + np.arange(n)) % len(self.slots)
        if np.any(self.slots["state"][idx] != frames.FREE):
            raise Overrun("an entry was written over one not yet freed")
        self.slots["state"][idx] = frames.WRITING
        body = entries.copy()
        body["state"] = frames.WRITING
        self.slots[idx] = body
        self.slots["state"][idx] = frames.READY
        self.ready += n
        self.written += n

    def peek_cmd(self) -> int:
        return int(self.slots["cmd"][self.head])

    def motion_run(self, limit: int) -> int:
        """How many ready motion entries follow from the head (at most ``limit``)."""
        n = min(limit, self.ready)
        idx = (self.head + np.arange(n)) % len(self.slots)
        other = np.flatnonzero(self.slots["cmd"][idx] != frames.CMD_MOTION)
        return int(other[0]) if other.size else n

    def take(self, n: int) -> np.ndarray:
        """Mark the ``n`` oldest ready entries executing; a copy of them."""
        if n > self.ready:
            raise IndexError(f"{n} entries taken with {self.ready} ready")
        idx = (self.head + np.arange(n)) % len(self.slots)
        if np.any(self.slots["state"][idx] != frames.READY):
            raise RuntimeError("an entry to execute is not ready")
        self.slots["state"][idx] = frames.EXECUTING
        return self.slots[idx].copy()

    def release(self, n: int) -> None:
        """The ``n`` oldest entries ran: free them (they become credits)."""
        idx = (self.head + np.arange(n)) % len(self.slots)
        if np.any(self.slots["state"][idx] != frames.EXECUTING):
            raise RuntimeError("an entry freed was not executing")
        self.slots["state"][idx] = frames.FREE
        self.head = (self.head + n) % len(self.slots)
        self.ready -= n
        self.freed += n

    def truncate(self, keep: int) -> int:
        """Drop the newest ready entries beyond the ``keep`` oldest (a cut: the producer
        replaces them); they never ran, so they are not counted as freed."""
        keep = max(keep, 1 if self.ready and self.slots["state"][self.head] == frames.EXECUTING
                   else 0)
        n = max(0, self.ready - keep)
        idx = (self.head + keep + np.arange(n)) % len(self.slots)
        if np.any(self.slots["state"][idx] != frames.READY):
            raise RuntimeError("a cut would drop an entry that is executing")
        self.slots["state"][idx] = frames.FREE
        self.ready -= n
        self.written -= n
        return n

    def flush(self) -> int:
        """Drop every entry not yet run (a stop): they are freed without executing."""
        n = self.ready
        idx = (self.head + np.arange(n)) % len(self.slots)
        self.slots["state"][idx] = frames.FREE
        self.head = (self.head + n) % len(self.slots)
        self.ready = 0
        self.freed += n
        return n
