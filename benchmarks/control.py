"""Control-plane benchmarks on a real bus (all processes, loopback, real time):
command round trip (``motion`` query to the executor: median, p99), hold reaction —
from the command to the first period of the deceleration, in machine time, against the
step buffer's depth (goal ≤ 64 ms) — and jog reaction: releasing a continuous jog at
50 mm/s, from the command to the re-plan's first period, and the command's round trip
(it plans the stop before it replies).

    python -m benchmarks.control [--holds N] [--jogs N] [--queries N] [--json]
"""
from __future__ import annotations

import argparse
import queue
import statistics
import time

import numpy as np

from benchmarks.common import report
from protocol import keys, messages
from protocol.bus import free_endpoint
from protocol.config import parse_machine
from protocol.messages import Event, JobReport, Jog, LoadProgram
from snapcnc.supervisor import Supervisor

LONG = "G21 G90\nG1 X100 F3000\nG1 X0\nM30\n"


def run(holds: int, queries: int, jogs: int) -> dict:
    cfg = parse_machine()
    events: queue.Queue = queue.Queue()
    with Supervisor(cfg, free_endpoint(), None) as sup:
        node = sup.node
        node.subscribe(keys.events_any(cfg.name), lambda s: events.put(
            messages.decode(s.payload.to_bytes(), (JobReport, Event))))
        time.sleep(0.3)
        rtt = []
        for _ in range(queries):
            t0 = time.perf_counter()
            node.request("executor", "motion", timeout=5.0)
            rtt.append((time.perf_counter() - t0) * 1e3)
        reaction, stop_ms, ahead = [], [], []
        for job in range(1, holds + 1):
            node.request("interpreter", "load", LoadProgram(job, "long.ngc", LONG, "snap",
                                                            1.0))
            time.sleep(0.8 + 0.05 * job)  # cruising, at a different phase of a frame
            before = node.request("hardware_sim", "state").data["period"]
            t_cmd = time.perf_counter()
            node.request("executor", "hold")
            rate = _next(events, lambda e: isinstance(e, Event) and e.kind == "rate")
            ramp_start = rate.data["t"]
            reaction.append((ramp_start - before * cfg.control_period) * 1e3)
            ahead.append(rate.data["ramp"] * 1e3)
            while node.request("executor", "motion").data["velocity"] != [0.0, 0.0, 0.0]:
                time.sleep(0.005)
            stop_ms.append((time.perf_counter() - t_cmd) * 1e3)
            node.request("executor", "resume")
            rep = _next(events, lambda e: isinstance(e, JobReport) and e.job == job)
            if not rep.completed:
                raise SystemExit(f"job {job} failed: {rep.error}")
        jog_reaction, jog_rtt = [], []
        for k in range(jogs):
            direction = 1 if k % 2 == 0 else -1
            node.request("executor", "jog", Jog("continuous", "x", direction, speed=50.0))
            time.sleep(0.6 + 0.03 * k)  # cruising
            before = node.request("hardware_sim", "state").data["period"]
            t0 = time.perf_counter()
            r = node.request("executor", "jog", Jog("continuous", "x", 0)).data
            jog_rtt.append((time.perf_counter() - t0) * 1e3)
            jog_reaction.append((r["replanned_at"] - before * cfg.control_period) * 1e3)
            rep = _next(events, lambda e: isinstance(e, JobReport) and e.job >= messages.JOG_JOBS)
            if not rep.completed or rep.violations:
                raise SystemExit(f"jog {rep.job} failed: {rep.error} {rep.violations}")
    return {"jogs": jogs, "jog_reaction_median_ms": statistics.median(jog_reaction or [0]),
            "jog_reaction_max_ms": max(jog_reaction or [0]),
            "jog_rtt_median_ms": statistics.median(jog_rtt or [0]),
            "jog_rtt_max_ms": max(jog_rtt or [0]),"queries": queries, "rtt_median_ms": statistics.median(rtt),
            "rtt_p99_ms": float(np.percentile(rtt, 99)), "holds": holds,
            "reaction_median_ms": statistics.median(reaction),
            "reaction_max_ms": max(reaction), "ramp_median_ms": statistics.median(ahead),
            "stopped_median_ms": statistics.median(stop_ms),
            "buffer_ms": cfg.section("machine")["buffer_entries"] * cfg.control_period * 1e3,
            "frames_ahead": cfg.frame_window(1.0),
            "frame_ms": cfg.frame_entries(1.0) * cfg.control_period * 1e3}


def _next(events: queue.Queue, want, timeout: float = 30.0):
    deadline = time.monotonic() + timeout
    while True:
        e = events.get(timeout=max(0.01, deadline - time.monotonic()))
        if want(e):
            return e


def render(r: dict) -> list[str]:
    return [f"command round trip ({r['queries']} motion queries): median "
            f"{r['rtt_median_ms']:.2f} ms, p99 {r['rtt_p99_ms']:.2f} ms (goal p99 < 5 ms)",
            f"hold reaction ({r['holds']} holds at 50 mm/s): deceleration starts "
            f"{r['reaction_median_ms']:.1f} ms (median), {r['reaction_max_ms']:.1f} ms (max) "
            f"of machine time after the command (goal <= {r['buffer_ms']:.0f} ms, the step "
            f"buffer); {r['frames_ahead']} frames of {r['frame_ms']:.0f} ms are in flight",
            f"  ramp to rest {r['ramp_median_ms']:.0f} ms; standing still "
            f"{r['stopped_median_ms']:.0f} ms after the command (median)",
            f"jog reaction ({r['jogs']} releases of a continuous jog at 50 mm/s): the stop "
            f"starts {r['jog_reaction_median_ms']:.1f} ms (median), "
            f"{r['jog_reaction_max_ms']:.1f} ms (max) of machine time after the command; "
            f"the command (planning the stop) takes {r['jog_rtt_median_ms']:.0f} ms "
            f"(median), {r['jog_rtt_max_ms']:.0f} ms (max)"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--holds", type=int, default=10)
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--jogs", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    report(run(args.holds, args.queries, args.jogs), args.json, render)


if __name__ == "__main__":
    main()
