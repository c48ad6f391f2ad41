"""Print a running machine's status and events as they come (`snapcnc up` or a replay).

    python examples/scripts/watch_status.py [--endpoint tcp/127.0.0.1:7447]
        [--machine sim] [--seconds 10] [--until-report]

Only zenoh and snapcnc's protocol package: the executor's status (10 Hz, may drop) and
every process's events.  ``--until-report`` stops after the first job report.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading

import zenoh

from protocol import keys, messages
from protocol.bus import zenoh_config
from protocol.errors import ProtocolError
from protocol.messages import Event, JobReport, Status


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--endpoint", default=os.environ.get("SNAPCNC_ENDPOINT",
                                                         "tcp/127.0.0.1:7447"))
    ap.add_argument("--machine", default="sim")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--until-report", action="store_true")
    args = ap.parse_args()
    done = threading.Event()
    lock = threading.Lock()

    def show(line: str) -> None:
        with lock:
            print(line, flush=True)

    def on_status(sample: zenoh.Sample) -> None:
        s = messages.decode(sample.payload.to_bytes(), Status)
        show(f"status job {s.job} {s.state} line {s.line} t {s.t:.3f}/{s.duration:.3f} s "
             "position " + " ".join(f"{v:.3f}" for v in s.position))

    def on_event(sample: zenoh.Sample) -> None:
        try:
            msg = messages.decode(sample.payload.to_bytes(), (Event, JobReport))
        except ProtocolError:
            return  # another process's message type: not ours to show
        if isinstance(msg, JobReport):
            show(f"report job {msg.job}: {'completed' if msg.completed else 'FAILED'}, "
                 f"cycle {msg.cycle_time:.3f} s, final "
                 + " ".join(f"{v:.4f}" for v in msg.final_position))
            if args.until_report:
                done.set()
        else:
            show(f"event {msg.process} {msg.kind}: {msg.message}")

    with zenoh.open(zenoh_config(args.endpoint, listen=False, lease_ms=1000)) as session:
        session.declare_subscriber(keys.status(args.machine, "executor"), on_status)
        session.declare_subscriber(keys.events_any(args.machine), on_event)
        show(f"watching machine {args.machine} on {args.endpoint}")
        done.wait(args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
