"""Progress of a long offline command on a terminal: the line, how much of the file is
read, the rate and the time left — redrawn at most every ``INTERVAL`` on one line of
stderr, so the table or JSON on stdout stays clean; off when not a terminal or with
``--json``."""
from __future__ import annotations

import sys
import time
from typing import TextIO

INTERVAL = 0.25  # s between redraws
FIRST = 1.0  # s before the first: a short command shows nothing


class ReadProgress:
    def __init__(self, name: str, enabled: bool, out: TextIO | None = None,
                 what: str = "reading") -> None:
        self.name, self.what = name, what
        self.out = out if out is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.monotonic()
        self.next = self.t0 + FIRST
        self.shown = False

    @classmethod
    def for_terminal(cls, name: str, as_json: bool, what: str = "reading"
                     ) -> "ReadProgress":
        """On when stderr is a terminal and the output is not JSON."""
        return cls(name, not as_json and sys.stderr.isatty(), what=what)

    def show(self, line: int | None, fraction: float) -> None:
        """At ``line`` (None in a phase without lines, as ``spectrum``'s transform),
        ``fraction`` of the work done."""
        now = time.monotonic()
        if not self.enabled or now < self.next:
            return
        self.next = now + INTERVAL
        elapsed = now - self.t0
        left = elapsed * (1.0 - fraction) / fraction if fraction > 0 else float("inf")
        left_text = f"{left:.0f} s left" if left < 1e6 else "time left unknown"
        parts = [f"{100 * fraction:.0f} %", left_text]
        if line is not None:
            rate = line / elapsed if elapsed > 0 else 0.0
            parts[:1] = [f"line {line}", parts[0], f"{rate:,.0f} lines/s"]
        self.out.write(f"\r{self.what} {self.name}: {', '.join(parts)}\x1b[K")
        self.out.flush()
        self.shown = True

    def clear(self) -> None:
        """Remove the line (before other output, and at the end)."""
        if self.shown:
            self.out.write("\r\x1b[K")
            self.out.flush()
            self.shown = False
