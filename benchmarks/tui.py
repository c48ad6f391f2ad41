"""Terminal UI benchmark: screen update rate and key-to-command latency while status
telemetry arrives at 1 kHz (20× the executor's rate).

A stand-in machine on a loopback bus (an ``executor`` and a ``hardware_sim`` liveliness
token, a ``hold`` queryable that notes when each command arrives, a status publisher at
``--rate`` Hz) and the real UI, headless (Textual's ``run_test``): the update rate is
the UI's refreshes per second, the latency from ``Pilot.press`` to the command's arrival
at the machine.  Goals: ≥ 20 updates/s, latency < 50 ms.

    python -m benchmarks.tui [--seconds 5] [--rate 1000] [--presses 40] [--json]
"""
from __future__ import annotations

import argparse
import asyncio
import statistics
import threading
import time

import numpy as np

from benchmarks.common import report
from protocol import keys, messages
from protocol.bus import Node, free_endpoint
from protocol.config import parse_machine
from protocol.messages import Reply, Status
from tui.app import SnapApp


def _publish(node: Node, rate: float, stop: threading.Event) -> int:
    pub = node.declare_publisher(keys.status(node.machine, "executor"), reliable=False)
    n, t0 = 0, time.perf_counter()
    while not stop.is_set():
        x = float(np.sin(n / 1000.0)) * 50
        pub.put(messages.encode(Status(node.machine, 1, "auto", 3, n / rate, 60.0,
                                       [x, -x, 0.0], [1.0, 2.0, 0.0], n)))
        n += 1
        delay = t0 + n / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    return n


def run(seconds: float, rate: float, presses: int) -> dict:
    cfg = parse_machine()
    endpoint = free_endpoint()
    arrivals: list[float] = []
    with Node("executor", cfg, endpoint, listen=True) as ex, \
            Node("hardware_sim", cfg, endpoint) as hw:
        ex.on_command("hold", lambda p: arrivals.append(time.perf_counter()) or Reply(
            True, {"state": "hold"}))
        ex.announce()
        hw.announce()
        stop = threading.Event()
        sent: list[int] = []
        publisher = threading.Thread(target=lambda: sent.append(_publish(ex, rate, stop)))
        publisher.start()
        try:
            result = asyncio.run(_drive(cfg, endpoint, seconds, presses, arrivals))
        finally:
            stop.set()
            publisher.join()
    result.update(telemetry_hz=rate, published=sent[0] if sent else 0)
    return result


async def _drive(cfg, endpoint: str, seconds: float, presses: int,
                 arrivals: list[float]) -> dict:
    app = SnapApp(cfg, endpoint)
    async with app.run_test(size=(160, 48)) as pilot:
        deadline = time.monotonic() + 10
        while not app.connected:
            assert time.monotonic() < deadline, "the UI never saw the machine"
            await pilot.pause(0.05)
        r0, s0, t0 = app.refreshes, app.link.status_count, time.perf_counter()
        await pilot.pause(seconds)
        dt = time.perf_counter() - t0
        updates = (app.refreshes - r0) / dt
        received = (app.link.status_count - s0) / dt
        latency = []
        for _ in range(presses):
            n = len(arrivals)
            t_key = time.perf_counter()
            await pilot.press("space")  # hold (the machine says AUTO)
            while len(arrivals) == n:
                if time.perf_counter() - t_key > 2.0:
                    raise SystemExit("a command never reached the machine")
                await asyncio.sleep(0.0005)
            latency.append((arrivals[-1] - t_key) * 1e3)
            await pilot.pause(0.05)
    return {"seconds": seconds, "updates_per_s": updates, "status_received_hz": received,
            "presses": presses, "latency_median_ms": statistics.median(latency),
            "latency_p99_ms": float(np.percentile(latency, 99)),
            "latency_max_ms": max(latency)}


def render(r: dict) -> list[str]:
    return [f"UI with status at {r['telemetry_hz']:.0f} Hz ({r['status_received_hz']:.0f} Hz "
            f"received): {r['updates_per_s']:.1f} screen updates/s (goal >= 20)",
            f"key to command at the machine ({r['presses']} presses): median "
            f"{r['latency_median_ms']:.1f} ms, p99 {r['latency_p99_ms']:.1f} ms, max "
            f"{r['latency_max_ms']:.1f} ms (goal < 50 ms)"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--presses", type=int, default=40)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    report(run(args.seconds, args.rate, args.presses), args.json, render)


if __name__ == "__main__":
    main()
