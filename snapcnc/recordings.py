"""``snapcnc recover``, ``replay``, ``report``, and where ``--record`` writes by default."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from protocol.bus import ENDPOINT_ENV, resolve_endpoint
from protocol.config import parse_machine
from snapcnc.arguments import speed_factor

DEFAULT_DIR = Path("recordings")


def record_path(given: str | None, what: str) -> Path:
    """``--record FILE``, or ``recordings/<what>-<date>-<time>.mcap`` for ``--record``."""
    if given:
        path = Path(given)
    else:
        path = DEFAULT_DIR / f"{Path(what).stem}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def add_record_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", nargs="?", const="", default=None, metavar="FILE",
                   help="record all bus traffic to this MCAP file (default with no FILE: "
                   "recordings/<program>-<date>-<time>.mcap)")
    p.add_argument("--record-exclude", action="append", default=[], metavar="TOPIC",
                   help="with --record: leave out keys ending in /TOPIC (e.g. trace)")


def add_parsers(sub) -> None:
    rec = sub.add_parser("recover", help="make a killed recorder's file valid again",
                         description="Rewrite FILE (a recording whose writer was killed) "
                         "as a valid MCAP keeping every complete message.")
    rec.add_argument("file", metavar="FILE")
    rec.add_argument("--out", help="write here instead of rewriting FILE")
    rp = sub.add_parser("replay", help="republish a recording on the bus",
                        description="Republish FILE on the bus as a live machine would, "
                        "for scripts and the UI.")
    rp.add_argument("file", metavar="FILE")
    rp.add_argument("--speed", type=speed_factor, default=1.0, metavar="max|FACTOR",
                    help="pace: 1 = as recorded (default), max = as fast as possible")
    rp.add_argument("--machine", metavar="NAME", help="publish under this machine name")
    rp.add_argument("--endpoint", help=f"endpoint to listen on (default: ${ENDPOINT_ENV} "
                    "or tcp/127.0.0.1:7447)")
    rp.add_argument("--wait", type=float, default=10.0, metavar="S",
                    help="wait up to S seconds for a subscriber before starting (10)")
    rt = sub.add_parser("report", help="what a recording shows: the thesis's numbers",
                        description="Cycle time, path length, contour error, corner error "
                        "area, per-axis maxima against the limits, violations and "
                        "acceleration spectrum thresholds of each job in FILE.")
    rt.add_argument("file", metavar="FILE")
    rt.add_argument("--json", action="store_true")
    rt.add_argument("--plot", metavar="OUT.png", help="draw the sheet (needs matplotlib)")


def _exists(path: str) -> bool:
    if not Path(path).is_file():
        print(f"snapcnc: {path}: no such recording", file=sys.stderr)
        return False
    return True


def cmd_recover(args: argparse.Namespace) -> int:
    from protocol.recording import recover
    if not _exists(args.file):
        return 2
    try:
        r = recover(args.file, args.out)
    except ValueError as exc:
        print(f"snapcnc recover: {exc}", file=sys.stderr)
        return 2
    print(f"{r['file']}: {r['messages']} messages on {r['channels']} channels kept; "
          f"{r['reason']}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from snapcnc.replay import replay
    if not _exists(args.file):
        return 2
    endpoint = resolve_endpoint(args.endpoint, parse_machine())  # as `snapcnc up` does
    try:
        r = replay(args.file, endpoint, args.speed, args.machine, args.wait)
    except ValueError as exc:
        print(f"snapcnc replay: {exc}", file=sys.stderr)
        return 2
    print(f"replayed {r['messages']} messages ({r['seconds']:.3f} s recorded) as machine "
          f"{r['machine']} on {endpoint}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from snapcnc.report import analyse, print_report, report_of
    if not _exists(args.file):
        return 2
    try:
        cfg, meta, jobs = analyse(args.file)
    except (ValueError, OSError) as exc:
        print(f"snapcnc report: {args.file}: {exc}", file=sys.stderr)
        return 2
    rep = report_of(args.file, cfg, meta, jobs)
    print(json.dumps(rep, indent=1) if args.json else "\n".join(print_report(rep)))
    status = 0 if all(j["completed"] for j in rep["jobs"]) else 1  # a job that did not
    # complete is not a clean run, whatever the numbers
    if args.plot:  # the numbers above never need matplotlib; the picture does
        from snapcnc.plot import plot
        if not jobs:
            print("snapcnc report: no job to plot", file=sys.stderr)
            return 1
        try:
            plot(cfg, jobs[-1], args.plot)
        except RuntimeError as exc:
            print(f"snapcnc report: {exc}", file=sys.stderr)
            return 1
    return status
