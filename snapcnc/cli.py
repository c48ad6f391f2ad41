"""The ``snapcnc`` command line."""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
from pathlib import Path

from protocol import keys
from protocol.bus import ENDPOINT_ENV, RequestFailed, free_endpoint, software_version
from protocol.config import ConfigError, load_machine
from snapcnc import live, offline, operate, recordings
from snapcnc.arguments import speed_factor
from snapcnc.supervisor import LOG_DIR

SERVICES = ("interpreter", "planner", "blender", "executor", "hardware_sim")


def _tolerance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"tolerance must be a number (mm), got {text!r}")
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"tolerance must be >= 0 (mm), got {text!r}")
    return value


def _profile_name(text: str) -> str:
    from protocol.config import profile_error
    problem = profile_error(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text


def _profile_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", type=_profile_name, metavar="NAME",
                   help="the moves' profile for this run: trapezoid, jerk, snap (blended "
                   "piecewise profiles), poly5, poly7, poly9, hermite3[:K] (point-to-point "
                   "laws, exact stop at each move); default: the machine's")
    p.add_argument("--rapid-profile", type=_profile_name, metavar="NAME",
                   help="G0's profile (default: the machine's rapid_profile, else --profile)")


def _path_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tolerance", type=_tolerance, metavar="MM",
                   help="path tolerance for blending corners (default: the machine's; "
                   "G64 P in the program overrides, 0 = exact stop)")
    p.add_argument("--blend", choices=("lookahead", "superposition", "polynomial", "none"),
                   help="how corners are blended (default: the machine's)")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="snapcnc", description="Snap-limited CNC motion "
                                "controller: G-code to steps through processes on zenoh.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_run, _add_up, _add_tui, _add_router, recordings.add_parsers,
                operate.add_parser, live.add_parser, _add_service, _add_profile, _add_check, _add_plan,
                _add_spectrum, _add_schema):
        add(sub)
    return p


def _add_run(sub) -> None:
    """``snapcnc run``: a program through every process, its summary."""
    run = sub.add_parser("run", help="run a program on the simulated machine, print a summary",
                         description="Start every process, run PROGRAM through them on the "
                         "simulated machine, print the summary, stop them.")
    run.add_argument("program", metavar="PROGRAM", help="G-code file")
    run.add_argument("--machine", metavar="FILE", help="machine TOML (defaults: thesis prototype)")
    _profile_options(run)
    run.add_argument("--speed", type=speed_factor, default=1.0, metavar="max|FACTOR",
                     help="machine clock: 1 = real time (default), max = as fast as possible")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    _path_options(run)
    run.add_argument("--endpoint", help=f"zenoh endpoint to host (default: ${ENDPOINT_ENV} "
                     "or a free loopback port)")
    recordings.add_record_option(run)


def _add_up(sub) -> None:
    """``snapcnc up``: every process, until Ctrl-C."""
    up = sub.add_parser("up", help="start every process and stay up until Ctrl-C",
                        description="Start every process on the machine's endpoint and stay "
                        "up until Ctrl-C, so scripts (and the UI) can drive the machine.")
    up.add_argument("--machine", metavar="FILE", help="machine TOML")
    up.add_argument("--endpoint", help=f"zenoh endpoint to host (default: ${ENDPOINT_ENV} "
                    "or bus.endpoint)")
    up.add_argument("--only", type=_process_list, metavar="P,Q",
                    help="start only these processes (the others run on another host, "
                    "joined through a router: bus.mode = \"client\"); one of "
                    + ", ".join(keys.PROCESSES))
    recordings.add_record_option(up)


def _add_tui(sub) -> None:
    """``snapcnc tui``: the terminal UI."""
    tui = sub.add_parser("tui", help="operate the machine from a terminal UI",
                         description="The terminal UI (Textual). With no --connect it starts "
                         "the machine's processes here (as `snapcnc up` does) and connects "
                         "to them; with --connect it attaches to a machine already on the "
                         "bus; with --replay it shows a recording as a live machine.")
    tui.add_argument("--connect", metavar="ENDPOINT", help="attach to a running machine")
    tui.add_argument("--machine", metavar="NAME", help="the machine's name on the bus "
                     "(with --connect or --replay; default: the machine file's)")
    tui.add_argument("--config", metavar="FILE", help="machine TOML (the embedded machine's, "
                     "or a remote one's [bus] access)")
    tui.add_argument("--endpoint", help="the embedded machine's endpoint (default: "
                     f"${ENDPOINT_ENV} or bus.endpoint)")
    tui.add_argument("--program", metavar="FILE", help="open this G-code file")
    tui.add_argument("--replay", metavar="FILE.mcap", help="show a recording through "
                     "`snapcnc replay` as a live machine")


def _add_router(sub) -> None:
    """``snapcnc router``: a zenoh router for several hosts."""
    rt = sub.add_parser("router", help="a zenoh router joining processes on several hosts",
                        description="Run a zenoh router (a Python process in router mode) "
                        "until Ctrl-C; hosts whose machine file says bus.mode = \"client\" "
                        "and bus.endpoint = one of its endpoints join through it.  The "
                        "machine file's credentials and operators apply here too.")
    rt.add_argument("--listen", action="append", required=True, metavar="ENDPOINT",
                    help="an endpoint to listen on, e.g. tcp/10.0.0.1:7447 (repeatable)")
    rt.add_argument("--machine", metavar="FILE", help="machine TOML (its [bus] access)")


def _add_service(sub) -> None:
    """``snapcnc service NAME``: one process in the foreground."""
    svc = sub.add_parser("service", help="run one process in the foreground",
                         description="Run one process (as `python -m services.NAME`).",
                         add_help=False)
    svc.add_argument("name", choices=SERVICES, metavar="NAME",
                     help="one of " + ", ".join(SERVICES))
    svc.add_argument("rest", nargs=argparse.REMAINDER,
                     help="the process's own options (--machine, --endpoint, --listen); "
                     "see `snapcnc service NAME --help`")
    svc.add_argument("-h", "--help", action="store_true", dest="svc_help")


def _add_profile(sub) -> None:
    """``snapcnc profile``: a 1-D profile or a point-to-point law."""
    prof = sub.add_parser("profile", help="a 1-D rest-to-rest profile",
                          description="Plan a 1-D rest-to-rest profile and print its periods "
                          "and duration; with --samples, N evenly spaced exact samples.")
    kind = prof.add_mutually_exclusive_group(required=True)
    kind.add_argument("--order", type=int, choices=(2, 3, 4),
                      help="2 trapezoid, 3 seven segments (jerk), 4 fifteen segments (snap)")
    kind.add_argument("--law", type=_profile_name, metavar="LAW",
                      help="a point-to-point law: poly5, poly7, poly9 (3-4-5, 4-5-6-7, 9th "
                      "order) or hermite3[:K] (three Hermite pieces), at its shortest "
                      "duration within the limits given")
    kind.add_argument("--laws-table", action="store_true",
                      help="the laws' peak derivatives beside the published ones (P1, P2)")
    kind.add_argument("--hermite-tables", action="store_true",
                      help="the Hermite trajectories and their baselines beside the "
                      "published tables (H44, H61, H62, H53)")
    prof.add_argument("--dx", type=float, help="distance (mm)")
    prof.add_argument("--v", type=float, default=math.inf, help="velocity limit (mm/s)")
    prof.add_argument("--a", type=float, default=math.inf, help="acceleration limit (mm/s²)")
    prof.add_argument("--j", type=float, default=math.inf, help="jerk limit (mm/s³)")
    prof.add_argument("--d", type=float, default=math.inf, help="snap limit (mm/s⁴)")
    prof.add_argument("--samples", type=int, metavar="N", help="N samples over the duration")
    prof.add_argument("--json", action="store_true", help="print JSON")


def _add_check(sub) -> None:
    """``snapcnc check``: programs interpreted, not run."""
    chk = sub.add_parser("check", help="interpret programs without running them",
                         description="Interpret each PROGRAM: a one-line summary when it is "
                         "valid (blocks, path length, bounding box, a lower bound of its "
                         "time — or with --time the planned time); otherwise every error "
                         "as file:line:col: message, exit 1.")
    chk.add_argument("programs", nargs="+", metavar="PROGRAM")
    chk.add_argument("--machine", metavar="FILE", help="machine TOML (speeds and limits)")
    chk.add_argument("--time", action="store_true",
                     help="also plan each program to give its cycle time (as long as plan)")
    chk.add_argument("--json", action="store_true", help="print JSON")


def _add_plan(sub) -> None:
    """``snapcnc plan``: a program planned offline."""
    pl = sub.add_parser("plan", help="interpret and plan a program offline",
                        description="Interpret and plan PROGRAM without processes: a table "
                        "per block and the totals; --out writes exactly evaluated samples.")
    pl.add_argument("program", metavar="PROGRAM")
    pl.add_argument("--machine", metavar="FILE", help="machine TOML")
    _profile_options(pl)
    pl.add_argument("--json", action="store_true", help="print JSON")
    _path_options(pl)
    pl.add_argument("--samples", type=float, metavar="RATE",
                    help="sample rate (Hz) for --out")
    pl.add_argument("--out", metavar="FILE", help="samples to FILE: .csv or .npz "
                    "(t, position, v, a, j, snap per axis)")
    pl.add_argument("--verify", action="store_true",
                    help="also sample the limits on the exact motion at 8 kHz")


def _add_spectrum(sub) -> None:
    """``snapcnc spectrum``: the acceleration spectrum."""
    sp = sub.add_parser("spectrum", help="acceleration spectrum and its threshold frequency",
                        description="Single-sided amplitude spectrum 2·|FFT|/N of each "
                        "axis's acceleration (of PROGRAM, or of a 1-D profile given by "
                        "--order --dx --v --a [--j --d]) and the frequency beyond which it "
                        "stays under --threshold.")
    sp.add_argument("program", nargs="?", metavar="PROGRAM")
    sp.add_argument("--machine", metavar="FILE")
    _profile_options(sp)
    _path_options(sp)
    sp.add_argument("--order", type=int, choices=(2, 3, 4))
    sp.add_argument("--dx", type=float)
    sp.add_argument("--v", type=float)
    sp.add_argument("--a", type=float)
    sp.add_argument("--j", type=float, default=math.inf)
    sp.add_argument("--d", type=float, default=math.inf)
    sp.add_argument("--rate", type=float, default=1000.0, help="sample rate, Hz (1000)")
    sp.add_argument("--threshold", type=float, default=0.05,
                    help="amplitude threshold, mm/s² (0.05)")
    sp.add_argument("--out", metavar="FILE", help="the spectra as CSV")
    sp.add_argument("--json", action="store_true")


def _add_schema(sub) -> None:
    """``snapcnc schema`` and ``snapcnc version``."""
    sch = sub.add_parser("schema", help="print the JSON Schema of every protocol message",
                         description="Print the JSON Schema (draft 2020-12) of every "
                         "protocol message, or of one type, as JSON.")
    sch.add_argument("type", nargs="?", metavar="TYPE", help="one message type")
    sub.add_parser("version", help="print the version", description="Print the version.")


def cmd_run(args: argparse.Namespace) -> int:
    from snapcnc.job import Progress, print_summary, run_job, summary
    from snapcnc.supervisor import ProcessDied, Supervisor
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
        record = (recordings.record_path(args.record, args.program)
                  if args.record is not None else None)
        with Supervisor(cfg, endpoint, args.machine, log_dir=LOG_DIR / cfg.name,
                        record=record, record_exclude=args.record_exclude,
                        program_dir=Path(path).resolve().parent) as sup:
            outcome = run_job(sup, str(path), text, args.profile, args.speed, progress,
                              tolerance=args.tolerance, blend=args.blend,
                              rapid_profile=args.rapid_profile)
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
    if record is not None and keys.RECORDER in sup.losses:
        print(f"snapcnc run: the recording {record} is incomplete: recorder "
              f"{sup.losses[keys.RECORDER]} (its log: {sup.logs[keys.RECORDER]})",
              file=sys.stderr)
        return 1
    return 0 if s["completed"] else 1


def _process_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in keys.PROCESSES]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown process {', '.join(bad) or text!r}; "
                                         f"choose from {', '.join(keys.PROCESSES)}")
    return names


def cmd_tui(args: argparse.Namespace) -> int:
    """Start the machine (or a replay) unless told to connect, then run the UI."""
    from dataclasses import replace

    from protocol.bus import resolve_endpoint
    from snapcnc.supervisor import Supervisor
    from tui.app import SnapApp
    cfg = load_machine(args.config)
    if args.machine:
        cfg = replace(cfg, data=dict(cfg.data, machine=dict(cfg.data["machine"],
                                                             name=args.machine)))
    if args.connect:
        SnapApp(cfg, args.connect, program=args.program, source="remote").run()
        return 0
    if args.replay:  # the UI opens it (tui.app.SnapApp.open_replay: `snapcnc replay`)
        SnapApp(cfg, free_endpoint(), program=args.replay, source="replay").run()
        return 0
    endpoint = resolve_endpoint(args.endpoint, cfg)
    with Supervisor(cfg, endpoint, args.config, log_dir=LOG_DIR / cfg.name,
                    keep_parameters=True, program_dir=Path(args.program).resolve().parent
                    if args.program else None) as sup:
        stop = threading.Event()
        watcher = threading.Thread(target=_supervise, args=(sup, stop, None), daemon=True)
        watcher.start()
        try:
            SnapApp(cfg, endpoint, program=args.program, source="embedded").run()
        finally:
            stop.set()
            watcher.join()
    return 0


def _supervise(sup, stop: threading.Event, out) -> None:
    """The launcher's watch over its processes until ``stop`` (``up``, the UI's machine):
    each lost process is said (``out``) and started again (Supervisor.check)."""
    while not stop.wait(0.2):
        for name in sup.check():
            if out is not None:
                print(f"snapcnc up: process {name} {sup.losses[name]}; "
                      + ("started again" if name not in sup.given_up else
                         "left down (it keeps dying)") + f"; log {sup.logs[name]}",
                      file=out, flush=True)


def cmd_router(args: argparse.Namespace) -> int:
    from protocol.router import run_router
    return run_router(load_machine(args.machine), args.listen)


def cmd_up(args: argparse.Namespace) -> int:
    from protocol.bus import resolve_endpoint
    from protocol.runtime import stop_on_signals
    from snapcnc.supervisor import ProcessDied, Supervisor
    cfg = load_machine(args.machine)
    endpoint = resolve_endpoint(args.endpoint, cfg)
    record = recordings.record_path(args.record, "up") if args.record is not None else None
    # SIGTERM as Ctrl-C: the processes are stopped (SIGTERM, then SIGKILL after a grace)
    # before the launcher exits
    stop = threading.Event()
    stop_on_signals(stop)
    try:
        with Supervisor(cfg, endpoint, args.machine, log_dir=LOG_DIR / cfg.name,
                        record=record, record_exclude=args.record_exclude,
                        only=args.only, keep_parameters=True) as sup:
            print(f"snapcnc up: machine {cfg.name} on {endpoint}; processes "
                  + ", ".join(f"{n} ({pid})" for n, pid in sup.pids().items())
                  + f"; logs in {sup.log_dir}; Ctrl-C to stop", flush=True)
            _supervise(sup, stop, sys.stderr)
    except ProcessDied as exc:
        print(f"snapcnc up: {exc}", file=sys.stderr)
        return 1
    print("snapcnc up: stopped", file=sys.stderr)
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    from protocol.messages import REGISTRY, all_schemas, json_schema
    if args.type is None:
        print(json.dumps(all_schemas(), indent=1))
        return 0
    if args.type not in REGISTRY:
        print(f"snapcnc schema: no message type {args.type!r} (there are "
              f"{', '.join(sorted(REGISTRY))})", file=sys.stderr)
        return 2
    print(json.dumps(json_schema(REGISTRY[args.type]), indent=1))
    return 0


def cmd_service(args: argparse.Namespace) -> int:
    import runpy
    from snapcnc.supervisor import MODULES
    rest = args.rest + (["--help"] if args.svc_help else [])
    sys.argv = [f"snapcnc service {args.name}"] + rest
    runpy.run_module(MODULES[args.name], run_name="__main__")
    return 0


OFFLINE = ("check", "profile", "plan", "spectrum")  # commands that only compute and write


def _terminated(signum, frame) -> None:
    """SIGTERM as Ctrl-C is: the command unwinds, so its temporary and partial files go."""
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command in OFFLINE and argv is None:  # (run as the command, not in a test)
        signal.signal(signal.SIGTERM, _terminated)
    try:
        if args.command == "version":
            print(f"snapcnc {software_version()} (protocol v1)")
            return 0
        commands = {"run": cmd_run, "schema": cmd_schema, "up": cmd_up, "service": cmd_service,
                    "check": offline.cmd_check, "profile": offline.cmd_profile,
                    "plan": offline.cmd_plan, "spectrum": offline.cmd_spectrum,
                    "recover": recordings.cmd_recover, "replay": recordings.cmd_replay,
                    "report": recordings.cmd_report, "ctl": operate.cmd_ctl, "router": cmd_router, "tui": cmd_tui,
                    "foxglove": live.cmd_foxglove}
        return commands[args.command](args)
    except ConfigError as exc:
        print(f"snapcnc {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
