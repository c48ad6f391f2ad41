"""How a process fares on its host: scheduling stalls measured, an OS priority asked for.

A snapcnc process is a Python program on a general-purpose OS, beside whatever else the
host runs.  What keeps the machine fed is motion in flight (the link FIFO and the ring,
``machine.link_frames``) sized against the longest time a process does not get to run —
so every process measures that (:class:`StallProbe`) and reports it in ``cmd/info``
(``stats["stalls"]``), and ``benchmarks.realtime`` prints it under load.

The priority (``machine.priority``) is what a controller asks the OS for so that the
motion path wins over the UI, the recorder and other programs:

- ``"off"``: nothing;
- ``"nice"`` (the default): a lower nice value (:data:`NICE`) for the processes on the
  motion path, where the OS allows it (root or ``CAP_SYS_NICE``; else left as is, said in
  the log and in ``stats["priority"]``);
- ``"realtime"``: in addition ``SCHED_RR`` for the executor and the simulated machine
  (priority :data:`RR_PRIORITY`), where allowed.  Linux's real-time throttling still
  leaves 5 % of each second to other work; use it on a machine dedicated to the
  controller.

On Linux a nice value and a scheduling policy belong to a thread: threads started
before the priority is asked for (numpy's OpenBLAS worker, started at import) would
keep the default, and a call that waits on such a thread waits as long as the busy
programs beside it let it run (the executor measured 60-100 ms stalls so with 4 busy
processes on 2 cores). So the priority is applied to every thread the process has.
"""
from __future__ import annotations

import collections
import os
import signal
import threading
import time
from typing import Any

from protocol.config import PRIORITIES

PROBE_PERIOD_S = 0.002  # the probe's sleep: a wake-up later than this by more is a stall
STALL_MIN_MS = 5.0  # stalls at least this long are kept with their time
KEPT_STALLS = 512
NICE = {"executor": -15, "hardware_sim": -15, "blender": -10, "planner": -10,
        "interpreter": -5}
RR_PRIORITY = {"executor": 20, "hardware_sim": 30}  # the machine's clock first


class StallProbe:
    """A thread that sleeps :data:`PROBE_PERIOD_S` again and again and records how late it
    wakes: the scheduling delay (the OS and the interpreter lock together) every thread
    of the process sees.  Stalls of :data:`STALL_MIN_MS` or more are kept with their
    ``time.monotonic()`` (one clock for every process of the host), so a caller can ask
    what happened during a job."""

    def __init__(self) -> None:
        self.started = time.monotonic()
        self.max_ms = 0.0
        self.wakeups = 0
        self.kept: collections.deque = collections.deque(maxlen=KEPT_STALLS)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stall-probe", daemon=True)

    def start(self) -> "StallProbe":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(PROBE_PERIOD_S):
            now = time.monotonic()
            late_ms = (now - last - PROBE_PERIOD_S) * 1e3
            last = now
            self.wakeups += 1
            if late_ms > self.max_ms:
                self.max_ms = late_ms
            if late_ms >= STALL_MIN_MS:
                self.kept.append((round(now - late_ms / 1e3, 4), round(late_ms, 2)))

    def longest_since(self, seconds: float) -> float:
        """The longest stall (ms) that began within the last ``seconds``."""
        now = time.monotonic()  # (a copy of the kept: the probe's thread appends)
        return longest_stall({"kept": list(self.kept)}, now - seconds, now)

    def report(self) -> dict[str, Any]:
        """What ``cmd/info`` shows: the longest stall, how many of each size, and the
        kept ones as ``[start_monotonic, ms]``."""
        kept = list(self.kept)
        sizes = {f">={b}ms": sum(1 for _, ms in kept if ms >= b)
                 for b in (5, 20, 50, 100, 200, 500, 1000)}
        return {"max_ms": round(self.max_ms, 2), "wakeups": self.wakeups,
                "since": self.started, "counts": sizes, "kept": kept}


def longest_stall(report: dict[str, Any], start: float, end: float) -> float:
    """The longest stall of a probe report that began within [start, end] (monotonic)."""
    return max((ms for t, ms in report.get("kept", ()) if start <= t <= end), default=0.0)


def apply_priority(process: str, mode: str) -> str:
    """Ask the OS for ``process``'s priority under ``mode`` (see the module text); return
    what was obtained, as said in the log and in ``stats["priority"]``."""
    if mode not in PRIORITIES:
        raise ValueError(f"machine.priority {mode!r}: choose from {', '.join(PRIORITIES)}")
    if mode == "off" or process not in NICE:
        return "default"
    got = []
    want = NICE[process]
    try:
        for tid in _threads():
            if os.getpriority(os.PRIO_PROCESS, tid) > want:
                os.setpriority(os.PRIO_PROCESS, tid, want)
        got.append(f"nice {os.nice(0)}")
    except OSError as exc:
        got.append(f"nice not permitted ({exc.strerror})")
    if mode == "realtime" and process in RR_PRIORITY:
        try:
            for tid in _threads():
                os.sched_setscheduler(tid, os.SCHED_RR,
                                      os.sched_param(RR_PRIORITY[process]))
            got.append(f"SCHED_RR {RR_PRIORITY[process]}")
        except (OSError, AttributeError) as exc:
            got.append(f"SCHED_RR not permitted ({getattr(exc, 'strerror', exc)})")
    return ", ".join(got)


def _threads() -> list[int]:
    """The ids of this process's threads (Linux; elsewhere 0, the calling one: where a
    priority is the process's)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def stop_on_signals(stop: threading.Event, signals=(signal.SIGTERM, signal.SIGINT)) -> None:
    """Set ``stop`` when one of ``signals`` arrives — from a thread, never in the handler.

    A Python signal handler runs in the main thread between any two bytecodes, also
    inside the handler of an earlier signal: ``Event.set`` there takes the event's lock,
    and a second signal arriving while the first handler holds it waits on that lock
    forever (a planner hung so at ``up``'s stop: SIGTERM from the launcher and again as
    its parent-death signal).  So the handler does nothing; the signal's number reaches a
    pipe through the interpreter's wakeup fd (written by the C-level handler), and a
    thread reading it sets ``stop``.  Call from the main thread."""
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    for sig in signals:
        signal.signal(sig, lambda *_: None)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

    def watch() -> None:
        while os.read(read_fd, 64):
            stop.set()
    threading.Thread(target=watch, name="stop-signals", daemon=True).start()
