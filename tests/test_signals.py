"""Stopping by signal: a process, and `snapcnc up` with its processes, end on SIGTERM —
also on a burst of them (a handler that took a lock hung a planner at up's stop: the
launcher's SIGTERM and the parent-death one arrived together)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT, processes_using


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _wait_for(proc: subprocess.Popen, text: str, timeout: float = 60.0) -> str:
    """Lines of ``proc``'s output up to the first containing ``text``."""
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            return "".join(seen)
    proc.kill()
    pytest.fail(f"no {text!r} within {timeout} s; output: {''.join(seen)}")


def _burst(pid: int, count: int = 200) -> None:
    for _ in range(count):
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            return


@pytest.mark.parametrize("module", ["services.planner", "services.executor"])
def test_a_burst_of_sigterm_stops_a_process(endpoint, module):
    proc = _start([module, "--endpoint", endpoint, "--listen"])
    try:
        _wait_for(proc, "up on")
        _burst(proc.pid)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, out
        assert "stopped" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sigterm_to_up_stops_every_process_it_started(endpoint, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "snapcnc", "up", "--endpoint",
                             endpoint], cwd=tmp_path, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        _wait_for(proc, "Ctrl-C to stop")
        assert len(processes_using(endpoint)) >= 6  # the launcher and its five
        _burst(proc.pid, 20)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out
        assert "snapcnc up: stopped" in out
        deadline = time.monotonic() + 10
        while processes_using(endpoint) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not processes_using(endpoint)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
