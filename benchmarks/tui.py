"""Terminal UI benchmark: screen update rate, key-to-command latency and key-to-visible
change while status telemetry arrives at 1 kHz (20× the executor's rate).

A stand-in machine on a loopback bus (an ``executor`` and a ``hardware_sim`` liveliness
token, ``hold`` and ``resume`` queryables that note when each command arrives and switch
the state the status says, a status publisher at ``--rate`` Hz) and the real UI,
headless (Textual's ``run_test``): the update rate is the UI's refreshes per second, the
latency from the key to the command's arrival at the machine, and the key's visible
change from the key (posted as a terminal sends it) to the first screen update sent to
the terminal after the DRO shows the new state (HOLD, then AUTO again).  Goals: ≥ 20 updates/s,
command < 50 ms, visible ≤ 100 ms median.  ``--busy N``: N CPU-bound processes per core
beside it (the real-time issue's load).

    python -m benchmarks.tui [--seconds 5] [--rate 1000] [--presses 40] [--busy 0] [--json]
"""
from __future__ import annotations

import argparse
import asyncio
import statistics
import threading
import time

import numpy as np

from benchmarks.busy import busy
from benchmarks.common import report
from protocol import keys, messages
from protocol.bus import Node, free_endpoint
from protocol.config import parse_machine
from protocol.messages import Reply, Status
from tui.app import SnapApp


def _publish(node: Node, rate: float, stop: threading.Event, state: list[str]) -> int:
    pub = node.declare_publisher(keys.status(node.machine, "executor"), reliable=False)
    n, t0 = 0, time.perf_counter()
    while not stop.is_set():
        x = float(np.sin(n / 1000.0)) * 50
        pub.put(messages.encode(Status(node.machine, 1, state[0], 3, n / rate, 60.0,
                                       [x, -x, 0.0], [1.0, 2.0, 0.0], n)))
        n += 1
        delay = t0 + n / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    return n


def run(seconds: float, rate: float, presses: int, per_core: float = 0.0) -> dict:
    cfg = parse_machine()
    endpoint = free_endpoint()
    arrivals: list[float] = []
    state = ["auto"]

    def command(name: str, to: str):
        def answer(payload: bytes) -> Reply:
            arrivals.append(time.perf_counter())
            state[0] = to  # the next status says so (as the executor's does at once)
            return Reply(True, {"state": to})
        ex.on_command(name, answer)
    with busy(per_core, seconds=600.0) as n_busy, \
            Node("executor", cfg, endpoint, listen=True) as ex, \
            Node("hardware_sim", cfg, endpoint) as hw:
        command("hold", "hold")
        command("resume", "auto")
        ex.announce()
        hw.announce()
        stop = threading.Event()
        sent: list[int] = []
        publisher = threading.Thread(
            target=lambda: sent.append(_publish(ex, rate, stop, state)))
        publisher.start()
        try:
            result = asyncio.run(_drive(cfg, endpoint, seconds, presses, arrivals))
        finally:
            stop.set()
            publisher.join()
    result.update(telemetry_hz=rate, published=sent[0] if sent else 0,
                  busy_per_core=per_core, busy_processes=n_busy)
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
        writes: list[float] = []  # when the UI sent an update to the terminal (headless,
        # App._display is where it would be written)
        display = app._display

        def noted(screen, renderable):
            if renderable is not None:
                writes.append(time.perf_counter())
            return display(screen, renderable)
        app._display = noted
        dro = app.query_one("#dro")
        latency, visible = [], []
        for i in range(presses):
            want = "STATE HOLD" if i % 2 == 0 else "STATE AUTO"  # space: hold, resume
            n = len(arrivals)
            t_key = time.perf_counter()
            app.simulate_key("space")  # as a terminal sends it
            shown = None
            while len(arrivals) == n or shown is None or not writes or writes[-1] < shown:
                if time.perf_counter() - t_key > 5.0:
                    raise SystemExit("a key never reached the machine or the screen")
                if shown is None and want in str(dro.content):
                    shown = time.perf_counter()
                await asyncio.sleep(0.0005)
            latency.append((arrivals[n] - t_key) * 1e3)
            visible.append((next(w for w in writes if w >= shown) - t_key) * 1e3)
            await pilot.pause(0.05)
    return {"seconds": seconds, "updates_per_s": updates, "status_received_hz": received,
            "presses": presses, "latency_median_ms": statistics.median(latency),
            "latency_p99_ms": float(np.percentile(latency, 99)),
            "latency_max_ms": max(latency),
            "visible_median_ms": statistics.median(visible),
            "visible_p99_ms": float(np.percentile(visible, 99)),
            "visible_max_ms": max(visible)}


def render(r: dict) -> list[str]:
    return [f"UI with status at {r['telemetry_hz']:.0f} Hz ({r['status_received_hz']:.0f} Hz "
            f"received): {r['updates_per_s']:.1f} screen updates/s (goal >= 20)",
            f"key to command at the machine ({r['presses']} presses): median "
            f"{r['latency_median_ms']:.1f} ms, p99 {r['latency_p99_ms']:.1f} ms, max "
            f"{r['latency_max_ms']:.1f} ms (goal < 50 ms)",
            f"key to its visible change on the screen: median {r['visible_median_ms']:.1f} ms,"
            f" p99 {r['visible_p99_ms']:.1f} ms, max {r['visible_max_ms']:.1f} ms (goal "
            f"<= 100 ms median); beside {r['busy_processes']} busy processes"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--presses", type=int, default=40)
    ap.add_argument("--busy", type=float, default=0.0, help="busy processes per core")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    report(run(args.seconds, args.rate, args.presses, args.busy), args.json, render)


if __name__ == "__main__":
    main()
