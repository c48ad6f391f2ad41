"""Run a G-code program on a running machine (`snapcnc up`) and print its report.

    python examples/scripts/run_program.py PROGRAM [--endpoint tcp/127.0.0.1:7447]
        [--machine sim] [--speed max|FACTOR] [--profile snap]

Only zenoh and snapcnc's protocol package: a load_program query to the interpreter, then
the executor's job_report from its events.  Exit 0 when the job completed.
"""
from __future__ import annotations

import argparse
import os
import queue
import sys
import time
from pathlib import Path

import zenoh

from protocol import keys, messages
from protocol.bus import zenoh_config
from protocol.messages import ErrorReply, JobReport, LoadProgram


def wait_alive(session: zenoh.Session, machine: str, processes, timeout: float) -> bool:
    """Whether every process's liveliness token shows up within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = {keys.process_of(str(r.ok.key_expr)) for r in
                 session.liveliness().get(keys.alive_any(machine), timeout=1.0)
                 if r.ok is not None}
        if set(processes) <= alive:
            return True
        time.sleep(0.2)
    return False


def program_arguments(doc: str) -> argparse.ArgumentParser:
    """PROGRAM, --endpoint and --machine: what every script here takes."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("program")
    ap.add_argument("--endpoint", default=os.environ.get("SNAPCNC_ENDPOINT",
                                                         "tcp/127.0.0.1:7447"))
    ap.add_argument("--machine", default="sim")
    return ap


def main() -> int:
    ap = program_arguments(__doc__)
    ap.add_argument("--speed", default="1", help="max or a factor of real time")
    ap.add_argument("--profile", help="trapezoid, jerk, snap, poly5, poly7, poly9 or "
                    "hermite3[:K] (default: the machine's)")
    args = ap.parse_args()
    text = Path(args.program).read_text()
    speed = 0.0 if args.speed == "max" else float(args.speed)
    job = messages.new_job_id(time.time())
    reports: queue.Queue = queue.Queue()

    def on_event(sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if payload.startswith(b'{"type":"job_report"'):
            reports.put(messages.decode(payload, JobReport))

    with zenoh.open(zenoh_config(args.endpoint, listen=False, lease_ms=1000)) as session:
        if not wait_alive(session, args.machine, keys.PROCESSES, 30.0):
            print(f"no machine {args.machine} on {args.endpoint}", file=sys.stderr)
            return 2
        session.declare_subscriber(keys.events(args.machine, "executor"), on_event)
        time.sleep(0.3)  # the subscription reaches the executor
        load = LoadProgram(job, args.program, text, args.profile, speed, validate=True)
        replies = list(session.get(keys.command(args.machine, "interpreter", "load"),
                                   payload=messages.encode(load), timeout=30.0))
        if not replies:
            print("the interpreter did not answer", file=sys.stderr)
            return 2
        if replies[0].err is not None:
            err = messages.decode(replies[0].err.payload.to_bytes(), ErrorReply)
            print(f"refused: {err.code}: {err.message}", file=sys.stderr)
            return 1
        while True:
            rep = reports.get(timeout=600)
            if rep.job == job:
                break
    print(f"job {rep.job} {'completed' if rep.completed else 'FAILED'}: cycle "
          f"{rep.cycle_time:.3f} s, final position "
          + " ".join(f"{a}={v:.4f}" for a, v in zip("xyz", rep.final_position)) + " mm")
    if rep.contour.get("samples"):
        print(f"contour error RMS {rep.contour['contour']['rms'] * 1e3:.2f} µm, "
              f"max {rep.contour['contour']['max'] * 1e3:.2f} µm")
    if rep.error:
        print(f"error: {rep.error}")
    return 0 if rep.completed and not rep.violations else 1


if __name__ == "__main__":
    sys.exit(main())
