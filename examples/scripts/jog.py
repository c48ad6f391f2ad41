"""Jog a running machine (`snapcnc up`) like a pendant: hold a continuous jog for a
while and release it, step by increments, re-target mid-move, and print where it stops.

    python examples/scripts/jog.py [--endpoint tcp/127.0.0.1:7447] [--machine sim]
        [--axis x] [--hold 0.5] [--step 2.5] [--to X,Y,Z]

Only zenoh and snapcnc's protocol package: the executor's ``jog`` command, its status
telemetry (state MANUAL while jogging, IDLE at rest) and the jog job reports.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import zenoh

from protocol import keys, messages
from protocol.bus import zenoh_config
from protocol.messages import Jog, JobReport, Status

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from hold_resume import command  # noqa: E402  (the scripts share their one helper)
from run_program import wait_alive  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--endpoint", default=os.environ.get("SNAPCNC_ENDPOINT",
                                                         "tcp/127.0.0.1:7447"))
    ap.add_argument("--machine", default="sim")
    ap.add_argument("--axis", default="x", choices=("x", "y", "z"))
    ap.add_argument("--hold", type=float, default=0.5, help="s the continuous jog is held")
    ap.add_argument("--step", type=float, default=2.5, help="mm of each increment")
    ap.add_argument("--to", default="20,10,0", help="X,Y,Z: jog there, re-target mid-way")
    args = ap.parse_args()
    latest: dict[str, Status] = {}
    reports: list[JobReport] = []

    def on_status(sample: zenoh.Sample) -> None:
        latest["s"] = messages.decode(sample.payload.to_bytes(), Status)

    def on_event(sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if payload.startswith(b'{"type":"job_report"'):
            reports.append(messages.decode(payload, JobReport))

    def at_rest(what: str) -> None:
        n = len(reports)
        command(session, args.machine, "executor", "motion")  # (the machine answers)
        deadline = time.monotonic() + 30
        while len(reports) == n or latest.get("s") is None or latest["s"].state != "idle":
            if time.monotonic() > deadline:
                raise SystemExit(f"{what}: the jog did not come to rest")
            time.sleep(0.02)
        rep = reports[-1]
        print(f"{what}: at rest at " + " ".join(f"{a}={v:.4f}" for a, v in
                                               zip("xyz", rep.final_position))
              + f" mm, {'within' if not rep.violations else 'OUTSIDE'} the limits")

    with zenoh.open(zenoh_config(args.endpoint, listen=False, lease_ms=1000)) as session:
        if not wait_alive(session, args.machine, ["executor", "hardware_sim"], 30.0):
            print(f"no machine {args.machine} on {args.endpoint}", file=sys.stderr)
            return 2
        session.declare_subscriber(keys.status(args.machine, "executor"), on_status)
        session.declare_subscriber(keys.events(args.machine, "executor"), on_event)
        time.sleep(0.3)
        ex = ("executor",)
        state = command(session, args.machine, *ex, "jog", Jog("continuous", args.axis, 1))
        print(f"continuous {args.axis}+: {state['state']}")
        time.sleep(args.hold)
        command(session, args.machine, *ex, "jog", Jog("continuous", args.axis, 0))
        at_rest(f"released after {args.hold:g} s")
        for _ in range(2):
            command(session, args.machine, *ex, "jog", Jog("increment", args.axis,
                                                           distance=args.step))
        at_rest(f"two increments of {args.step:g} mm")
        target = [float(v) for v in args.to.split(",")]
        command(session, args.machine, *ex, "jog", Jog("to", target=[2 * t for t in target]))
        time.sleep(0.3)
        r = command(session, args.machine, *ex, "jog", Jog("to", target=target))
        print(f"re-targeted mid-move to {r['target']}")
        at_rest("re-targeted")
    return 0


if __name__ == "__main__":
    sys.exit(main())
