"""Hold a running program on its path, then resume it, as an operator would: a script
using only zenoh and snapcnc's protocol package against a running machine (`snapcnc up`).

    python examples/scripts/hold_resume.py PROGRAM [--endpoint tcp/127.0.0.1:7447]
        [--machine sim] [--hold-after 1.0] [--hold-for 1.0] [--feed PERCENT]

Loads PROGRAM in real time, sends the executor ``hold`` after --hold-after s, waits until
the status shows the machine standing still, keeps it held for --hold-for s, sends
``resume``, and prints where it stopped and the job's report.  Exit 0 when it completed.
"""
from __future__ import annotations

import queue
import sys
import time
from pathlib import Path

import zenoh

from protocol import keys, messages
from protocol.bus import zenoh_config
from protocol.messages import ErrorReply, FeedOverride, JobReport, LoadProgram, Status
from run_program import program_arguments, wait_alive  # (this directory is on the path)


def command(session: zenoh.Session, machine: str, process: str, name: str, msg=None):
    """One command query; its reply data, or SystemExit naming the refusal."""
    payload = messages.encode(msg) if msg is not None else None
    replies = list(session.get(keys.command(machine, process, name), payload=payload,
                               timeout=10.0))
    if not replies:
        raise SystemExit(f"{process} did not answer {name}")
    if replies[0].err is not None:
        err = messages.decode(replies[0].err.payload.to_bytes(), ErrorReply)
        raise SystemExit(f"{name} refused: {err.code}: {err.message}")
    return messages.decode(replies[0].ok.payload.to_bytes()).data


def main() -> int:
    ap = program_arguments(__doc__)
    ap.add_argument("--hold-after", type=float, default=1.0)
    ap.add_argument("--hold-for", type=float, default=1.0)
    ap.add_argument("--feed", type=float, default=100.0, help="feed override, percent")
    args = ap.parse_args()
    job = messages.new_job_id(time.time())
    reports: queue.Queue = queue.Queue()
    latest: dict[str, Status] = {}

    def on_event(sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if payload.startswith(b'{"type":"job_report"'):
            reports.put(messages.decode(payload, JobReport))

    def on_status(sample: zenoh.Sample) -> None:
        latest["s"] = messages.decode(sample.payload.to_bytes(), Status)

    with zenoh.open(zenoh_config(args.endpoint, listen=False, lease_ms=1000)) as session:
        if not wait_alive(session, args.machine, keys.PROCESSES, 30.0):
            print(f"no machine {args.machine} on {args.endpoint}", file=sys.stderr)
            return 2
        session.declare_subscriber(keys.events(args.machine, "executor"), on_event)
        session.declare_subscriber(keys.status(args.machine, "executor"), on_status)
        time.sleep(0.3)
        command(session, args.machine, "executor", "feed", FeedOverride(args.feed / 100))
        command(session, args.machine, "interpreter", "load",
                LoadProgram(job, args.program, Path(args.program).read_text(), speed=1.0))
        time.sleep(args.hold_after)
        t0 = time.monotonic()
        print(f"hold: {command(session, args.machine, 'executor', 'hold')['state']}")
        while not (latest["s"].state == "hold" and not any(latest["s"].velocity)):
            if time.monotonic() - t0 > 10:
                print("the machine did not stop", file=sys.stderr)
                return 1
            time.sleep(0.01)
        s = latest["s"]
        print(f"stopped {time.monotonic() - t0:.3f} s after the hold at line {s.line}, "
              "position " + " ".join(f"{a}={v:.4f}" for a, v in zip("xyz", s.position)))
        time.sleep(args.hold_for)
        print(f"resume: {command(session, args.machine, 'executor', 'resume')['state']}")
        while True:
            rep = reports.get(timeout=600)
            if rep.job == job:
                break
    print(f"job {rep.job} {'completed' if rep.completed else 'FAILED'}: final position "
          + " ".join(f"{a}={v:.4f}" for a, v in zip("xyz", rep.final_position)) + " mm"
          + (f"; {rep.error}" if rep.error else ""))
    return 0 if rep.completed else 1


if __name__ == "__main__":
    sys.exit(main())
