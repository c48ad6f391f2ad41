"""Run one program through the process chain and collect its report (``snapcnc run``)."""
from __future__ import annotations

import queue
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from protocol import keys, messages
from protocol.bus import RequestFailed
from protocol.errors import ProtocolError
from protocol.messages import DERIVATIVES, Event, JobReport, LoadProgram, Status
from snapcnc.supervisor import Supervisor


@dataclass
class Outcome:
    report: JobReport | None
    wall_time: float
    planning_time: float = 0.0
    events: list[Event] = field(default_factory=list)
    lost: dict[str, str] = field(default_factory=dict)  # processes lost during it: why
    parts: list[JobReport] = field(default_factory=list)  # the jobs before ``report``
    # that ended at a G88 stop for a manual retract (the run retracted and went on)


class Progress:
    """A one-line progress display on a terminal (line, elapsed, remaining)."""

    def __init__(self, out: TextIO, lines: int, enabled: bool) -> None:
        self.out, self.lines, self.enabled = out, lines, enabled
        self.shown = False

    def show(self, status: Status, elapsed: float) -> None:
        if not self.enabled:
            return
        remaining = max(0.0, status.duration - status.t)
        self.out.write(f"\r  line {status.line}/{self.lines}  machine {status.t:7.2f} s  "
                       f"elapsed {elapsed:6.1f} s  remaining {remaining:6.2f} s ")
        self.out.flush()
        self.shown = True

    def clear(self) -> None:
        if self.shown:
            self.out.write("\r" + " " * 78 + "\r")
            self.out.flush()


def run_job(sup: Supervisor, name: str, text: str, profile: str | None, speed: float,
            progress: Progress, timeout: float | None = None, tolerance: float | None = None,
            blend: str | None = None, rapid_profile: str | None = None) -> Outcome:
    """Load ``text`` into the interpreter and wait for the executor's job report (an M0
    or M1 pause resumed at once: nobody is there to resume it; at G88's stop for a manual
    retract the run retracts the tool itself, a jog straight out of the hole to where the
    program goes on, and continues the program as a new job: ``Outcome.parts``)."""
    node = sup.node
    inbox: queue.Queue = queue.Queue()
    latest: dict[str, Any] = {}
    job = messages.new_job_id(time.time())

    def on_event(sample) -> None:
        try:
            inbox.put(messages.decode(sample.payload.to_bytes(), (JobReport, Event)))
        except ProtocolError as exc:
            node.report(f"bad event: {exc.message}", level="warning")

    def on_status(sample) -> None:
        latest["status"] = messages.decode(sample.payload.to_bytes(), Status)

    node.subscribe(keys.events_any(node.machine), on_event)
    node.subscribe(keys.status(node.machine, "executor"), on_status)
    homes = sup.cfg.homing_required  # a machine that homes: homed first (in real time),
    # the program from where that leaves it (nothing is placed)
    if homes:
        home_all(node)
    t0 = time.monotonic()
    node.request("interpreter", "load",
                 LoadProgram(job, name, text, profile, speed, validate=True,
                             tolerance=tolerance, blend=blend, rapid_profile=rapid_profile,
                             origin=None if homes else [0.0, 0.0, 0.0]),
                 timeout=messages.VALIDATED_LOAD_TIMEOUT_S)
    out = Outcome(None, 0.0)
    retract: Event | None = None  # G88's stop in the job under way
    while out.report is None:
        for name in sup.check():  # a lost process: the executor stops the job and
            # reports it, unless it is the one lost
            out.lost[name] = sup.losses[name]
            if name == "executor":
                raise sup.died(name)
        if timeout is not None and time.monotonic() - t0 > timeout:
            raise TimeoutError(f"job {job} did not finish within {timeout:g} s")
        try:
            msg = inbox.get(timeout=0.1)
        except queue.Empty:
            if "status" in latest and latest["status"].job == job:
                progress.show(latest["status"], time.monotonic() - t0)
            continue
        if isinstance(msg, JobReport) and msg.job == job:
            out.report = msg
            if retract is not None and msg.completed:  # (stopped at G88's hole)
                out.parts.append(msg)
                job = _retract_and_continue(node, retract.data["clear"], job)
                out.report = retract = None
        elif isinstance(msg, Event) and msg.job == job:
            if msg.kind == "manual_retract" and not msg.data.get("given_up"):
                retract = msg
            out.events.append(msg)
            if msg.kind == "job_planned":
                out.planning_time = float(msg.data.get("planning_time", 0.0))
            elif msg.kind == "pause" and msg.data.get("paused"):
                # M0 (or M1 with the switch on) in an unattended run: it goes on at once
                # (a machine operated with `up` and the UI or `ctl` waits for resume)
                node.request("executor", "resume", timeout=10.0)
            elif msg.kind == "error" and msg.process != "executor":
                _died_first(sup)
                raise RequestFailed(messages.ErrorReply("job_failed", msg.message,
                                                        msg.process, line=msg.line))
    out.wall_time = time.monotonic() - t0
    progress.clear()
    return out


def _retract_and_continue(node, clear: list[float], job: int) -> int:
    """The operator's part at G88's stop, unattended: a jog to ``clear`` (straight out of
    the hole), then ``continue``; the new job's id."""
    node.request("executor", "jog", messages.Jog("to", target=list(clear)), timeout=10.0)
    deadline = time.monotonic() + 600.0
    while node.request("executor", "motion", timeout=5.0).data["state"] != "idle":
        if time.monotonic() > deadline:
            raise TimeoutError("the retract jog did not end within 600 s")
        time.sleep(0.05)
    nxt = messages.new_job_id(time.time())
    nxt = nxt + 1 if nxt == job else nxt
    node.request("interpreter", "continue", messages.ContinueProgram(nxt), timeout=10.0)
    return nxt


def home_and_wait(node, msg: messages.Home, timeout: float = 600.0) -> tuple[list[str], dict]:
    """Start the homing sequence and wait for its end: the axes asked for, and the
    executor's ``motion`` reply then (its state, reason, here, homed)."""
    asked = node.request("executor", "home", msg, timeout=10.0).data["axes"]
    deadline = time.monotonic() + timeout
    while (data := node.request("executor", "motion", timeout=5.0).data)["state"] == "homing":
        if time.monotonic() > deadline:
            raise TimeoutError(f"homing did not end within {timeout:g} s")
        time.sleep(0.05)
    return asked, data


def home_all(node) -> None:
    """Home every axis (RequestFailed: not all are, with the machine's reason)."""
    _, data = home_and_wait(node, messages.Home())
    if not all(data["homed"]):
        raise RequestFailed(messages.ErrorReply("refused", f"homing: {data['reason']}",
                                                "executor"))


def _died_first(sup: Supervisor, grace: float = 1.0) -> None:
    """A stage's error often reports a peer that died: name the dead process instead."""
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline:
        lost = sup.check()
        if lost:
            raise sup.died(lost[0])
        time.sleep(0.05)


def summary(outcome: Outcome, program: str, speed: float) -> dict:
    r = outcome.report
    axes = ("x", "y", "z")
    parts = outcome.parts + [r]
    return {
        "program": program,
        "completed": r.completed and not r.violations,
        "outcome": r.outcome or ("completed" if r.completed and not r.violations
                                 else "failed"),
        "job": r.job,
        "profile": r.profile,
        "speed": "max" if speed == 0 else speed,
        "cycle_time": sum(p.cycle_time for p in parts),  # (the retract jogs not in it)
        "path_time": r.path_time,
        "manual_retracts": [{"job": p.job, "line": p.line, "cycle_time": p.cycle_time,
                             "underruns": p.underruns} for p in outcome.parts],
        "line": r.line,
        "wall_time": outcome.wall_time,
        "planning_time": outcome.planning_time,
        "frames_sent": r.frames_sent,
        "frames_received": r.frames_received,
        "final_position": {
            "steps": dict(zip(axes, r.final_steps)),
            "from_steps_mm": dict(zip(axes, r.final_position)),
            "encoder_counts": r.encoder_counts,
            "from_encoders_mm": r.encoder_position,
        },
        "max_abs": {k: dict(zip(axes, v)) for k, v in r.max_abs.items()},
        "limits": {k: dict(zip(axes, v)) for k, v in r.axis_limits.items()},
        "limited": r.limited,
        "violations": r.violations,
        "underruns": sum(p.underruns for p in parts),
        "machine_state": r.machine_state,
        "min_buffer_fill": r.min_fill,
        "machine_time": r.machine_time,
        "machine_wall_time": r.clock_wall,
        "io": r.io,
        "illegal_transitions": r.illegal_transitions,
        "contour": r.contour,
        "clock_slips": r.clock_slips,
        "messages": [{"line": e.line, "kind": e.kind, "text": e.message}
                     for e in outcome.events if e.process == "executor"
                     and e.kind not in ("state", "rate")],  # the program's own messages
        "error": r.error,
        "lost": outcome.lost,
    }


def ended(outcome: str, line: int, path_time: float) -> str:
    """How a job that did not complete ended, in the live summary and the report."""
    return f"{outcome} at line {line} after {path_time:.4f} s of its path"


def print_summary(s: dict, out: TextIO = sys.stdout) -> None:
    state = "completed" if s["completed"] else s["outcome"].upper()
    out.write(f"{Path(s['program']).name}: {state}  (profile {s['profile']}, "
              f"speed {s['speed']})\n")
    if s["completed"]:
        out.write(f"  cycle time {s['cycle_time']:.4f} s planned, wall time "
                  f"{s['wall_time']:.3f} s, planning {s['planning_time'] * 1e3:.1f} ms\n")
    else:
        out.write(f"  {ended(s['outcome'], s['line'], s['cycle_time'])}, wall time "
                  f"{s['wall_time']:.3f} s\n")
    out.write(f"  frames sent {s['frames_sent']}, received {s['frames_received']}, "
              f"buffer underruns {s['underruns']}, minimum buffer fill "
              f"{s['min_buffer_fill'] if s['min_buffer_fill'] is not None else '-'}, "
              f"simulator clock slips {s['clock_slips']}\n")
    if s["machine_wall_time"] > 0 and s["speed"] != "max":
        out.write(f"  machine clock: {s['machine_time']:.4f} s of periods in "
                  f"{s['machine_wall_time']:.4f} s of wall time "
                  f"({(s['machine_wall_time'] / s['machine_time'] - 1) * 100:+.2f}%)\n")
    if s["machine_state"] != "ok":
        out.write(f"  machine {s['machine_state'].upper()}\n")
    c = s["contour"]
    if c.get("samples"):
        out.write(f"  contour error RMS {c['contour']['rms'] * 1e3:.2f} µm, max "
                  f"{c['contour']['max'] * 1e3:.2f} µm; tracking error RMS "
                  f"{c['tracking']['rms'] * 1e3:.2f} µm, max {c['tracking']['max'] * 1e3:.2f}"
                  f" µm; corner error area {c['corner_area_mean']:.5f} mm² "
                  f"(mean of {c['corners']}); {s['illegal_transitions']} illegal "
                  "encoder transitions\n")
    elif c.get("error"):
        out.write(f"  contour: {c['error']}\n")
    fp = s["final_position"]
    out.write("  axis    steps      mm (steps)   encoder   mm (encoder)\n")
    for ax in ("x", "y", "z"):
        enc = fp["encoder_counts"].get(ax)
        enc_mm = fp["from_encoders_mm"].get(ax)
        out.write(f"  {ax}   {fp['steps'][ax]:8d}  {fp['from_steps_mm'][ax]:12.4f}   "
                  + (f"{enc:7d}   {enc_mm:12.4f}\n" if enc is not None else "      -\n"))
    out.write("  max |v| |a| |j| |snap| per axis (limit; checked: "
              f"{', '.join(s['limited'])}):\n")
    for ax in ("x", "y", "z"):
        cells = [f"{s['max_abs'][k][ax]:9.3f} ({s['limits'][k][ax]:g})"
                 for k in DERIVATIVES]
        out.write(f"    {ax}  " + "  ".join(cells) + "\n")
    for m in s["messages"]:
        out.write(f"  line {m['line']}: {m['kind']}: {m['text']}\n")
    for m in s["manual_retracts"]:
        out.write(f"  line {m['line']}: G88 stopped job {m['job']} for a manual retract "
                  f"after {m['cycle_time']:.4f} s: the run retracted the tool and went on\n")
    for v in s["violations"]:
        out.write(f"  VIOLATION {v}\n")
    if s["error"]:
        out.write(f"  error: {s['error']}\n")
    for name, why in s.get("lost", {}).items():
        out.write(f"  process {name} {why} (the launcher started it again; its log: "
                  f"snapcnc ctl logs {name})\n")
