"""The machine kept fed on a busy host: each load level runs a program in real time with
busy processes beside it and reports the lowest margin (entries the machine held ahead of
its clock, ring and link FIFO; and the ring alone), the longest scheduling stall of every
process during the job, underruns and clock slips, the holds for a late trajectory
(``starved``: a stop in the middle of the cut) and how long the start waited for it.  With ``--queries N`` a client asks the
executor ``motion`` N times a second throughout (a UI or script polling hard), and the
round trips are reported.

    python -m benchmarks.realtime [--program examples/butterfly.ngc] [--levels 0,1,2,4]
        [--queries N] [--machine FILE] [--json]
"""
from __future__ import annotations

import argparse
import os
import threading
import time
from pathlib import Path

from benchmarks.busy import busy
from benchmarks.common import report
from protocol import keys
from protocol.bus import Node, free_endpoint
from protocol.config import load_machine
from protocol.runtime import longest_stall
from snapcnc.job import Progress, run_job
from snapcnc.supervisor import MODULES, Supervisor

ROOT = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def poll(cfg, endpoint: str, per_second: float, stop: threading.Event,
         took: list[float]) -> None:
    """Ask the executor ``motion`` ``per_second`` times a second until ``stop``: each
    round trip (s) into ``took``."""
    with Node("poller", cfg, endpoint) as node:
        due = time.monotonic()
        while not stop.is_set():
            t = time.monotonic()
            node.request("executor", "motion", timeout=10.0)
            took.append(time.monotonic() - t)
            due += 1.0 / per_second
            time.sleep(max(0.0, due - time.monotonic()))


def run_level(cfg, program: Path, per_core: float, machine: str | None,
              queries: float = 0.0) -> dict:
    endpoint = free_endpoint()
    took: list[float] = []
    stop = threading.Event()
    with busy(per_core, seconds=900.0) as n, Supervisor(cfg, endpoint, machine) as sup:
        poller = threading.Thread(target=poll, args=(cfg, endpoint, queries, stop, took),
                                  daemon=True) if queries else None
        if poller:
            poller.start()
        time.sleep(1.0)  # the busy processes settle in
        pids = sup.pids()
        cpu0 = {n: cpu_seconds(pid) for n, pid in pids.items()}
        t0 = time.monotonic()
        out = run_job(sup, program.name, program.read_text(), None, 1.0,
                      Progress(None, 0, False), timeout=600.0)
        t1 = time.monotonic()
        stop.set()
        if poller:
            poller.join(15.0)
        cpu = {n: (cpu_seconds(pid) - cpu0[n]) / max(out.report.cycle_time, 1e-9)
               for n, pid in pids.items()}
        stalls, priority = {}, {}
        for name in list(MODULES) + [keys.LAUNCHER]:
            info = sup.node.request(name, "info", timeout=10.0)
            stalls[name] = longest_stall(info.stats.get("stalls", {}), t0, t1)
            priority[name] = info.stats.get("priority", "")
    r = out.report
    period_ms = cfg.control_period * 1e3
    kinds = [e.kind for e in out.events]
    waited = [e.data.get("waited", 0.0) for e in out.events if e.kind == "under_way"]
    return {"busy_per_core": per_core, "busy_processes": n, "completed": r.completed,
            "error": r.error, "cycle_time": r.cycle_time, "underruns": r.underruns,
            "starved_holds": kinds.count("starved"),
            "start_wait_ms": waited[0] * 1e3 if waited else None,
            "clock_slips": r.clock_slips,
            "min_margin_ms": None if r.min_margin is None else r.min_margin * period_ms,
            "min_ring_ms": None if r.min_fill is None else r.min_fill * period_ms,
            "in_flight_ms": cfg.frame_window(1.0) * cfg.frame_entries(1.0) * period_ms,
            "longest_stall_ms": stalls, "priority": priority,
            "cpu_per_motion_second": cpu, "queries_per_second": queries,
            "query_ms": _percentiles(took)}


def _percentiles(took: list[float]) -> dict | None:
    if not took:
        return None
    ms = sorted(t * 1e3 for t in took)
    return {"count": len(ms), "p50": ms[len(ms) // 2], "p99": ms[int(len(ms) * 0.99)],
            "max": ms[-1]}


def run(program: Path, levels: list[float], machine: str | None,
        queries: float = 0.0) -> dict:
    cfg = load_machine(machine)
    return {"program": str(program), "levels": [run_level(cfg, program, lv, machine, queries)
                                                 for lv in levels]}


def render(res: dict) -> list[str]:
    names = list(MODULES)
    lines = [f"program {res['program']} in real time; margin = entries ahead of the "
             "machine clock (ring + link FIFO), ms",
             "| busy/core | completed | underruns | slips | starved holds | start wait ms | "
             "min margin ms | min ring ms | "
             + " | ".join(f"stall {n} ms" for n in names) + " |",
             "| " + " | ".join(["---"] * (8 + len(names))) + " |"]
    for lv in res["levels"]:
        f = lambda v: "-" if v is None else f"{v:.0f}"  # noqa: E731
        lines.append(f"| {lv['busy_per_core']:g} | {'yes' if lv['completed'] else 'no'} | "
                     f"{lv['underruns']} | {lv['clock_slips']} | {lv['starved_holds']} | "
                     f"{f(lv['start_wait_ms'])} | {f(lv['min_margin_ms'])} | "
                     f"{f(lv['min_ring_ms'])} | "
                     + " | ".join(f"{lv['longest_stall_ms'][n]:.0f}" for n in names) + " |")
    lines.append("CPU seconds per second of motion: " + "; ".join(
        f"busy {lv['busy_per_core']:g}/core: " + ", ".join(
            f"{n} {c:.2f}" for n, c in lv["cpu_per_motion_second"].items())
        for lv in res["levels"]))
    lv = res["levels"][0]
    lines.append(f"in flight at most {lv['in_flight_ms']:.0f} ms; priority: "
                 + ", ".join(f"{n} {p}" for n, p in lv["priority"].items() if p))
    for lv in res["levels"]:
        q = lv.get("query_ms")
        if q:
            lines.append(f"busy {lv['busy_per_core']:g}/core, {lv['queries_per_second']:g} "
                         f"`motion` queries/s: {q['count']} round trips, p50 {q['p50']:.1f} ms, "
                         f"p99 {q['p99']:.1f} ms, max {q['max']:.1f} ms")
    for lv in res["levels"]:
        if lv["error"]:
            lines.append(f"busy {lv['busy_per_core']:g}/core: {lv['error']}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--program", type=Path, default=ROOT / "examples" / "butterfly.ngc")
    ap.add_argument("--levels", default="0,1,2,4",
                    help="busy processes per core, comma separated")
    ap.add_argument("--machine", help="machine TOML file (e.g. one with priority = \"off\")")
    ap.add_argument("--queries", type=float, default=0.0,
                    help="`motion` queries a second from a client throughout (0: none)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    report(run(args.program, [float(x) for x in args.levels.split(",")], args.machine,
               args.queries), args.json, render)


if __name__ == "__main__":
    main()
