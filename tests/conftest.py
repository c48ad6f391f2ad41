"""Shared fixtures: a free loopback endpoint per test, the corpus location, process checks."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from protocol.bus import free_endpoint

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
CORPUS = ROOT.parent / "shared" / "corpus"


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


def processes_using(endpoint: str) -> list[str]:
    """Command lines of live processes started with this endpoint (none may be left)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmd = (Path("/proc", pid, "cmdline").read_bytes().replace(b"\0", b" ")
                   .decode(errors="replace"))
            state = Path("/proc", pid, "stat").read_text().split(") ", 1)[1][0]
        except OSError:
            continue
        if endpoint in cmd and state != "Z":
            found.append(f"{pid}: {cmd}")
    return found


def pid_of(endpoint: str, module: str, run, timeout: float = 30.0) -> int:
    """The pid of the process running ``module`` among those started with ``endpoint``,
    once it is up (``run``: the launcher, which must stay alive meanwhile)."""
    import time
    deadline = time.monotonic() + timeout
    while True:
        assert time.monotonic() < deadline and run.poll() is None
        for line in processes_using(endpoint):
            if module in line:
                return int(line.split(":")[0])
        time.sleep(0.1)


def snapcnc(*args: str, timeout: float = 120, env: dict | None = None
            ) -> subprocess.CompletedProcess:
    """Run the real CLI as a separate process."""
    return subprocess.run([sys.executable, "-m", "snapcnc", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, **(env or {})))


def encoder_x(node, cfg) -> list:
    """Collect the machine's encoder batches (axis x counts, one per sample) into a list."""
    from protocol import frames, keys
    got: list = []
    node.subscribe(keys.encoders(cfg.name), lambda s: got.append(
        frames.decode(s.payload.to_bytes(), len(cfg.encoder_axes)).data["counts"][:, 0]))
    return got


def assert_cruised_then_rested_within_limits(batches: list, cfg, v_max: float = 50.0,
                                             a_max: float = 1500.0) -> None:
    """The measured x motion (speed over 8 ms windows of encoder samples) reached v_max,
    never went beyond it or changed faster than a_max, and ended at rest (a count is
    1/160 mm: 0.8 mm/s over 8 ms, hence the slack)."""
    import numpy as np
    dt = 8 / cfg.section("encoders")["rate"]
    x = np.concatenate(batches)[::8] / cfg.counts_per_mm("x")
    v = np.diff(x) / dt
    assert v.max() > 0.9 * v_max and abs(v[-1]) < 0.5, (v.max(), v[-5:])
    assert v.max() <= v_max * 1.02 + 1, v.max()
    assert np.abs(np.diff(v)).max() / dt <= a_max * 1.05 + 200, np.abs(np.diff(v)).max() / dt


def report_from(got, job: int, timeout: float = 60.0):
    """The job report of ``job`` from a queue of bus events (others are passed over)."""
    import queue
    import time
    from protocol.messages import JobReport
    deadline = time.monotonic() + timeout
    while True:
        try:
            msg = got.get(timeout=max(0.1, deadline - time.monotonic()))
        except queue.Empty:
            raise AssertionError(f"no report of job {job} within {timeout:g} s") from None
        if isinstance(msg, JobReport) and msg.job == job:
            return msg
