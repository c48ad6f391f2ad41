"""protocol.runtime: the stall probe sees a stall of the interpreter lock, and the
priority is asked for as configured."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol.runtime import StallProbe, apply_priority, longest_stall

ROOT = Path(__file__).resolve().parents[1]


def test_the_probe_sees_a_stall_as_long_as_the_lock_was_held():
    probe = StallProbe().start()
    try:
        time.sleep(0.05)
        t0 = time.monotonic()
        re.match(r"(a+)+$", "a" * 22 + "b")  # backtracking holds the interpreter lock
        held = (time.monotonic() - t0) * 1e3
        time.sleep(0.05)
    finally:
        probe.stop()
    assert held > 30  # (else the machine is too fast for this test's pattern)
    seen = probe.longest_since(10.0)
    assert 0.8 * held < seen < held + 250, (held, seen)  # (+ the wake-up on a busy host)
    report = probe.report()
    assert report["max_ms"] >= seen and longest_stall(report, t0 - 1, t0 + 1) == seen
    assert longest_stall(report, t0 + 10, t0 + 20) == 0.0


def test_priority_off_asks_nothing_and_an_unknown_mode_is_refused():
    assert apply_priority("executor", "off") == "default"
    assert apply_priority("recorder", "nice") == "default"  # not on the motion path
    with pytest.raises(ValueError, match="machine.priority"):
        apply_priority("executor", "turbo")


CHILD = """
import os, threading
import numpy  # (its OpenBLAS worker thread starts here, at the default priority)
started = threading.Event()
threading.Thread(target=lambda: (started.set(), threading.Event().wait(5)), daemon=True).start()
started.wait()
from protocol.runtime import apply_priority
print(apply_priority("blender", "nice"))
for tid in sorted(os.listdir("/proc/self/task")):
    print(tid, os.getpriority(os.PRIO_PROCESS, int(tid)))
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="Linux threads")
def test_the_priority_reaches_threads_started_before_it():
    """A nice value is a thread's on Linux: numpy's BLAS worker and a thread of the
    process's own, both started before, get it too (a fresh process: this one's priority
    is left alone)."""
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True,
                         timeout=60, cwd=ROOT, check=True).stdout.splitlines()
    if "not permitted" in out[0]:
        pytest.skip(f"this host does not allow a lower nice value: {out[0]}")
    nice = {int(tid): int(v) for tid, v in (line.split() for line in out[1:])}
    assert len(nice) >= 2, out
    assert set(nice.values()) == {-10}, out
