"""How far a key-held jog goes after the key is up (issue 19 item 4), on the real machine
processes and the real UI (headless): keys are posted as a terminal sends a held arrow —
a press, its repeat delay, then repeats at its rate — and as a tap (a press alone).
Reported per terminal setting: the time from the last repeat to the jog's stop command
(the UI's release window), to the machine at rest, and the distance after the last
repeat; for the tap the whole distance.

    python -m benchmarks.jogkeys [--delays 0.25,0.5,0.66] [--rate 30] [--hold 1.0] [--json]
"""
from __future__ import annotations

import argparse
import asyncio
import time

from benchmarks.common import report
from protocol.bus import free_endpoint
from protocol.config import load_machine
from snapcnc.supervisor import Supervisor
from tui.app import SnapApp


async def _until(pilot, ok, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not ok():
        if time.monotonic() > deadline:
            raise TimeoutError("the machine did not get there")
        await pilot.pause(0.005)


def _x(app) -> float:
    s = app.link.status
    return float(s.position[0]) if s is not None else 0.0


def _at_rest(app) -> bool:
    s = app.link.status
    return s is not None and s.state == "idle" and not any(s.velocity)


async def _measure(app, pilot, delay: float, rate: float, hold: float, key: str) -> dict:
    """One hold of ``key`` (``hold`` s of repeats after ``delay``), then one tap."""
    await _until(pilot, lambda: _at_rest(app))
    x0 = _x(app)
    app.simulate_key(key)
    await pilot.pause(delay)
    end = time.monotonic() + hold
    while time.monotonic() < end:
        app.simulate_key(key)
        await pilot.pause(1.0 / rate)
    up, x_up = time.monotonic(), _x(app)
    await _until(pilot, lambda: key not in (a for a in app.keyjog.held) and
                 not app.keyjog.held)
    window = time.monotonic() - up
    await _until(pilot, lambda: _at_rest(app))
    rest, x_rest = time.monotonic() - up, _x(app)
    back = "left" if key == "right" else "right"
    tap0 = _x(app)
    app.simulate_key(back)
    await _until(pilot, lambda: not _at_rest(app), 5.0)
    await _until(pilot, lambda: _at_rest(app))
    return {"delay_s": delay, "rate_hz": rate, "held_mm": abs(x_up - x0),
            "window_ms": window * 1e3, "to_rest_ms": rest * 1e3,
            "after_release_mm": abs(x_rest - x_up), "tap_mm": abs(_x(app) - tap0),
            "learnt_delay_ms": (app.keyjog.delay or 0.0) * 1e3}


def run(delays: list[float], rate: float, hold: float) -> dict:
    cfg = load_machine(None)
    endpoint = free_endpoint()
    rows: list[dict] = []
    with Supervisor(cfg, endpoint, None):
        async def drive() -> None:
            for delay in delays:  # a fresh UI per terminal: nothing learnt yet
                app = SnapApp(cfg, endpoint)
                async with app.run_test(size=(160, 48)) as pilot:
                    await _until(pilot, lambda: app.connected, 30.0)
                    for _ in range(2):  # the first hold teaches the delay
                        rows.append(await _measure(app, pilot, delay, rate, hold, "right"))
        asyncio.run(drive())
    return {"jog_velocity": cfg.section("machine")["jog_velocity"], "rows": rows}


def render(r: dict) -> list[str]:
    lines = [f"continuous jog at {r['jog_velocity']:g} mm/s, keys as a terminal sends them",
             "| repeat delay s | repeats/s | window ms | release → rest ms | mm after the "
             "last repeat | tap mm | learnt delay ms |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for row in r["rows"]:
        lines.append(f"| {row['delay_s']:g} | {row['rate_hz']:g} | {row['window_ms']:.0f} | "
                     f"{row['to_rest_ms']:.0f} | {row['after_release_mm']:.2f} | "
                     f"{row['tap_mm']:.2f} | {row['learnt_delay_ms']:.0f} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays", default="0.25,0.5,0.66")
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--hold", type=float, default=1.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    report(run([float(x) for x in a.delays.split(",")], a.rate, a.hold), a.json, render)


if __name__ == "__main__":
    main()
