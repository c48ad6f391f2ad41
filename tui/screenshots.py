"""Screenshots of the main screen while the butterfly runs (SVG, Textual's
``save_screenshot``), for docs/manual.md: ``python -m tui.screenshots [OUTDIR]``.

It starts ``snapcnc up`` on a free loopback endpoint (a subprocess: the UI reaches the
machine only over the bus), opens ``examples/butterfly.ngc``, starts it, and saves the
screen at 25 % and 60 % of the program, then holds, saves, and stops (160×48); then runs
it at each smaller size (``SIZES``) and saves the screen 5 s in.
"""
from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
import time
from pathlib import Path

from protocol.config import parse_machine
from tui.app import SnapApp

ROOT = Path(__file__).resolve().parents[1]
SIZES = ((80, 24), (100, 30))  # the layouts besides 160×48 (docs/manual.md)


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


async def _shoot(endpoint: str, out: Path) -> list[str]:
    app = SnapApp(parse_machine(), endpoint, program=str(ROOT / "examples" / "butterfly.ngc"))
    saved = []
    async with app.run_test(size=(160, 48)) as pilot:
        while not app.connected:
            await pilot.pause(0.1)
        await pilot.press("r")
        for share, name in ((0.25, "tui-butterfly-running.svg"),
                            (0.60, "tui-butterfly-later.svg")):
            while (s := app.link.status) is None or s.duration == 0 or s.t < share * 76.5:
                await pilot.pause(0.2)
            await pilot.pause(0.3)
            saved.append(app.save_screenshot(name, str(out)))
        await pilot.press("space")
        while app.link.status.state != "hold" or any(app.link.status.velocity):
            await pilot.pause(0.1)
        await pilot.pause(0.5)
        saved.append(app.save_screenshot("tui-butterfly-held.svg", str(out)))
        await pilot.press("t")
        await pilot.pause(1.0)
    return saved


async def _small(endpoint: str, out: Path) -> list[str]:
    saved = []
    for w, h in SIZES:
        app = SnapApp(parse_machine(), endpoint,
                      program=str(ROOT / "examples" / "butterfly.ngc"))
        async with app.run_test(size=(w, h)) as pilot:
            while not app.connected or (s := app.link.status) is None or s.state != "idle":
                await pilot.pause(0.1)
            await pilot.press("r")
            while (s := app.link.status) is None or s.state != "auto" or s.t < 5.0:
                await pilot.pause(0.1)
            await pilot.pause(0.3)
            saved.append(app.save_screenshot(f"tui-{w}x{h}.svg", str(out)))
            await pilot.press("t")
            while (s := app.link.status) is None or s.state != "idle":
                await pilot.pause(0.1)
    return saved


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ROOT / "docs")
    endpoint = _free_endpoint()
    up = subprocess.Popen([sys.executable, "-m", "snapcnc", "up", "--endpoint",
                           endpoint], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        up.stdout.readline()
        t0 = time.monotonic()
        for path in asyncio.run(_shoot(endpoint, out)) + asyncio.run(_small(endpoint, out)):
            print(f"{path} ({time.monotonic() - t0:.0f} s)")
    finally:
        up.terminate()
        up.wait(20)


if __name__ == "__main__":
    main()
