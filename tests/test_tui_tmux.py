"""The terminal UI in a real terminal: ``snapcnc tui`` (its embedded machine) in a tmux
session of its own; keys go in with ``send-keys``, the screen comes back with
``capture-pane``.  Skipped without tmux."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, processes_using

pytestmark = pytest.mark.integration


def _tmux(sock: str, *args: str) -> str:
    return subprocess.run(["tmux", "-L", sock, *args], capture_output=True, text=True,
                          check=True).stdout


def _screen_until(sock: str, needle: str, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while True:
        screen = _tmux(sock, "capture-pane", "-p", "-t", "tui")
        if needle in screen:
            return screen
        if time.monotonic() > deadline:
            raise AssertionError(f"{needle!r} never on screen:\n{screen}")
        time.sleep(0.2)


@pytest.mark.skipif(shutil.which("tmux") is None, reason="no tmux")
def test_the_ui_runs_a_program_to_the_end_in_a_real_terminal(endpoint, tmp_path):
    prog = tmp_path / "away.ngc"
    prog.write_text("G21 G90\nG1 X20 Y10 F3000\nG0 X12.5 Y-7.25 Z3\nM30\n")
    sock = f"snapcnc-test-{os.getpid()}"
    cmd = (f"cd {ROOT} && env -u COLUMNS -u LINES SNAPCNC_ENDPOINT={endpoint} "
           f"{sys.executable} -m snapcnc "
           f"tui --program {prog}")
    _tmux(sock, "new-session", "-d", "-s", "tui", "-x", "160", "-y", "48", cmd, ";",
          "set-option", "-t", "tui", "window-size", "manual", ";",
          "resize-window", "-t", "tui", "-x", "160", "-y", "48")  # (no client to size it)
    try:
        _screen_until(sock, "hardware_sim alive")
        _tmux(sock, "send-keys", "-t", "tui", "r")
        _screen_until(sock, "completed")  # the job report, in the messages
        screen = _screen_until(sock, "STATE IDLE")
        row = next(line for line in screen.splitlines() if "mach " in line)
        values = row.split("mach", 1)[1].split("│")[0].split()
        assert [float(v) for v in values[:3]] == [12.5, -7.25, 3.0]  # the DRO, read off
        _tmux(sock, "send-keys", "-t", "tui", "q")
        deadline = time.monotonic() + 30
        while processes_using(endpoint):
            assert time.monotonic() < deadline, processes_using(endpoint)
            time.sleep(0.2)
    finally:
        subprocess.run(["tmux", "-L", sock, "kill-server"], capture_output=True)
        (Path(os.environ.get("TMUX_TMPDIR", "/tmp")) / f"tmux-{os.getuid()}" / sock
         ).unlink(missing_ok=True)  # the server's socket file
    assert processes_using(endpoint) == []
