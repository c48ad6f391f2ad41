"""``snapcnc ctl``: the operator's commands to a running machine (``snapcnc up``), from
the shell — the same executor commands a script or the terminal UI sends — and
``ctl watch``, the status followed from a shell."""
from __future__ import annotations

import argparse
import json
import queue
import sys
import time
from pathlib import Path

from protocol import keys, messages
from protocol.bus import Node, RequestFailed, resolve_endpoint
from protocol.config import load_machine
from protocol.errors import ProtocolError
from snapcnc.job import home_and_wait
from protocol.messages import (MDI_NAME, Configure, Event, FeedOverride, Home, JobReport, Jog,
                               LoadProgram, LogsRequest, OptionalStop, RapidOverride,
                               SpindleOverride, Status, TouchOff)

COMMANDS = ("start", "hold", "resume", "stop", "estop", "reset", "feed", "rapid_override",
            "spindle_override",
            "optional_stop", "jog", "home", "touch_off", "offsets", "tools", "mdi", "run",
            "continue", "watch", "configure", "logs",
            "motion", "position", "time", "version", "config", "states", "command_log",
            "position_log")
USAGE = {"feed": "feed PERCENT (0-200)",
         "spindle_override": "spindle_override PERCENT (0-200: of the programmed speed)",
         "rapid_override": "rapid_override PERCENT (0-100: of the rapids' speed)",
         "mdi": "mdi G-CODE ... (one line run at once from where the machine stands; waits "
                "for its report)",
         "optional_stop": "optional_stop on|off (whether a program's M1 pauses it)",
         "jog": "jog AXIS MM (increment) | jog AXIS + / - / 0 (continuous, 0 stops) | "
                "jog to X,Y,Z",
         "home": "home [AXIS ...] (every axis by default, in the machine's homing order; "
                 "waits for the sequence to end)",
         "touch_off": "touch_off AXIS VALUE [G54..G59.3] (the work coordinate where the "
                      "machine stands is VALUE: G10 L20)",
         "offsets": "offsets (the work offsets G54-G59.3, G92, the system in effect)",
         "tools": "tools (the tool table: each tool's offsets and diameter, mm)",
         "run": "run PROGRAM (load it from where the machine stands, wait for its report: "
                "a summary; the job report as JSON with --json; from a line with "
                "--from-line N)",
         "continue": "continue (the program G88 stopped for a manual retract goes on from "
                     "where the machine stands, once the tool is jogged out; waits for its "
                     "report as run does)",
         "watch": "watch [SECONDS] (a line of status every --every s, JSON lines with "
                  "--json; until Ctrl-C, or for SECONDS)",
         "configure": "configure MACHINE.toml (every process restarts with it; IDLE only)",
         "logs": "logs PROCESS [LINES] (the last lines of its log; default 50)"}


def add_parser(sub) -> None:
    ctl = sub.add_parser("ctl", help="send an operator command to a running machine",
                         description="Send one command to the executor of a running "
                         "machine (`snapcnc up`) and print its reply as JSON: "
                         + ", ".join(COMMANDS) + ". A refused command exits 1 naming "
                         "the machine state.")
    ctl.add_argument("name", choices=COMMANDS, metavar="COMMAND",
                     help="one of " + ", ".join(COMMANDS))
    ctl.add_argument("args", nargs="*", metavar="ARG", help="; ".join(USAGE.values()))
    ctl.add_argument("--speed", type=float, default=1.0,
                     help="run: the machine clock (1 = real time, 0 = as fast as possible)")
    ctl.add_argument("--jog-speed", type=float, metavar="MM/S",
                     help="jog: its speed (default machine.jog_velocity)")
    ctl.add_argument("--single-block", action="store_true",
                     help="run: a pause after every line that moves (ctl resume: the next)")
    ctl.add_argument("--from-line", type=int, metavar="N",
                     help="run: from line N (the program read from its start, nothing "
                     "before N moving, then a safe approach: docs/manual.md)")
    ctl.add_argument("--json", action="store_true",
                     help="run: the job report as JSON; watch: JSON lines")
    ctl.add_argument("--every", type=float, default=0.2, metavar="S",
                     help="watch: seconds between two lines (default 0.2)")
    ctl.add_argument("--machine", metavar="FILE", help="machine TOML")
    ctl.add_argument("--endpoint", help="the machine's zenoh endpoint (default: "
                     "$SNAPCNC_ENDPOINT or bus.endpoint)")


def _message(name: str, args: list[str], jog_speed: float | None = None):
    """The command's payload from its arguments (ValueError: they do not fit)."""
    if name == "feed":
        (percent,) = args
        return FeedOverride(float(percent) / 100.0)
    if name in ("spindle_override", "rapid_override"):
        (percent,) = args
        kind = SpindleOverride if name == "spindle_override" else RapidOverride
        return kind(float(percent) / 100.0)
    if name == "mdi":
        if not args:
            raise ValueError("mdi takes a line of G-code")
        return MDI_NAME, " ".join(args) + "\n"
    if name == "optional_stop":
        (switch,) = args
        if switch not in ("on", "off"):
            raise ValueError(switch)
        return OptionalStop(switch == "on")
    if name == "jog":
        what, value = args
        if what == "to":
            return Jog("to", target=[float(v) for v in value.split(",")], speed=jog_speed)
        if value in ("+", "-", "0"):
            return Jog("continuous", what, {"+": 1, "-": -1, "0": 0}[value], speed=jog_speed)
        return Jog("increment", what, distance=float(value), speed=jog_speed)
    if name == "home":
        if not set(args) <= set("xyz") or len(set(args)) != len(args):
            raise ValueError(args)
        return Home(list(args) if args else None)
    if name == "touch_off":
        axis, value, *system = args
        if axis not in ("x", "y", "z") or len(system) > 1:
            raise ValueError(args)
        return TouchOff(axis, float(value), system[0].upper() if system else None)
    if name == "run":  # read here, on the operator's host (OSError: it cannot be)
        (program,) = args
        return Path(program).name, Path(program).read_text(encoding="utf-8")
    if name == "watch":
        if len(args) > 1:
            raise ValueError("watch takes [SECONDS]")
        seconds = float(args[0]) if args else None
        if seconds is not None and not seconds > 0:
            raise ValueError("watch SECONDS must be positive")
        return seconds
    if name == "logs":
        process, *lines = args
        if len(lines) > 1:
            raise ValueError("logs takes PROCESS [LINES]")
        return LogsRequest(process, int(lines[0]) if lines else 50)
    if name == "configure":
        (path,) = args
        return Configure(Path(path).read_text(encoding="utf-8"))
    if args:
        raise ValueError(f"{name} takes no argument")
    return None


def cmd_ctl(args: argparse.Namespace) -> int:
    cfg = load_machine(args.machine)
    try:
        msg = _message(args.name, args.args, args.jog_speed)
    except OSError as exc:
        print(f"snapcnc ctl: {exc}", file=sys.stderr)
        return 2
    except ValueError:
        print(f"snapcnc ctl: usage: {USAGE.get(args.name, args.name)}", file=sys.stderr)
        return 2
    with Node("ctl", cfg, resolve_endpoint(args.endpoint, cfg)) as node:
        try:
            needs = {"run": keys.PROCESSES, "mdi": keys.PROCESSES, "continue": keys.PROCESSES,
                     "logs": [keys.LAUNCHER],
                     "touch_off": ["interpreter"], "offsets": ["interpreter"],
                     "tools": ["interpreter"]}
            node.wait_alive(needs.get(args.name, ["executor"]), 10.0)
        except TimeoutError:
            print(f"snapcnc ctl: the processes of machine {cfg.name} do not answer",
                  file=sys.stderr)
            return 2
        try:
            if args.name in ("run", "mdi"):
                run = args.name == "run"
                return _run(node, msg, args.speed, args.json, args.from_line if run else None,
                            args.single_block and run)
            if args.name == "continue":
                return _follow(node, "continue", args.speed, args.json, lambda job: node.request(
                    "interpreter", "continue", messages.ContinueProgram(job)))
            if args.name == "watch":
                return watch(node, msg, max(args.every, 0.02), args.json)
            if args.name == "home":
                return _home(node, msg)
            process = keys.LAUNCHER if args.name in ("configure", "logs") else \
                "interpreter" if args.name in ("touch_off", "offsets", "tools") else "executor"
            reply = node.request(process, args.name, msg, timeout=10.0)
            if args.name == "logs":
                print(f"# {reply.data['path']}")
                print("\n".join(reply.data["lines"]))
                return 0
        except RequestFailed as exc:
            e = exc.error
            print(f"snapcnc ctl: {args.name}: {e.message} [{e.code}]", file=sys.stderr)
            return 1
    print(json.dumps(reply.data, indent=1))
    return 0


def _run(node: Node, program: tuple[str, str], speed: float, as_json: bool,
         from_line: int | None = None, single_block: bool = False) -> int:
    """Load ``program`` from where the machine stands, wait for its job report and print
    it as ``snapcnc run`` does (a summary; ``as_json``: the report itself, as JSON)."""
    name, text = program  # (sent as text: the machine reads paths only in its program
    # folders, machine.program_dirs)
    return _follow(node, name, speed, as_json, lambda job: node.request(
        "interpreter", "load", LoadProgram(job, name, text, speed=speed, origin=None,
                                           from_line=from_line,
                                           validate=from_line is not None,
                                           single_block=single_block)))


def _follow(node: Node, name: str, speed: float, as_json: bool, begin) -> int:
    """``begin(job)`` (a load, a continue), then wait for the job's report and print it;
    at G88's stop for a manual retract, what the operator does next."""
    from snapcnc.job import Outcome, print_summary, summary
    reports: queue.Queue = queue.Queue()
    events: list[Event] = []
    job = messages.new_job_id(time.time())

    def on_event(sample) -> None:
        msg = messages.decode(sample.payload.to_bytes(), (JobReport, Event))
        if msg.job != job:
            return
        if isinstance(msg, Event):
            events.append(msg)
        if isinstance(msg, JobReport) or msg.kind == "error":
            reports.put(msg)
    node.subscribe(keys.events_any(node.machine), on_event)
    began = time.monotonic()
    begin(job)
    msg = reports.get(timeout=3600)  # the report, or the first error of the job
    if isinstance(msg, Event):
        print(f"snapcnc ctl: run: {msg.message}", file=sys.stderr)
        return 1
    stop = [e for e in events if e.kind == "manual_retract" and not e.data.get("given_up")]
    if stop:
        print(f"{stop[-1].message} (snapcnc ctl jog …, then snapcnc ctl continue)",
              file=sys.stderr)
    if as_json:  # the job report as the executor sent it
        print(json.dumps(messages.to_obj(msg), indent=1))
        return 0 if msg.completed else 1
    s = summary(Outcome(msg, time.monotonic() - began, events=list(events)), name, speed)
    print_summary(s)
    return 0 if s["completed"] else 1


def _home(node: Node, msg: Home) -> int:
    """Home, printing its steps as they come, then the axes homed and where the machine
    stands (1 if any asked for is not homed)."""
    def on_event(sample) -> None:
        try:
            ev = messages.decode(sample.payload.to_bytes(), Event)
        except ProtocolError:
            return
        if ev.kind in ("homing", "homed", "warning", "error"):
            print(ev.message, flush=True)
    node.subscribe(keys.events(node.machine, "executor"), on_event)
    asked, data = home_and_wait(node, msg)
    time.sleep(0.1)  # (the last events printed first)
    homed = dict(zip("xyz", data["homed"]))
    print(json.dumps({"homed": homed, "here": data["here"]}, indent=1))
    return 0 if all(homed[a] for a in asked) else 1


def status_line(s: Status) -> str:
    """One status sample as an operator reads it in a shell."""
    pos = "  ".join(f"{a} {v:9.4f}" for a, v in zip("XYZ", s.position))
    speed = sum(v * v for v in s.velocity) ** 0.5
    job = f"job {s.job} line {s.line:<5}" if s.job is not None else "no job"
    total = f"{s.duration:.2f}" + ("" if s.duration_final else "+")
    return (f"{s.state.upper():<6} {job}  {pos}  {speed:7.2f} mm/s  feed "
            f"{s.feed * 100:3.0f} %  t {s.t:.2f} / {total} s")


def watch(node: Node, seconds: float | None, every: float, as_json: bool) -> int:
    """Print the executor's status every ``every`` s (the latest sample; JSON lines with
    ``as_json``) until Ctrl-C, or for ``seconds``; 1 if no status comes within 2 s."""
    latest: list[Status] = []

    def on_status(sample) -> None:
        try:
            latest[:] = [messages.decode(sample.payload.to_bytes(), Status)]
        except ProtocolError:
            pass  # (a bad sample: the next one)
    node.subscribe(keys.status(node.machine, "executor"), on_status)
    end = None if seconds is None else time.monotonic() + seconds
    deadline = time.monotonic() + 2.0
    while not latest:
        if time.monotonic() > deadline:
            print("snapcnc ctl: watch: no status from the executor in 2 s", file=sys.stderr)
            return 1
        time.sleep(0.01)
    try:
        while end is None or time.monotonic() < end:
            s = latest[0]
            print(json.dumps(messages.to_obj(s)) if as_json else status_line(s), flush=True)
            time.sleep(every)
    except KeyboardInterrupt:
        pass
    return 0
