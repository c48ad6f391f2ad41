"""The ``snapcnc`` command line."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from motion.profiles import ORDER_NAMES, InfeasibleProfile, Limits, plan_profile
from protocol.bus import ENDPOINT_ENV, RequestFailed, free_endpoint, software_version
from protocol.config import ConfigError, load_machine

SERVICES = ("interpreter", "planner", "blender", "executor", "hardware_sim")


def _speed(text: str) -> float:
    """``max`` -> 0 (as fast as possible), else a positive factor of real time."""
    if text == "max":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be 'max' or a number, got {text!r}")
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"speed must be positive, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="snapcnc", description="Snap-limited CNC motion "
                                "controller: G-code to steps through processes on zenoh.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a program on the simulated machine, print a summary",
                         description="Start every process, run PROGRAM through them on the "
                         "simulated machine, print the summary, stop them.")
    run.add_argument("program", metavar="PROGRAM", help="G-code file")
    run.add_argument("--machine", metavar="FILE", help="machine TOML (defaults: thesis prototype)")
    run.add_argument("--profile", choices=("trapezoid", "jerk", "snap"),
                     help="profile order for this run (default: the machine's)")
    run.add_argument("--speed", type=_speed, default=1.0, metavar="max|FACTOR",
                     help="machine clock: 1 = real time (default), max = as fast as possible")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("--endpoint", help=f"zenoh endpoint to host (default: ${ENDPOINT_ENV} "
                     "or a free loopback port)")

    up = sub.add_parser("up", help="start every process and stay up until Ctrl-C",
                        description="Start every process on the machine's endpoint and stay "
                        "up until Ctrl-C, so scripts (and the UI) can drive the machine.")
    up.add_argument("--machine", metavar="FILE", help="machine TOML")
    up.add_argument("--endpoint", help=f"zenoh endpoint to host (default: ${ENDPOINT_ENV} "
                    "or bus.endpoint)")

    svc = sub.add_parser("service", help="run one process in the foreground",
                         description="Run one process (as `python -m services.NAME`).",
                         add_help=False)
    svc.add_argument("name", choices=SERVICES, metavar="NAME",
                     help="one of " + ", ".join(SERVICES))
    svc.add_argument("rest", nargs=argparse.REMAINDER,
                     help="the process's own options (--machine, --endpoint, --listen); "
                     "see `snapcnc service NAME --help`")
    svc.add_argument("-h", "--help", action="store_true", dest="svc_help")

    prof = sub.add_parser("profile", help="a 1-D rest-to-rest profile",
                          description="Plan a 1-D rest-to-rest profile and print its periods "
                          "and duration; with --samples, N evenly spaced exact samples.")
    prof.add_argument("--order", type=int, choices=(2, 3, 4), required=True,
                      help="2 trapezoid, 3 seven segments (jerk), 4 fifteen segments (snap)")
    prof.add_argument("--dx", type=float, required=True, help="distance (mm)")
    prof.add_argument("--v", type=float, required=True, help="velocity limit (mm/s)")
    prof.add_argument("--a", type=float, required=True, help="acceleration limit (mm/s²)")
    prof.add_argument("--j", type=float, default=math.inf, help="jerk limit (mm/s³)")
    prof.add_argument("--d", type=float, default=math.inf, help="snap limit (mm/s⁴)")
    prof.add_argument("--samples", type=int, metavar="N", help="N samples over the duration")
    prof.add_argument("--json", action="store_true", help="print JSON")

    chk = sub.add_parser("check", help="interpret programs without running them",
                         description="Interpret each PROGRAM: a one-line summary when it is "
                         "valid; otherwise every error as file:line:col: message, exit 1.")
    chk.add_argument("programs", nargs="+", metavar="PROGRAM")
    chk.add_argument("--json", action="store_true", help="print JSON")

    sub.add_parser("version", help="print the version", description="Print the version.")
    return p


def cmd_profile(args: argparse.Namespace) -> int:
    try:
        p = plan_profile(args.order, args.dx, Limits(args.v, args.a, args.j, args.d))
    except InfeasibleProfile as exc:
        print(f"snapcnc profile: {exc}", file=sys.stderr)
        return 2
    out = {"order": args.order, "name": ORDER_NAMES[args.order], **p.periods,
           "duration": p.duration, "bound": p.bound}
    samples = None
    if args.samples is not None:
        if args.samples < 2:
            print("snapcnc profile: --samples must be at least 2", file=sys.stderr)
            return 2
        t = np.linspace(0.0, p.duration, args.samples)
        samples = np.vstack((t, p.evaluate(t)))
        out["samples"] = {k: samples[i].tolist() for i, k in
                          enumerate(("t", "x", "v", "a", "j", "snap"))}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{ORDER_NAMES[args.order]} profile (order {args.order}), dx {args.dx:g}: bound by "
          f"{p.bound}")
    for k in ("t_d", "t_j", "t_a", "t_v"):
        print(f"  {k} = {p.periods[k]:.9g} s")
    print(f"  duration = {p.duration:.9g} s")
    if samples is not None:
        print(f"{'t':>12} {'x':>14} {'v':>14} {'a':>14} {'j':>14} {'snap':>14}")
        for row in samples.T:
            print(" ".join(f"{x:14.6g}" if i else f"{x:12.6g}" for i, x in enumerate(row)))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from services.interpreter.interpreter import Interpreter, Options
    from services.interpreter.summary import ProgramSummary
    status, results = 0, []
    for name in args.programs:
        try:
            text = Path(name).read_text(encoding="utf-8", errors="strict")
        except (OSError, UnicodeDecodeError) as exc:
            print(f"{name}: cannot read: {exc}", file=sys.stderr)
            status = 1
            continue
        interp = Interpreter(text, Options(file=name))
        summary = ProgramSummary()
        for block in interp.check():
            summary.add(block)
        errors = [str(e) for e in interp.errors]
        if errors:
            status = 1
            for e in errors:
                print(e, file=sys.stderr)
        bbox = summary.bbox
        results.append({"program": name, "valid": not errors, "errors": errors,
                        "blocks": summary.blocks, "moves": summary.moves,
                        "arcs": summary.arcs, "length": summary.length,
                        "dwell": summary.dwell, "bbox": bbox})
        if not errors and not args.json:
            box = ("" if bbox is None else " box " + " ".join(
                f"{a}[{lo:.3f}, {hi:.3f}]" for a, lo, hi in zip("XYZ", *bbox)))
            print(f"{name}: ok, {summary.blocks} blocks ({summary.moves} lines, "
                  f"{summary.arcs} arcs), path {summary.length:.3f} mm{box}")
    if args.json:
        print(json.dumps(results, indent=1))
    return status


def cmd_run(args: argparse.Namespace) -> int:
    from services.launcher.job import Progress, print_summary, run_job, summary
    from services.launcher.supervisor import ProcessDied, Supervisor
    cfg = load_machine(args.machine)
    path = Path(args.program)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        print(f"snapcnc run: cannot read {path}: {exc}", file=sys.stderr)
        return 2
    endpoint = args.endpoint or os.environ.get(ENDPOINT_ENV) or free_endpoint()
    progress = Progress(sys.stdout, len(text.splitlines()),
                        sys.stdout.isatty() and not args.json)
    try:
        with Supervisor(cfg, endpoint, args.machine) as sup:
            outcome = run_job(sup, str(path), text, args.profile, args.speed, progress)
    except RequestFailed as exc:
        progress.clear()
        e = exc.error
        print(f"snapcnc run: {e.message} [{e.process}: {e.code}]", file=sys.stderr)
        return 1
    except (ProcessDied, TimeoutError) as exc:
        progress.clear()
        print(f"snapcnc run: {exc}", file=sys.stderr)
        return 1
    s = summary(outcome, str(path), args.speed)
    if args.json:
        print(json.dumps(s, indent=1))
    else:
        print_summary(s)
    return 0 if s["completed"] else 1


def cmd_up(args: argparse.Namespace) -> int:
    from protocol.bus import resolve_endpoint
    from services.launcher.supervisor import ProcessDied, Supervisor
    cfg = load_machine(args.machine)
    endpoint = resolve_endpoint(args.endpoint, cfg)
    try:
        with Supervisor(cfg, endpoint, args.machine) as sup:
            print(f"snapcnc up: machine {cfg.name} on {endpoint}; processes "
                  + ", ".join(f"{n} ({pid})" for n, pid in sup.pids().items())
                  + "; Ctrl-C to stop", flush=True)
            while True:
                sup.check()
                time.sleep(0.2)
    except ProcessDied as exc:
        print(f"snapcnc up: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("snapcnc up: stopped", file=sys.stderr)
        return 0


def cmd_service(args: argparse.Namespace) -> int:
    import runpy
    from services.launcher.supervisor import MODULES
    rest = args.rest + (["--help"] if args.svc_help else [])
    sys.argv = [f"snapcnc service {args.name}"] + rest
    runpy.run_module(MODULES[args.name], run_name="__main__")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "version":
            print(f"snapcnc {software_version()} (protocol v1)")
            return 0
        return {"run": cmd_run, "up": cmd_up, "service": cmd_service, "check": cmd_check,
                "profile": cmd_profile}[args.command](args)
    except ConfigError as exc:
        print(f"snapcnc {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
