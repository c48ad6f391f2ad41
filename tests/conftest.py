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
    return subprocess.run([sys.executable, "-m", "services.launcher", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, **(env or {})))
