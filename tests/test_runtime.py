"""protocol.runtime: the stall probe sees a stall of the interpreter lock, and the
priority is asked for as configured."""
from __future__ import annotations

import re
import time

import pytest

from protocol.runtime import StallProbe, apply_priority, longest_stall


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
