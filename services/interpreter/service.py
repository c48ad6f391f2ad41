"""Interpreter adapter: ``cmd/load`` starts a job; blocks stream lazily to the planner.

Blocks go out as the program is interpreted, under the credit window, so the first block
of a long program is out at once.  Programs loaded while one streams wait their turn (up
to eight), so a script may send the next one as soon as a job report arrives.  An error part-way ends the stream with the error (the
blocks before it are valid, as in LinuxCNC); ``validate: true`` interprets the whole program
first and refuses it, with the first error, before anything is sent.

The work offsets, G92 and the G28/G30 positions outlive a program (LinuxCNC's parameter
file: :mod:`services.interpreter.parameters`): every program starts from them, and what a
program or a touch-off (``cmd/touch_off``, G10 L20 from where the machine stands) changes
is written back; ``cmd/offsets`` says them.
"""
from __future__ import annotations

import dataclasses
import queue
import stat
import threading
import traceback
from pathlib import Path
from typing import Callable

from protocol import keys, messages
from protocol.bus import Node, RequestFailed, StreamBroken, StreamSender, no_payload
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import JobStart, LoadProgram, Reply
from motion.travel import move_outside
from services.codec import block_to_message
from gcode import blocks
from gcode.errors import GCodeError
from gcode.codes import P_G92, P_G92_ON, SYSTEM_NAMES, system_name, system_offset
from gcode.interpreter import Interpreter, Options
from gcode.parameters import ParameterFileError, kept
from gcode.partial import from_line, single_blocks
from gcode.summary import PathPreview, TimeBound
from gcode.tools import ToolTableError
from protocol.config import interpreter_files
from services.interpreter.parameters import parameter_store, tool_table_store

WINDOW = 64
QUEUED = 8  # programs accepted while one streams
MAX_PROGRAM_BYTES = 64 * 2**20  # a program read from a path (the corpus's largest: 3.2 MB)
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _options(msg: LoadProgram, parameters: dict[int, float], files: dict | None = None
             ) -> Options:
    """The interpreter's options for ``msg``; ``files``: the tool table and subroutine
    files (``protocol.config.interpreter_files``)."""
    return Options(file=msg.name, origin=tuple(msg.origin), parameters=parameters,
                   warn_without_end=msg.name != messages.MDI_NAME, **(files or {}))


def offsets(values: dict[int, float]) -> dict:
    """The kept offsets as an operator reads them (mm): each work system's, G92's, and
    the program zero a program starts with (the interpreter's own, at a start)."""
    interp = Interpreter("", Options(parameters=values))
    system, zero = interp.work_offset()
    p = interp.params
    return {"systems": {system_name(n): [p[system_offset(n, i)] for i in range(3)]
                        for n in range(1, 10)},
            "g92": [p[P_G92 + i] for i in range(3)], "g92_on": bool(p[P_G92_ON]),
            "system": system, "zero": zero}


def tool_rows(table: dict) -> list[dict]:
    """The tool table as an operator reads it (mm), by tool number."""
    return [{"tool": t.number, "pocket": t.pocket, "offsets": dict(t.offsets),
             "diameter": t.diameter, "comment": t.comment}
            for t in (table[n] for n in sorted(table))]


def touched_off(values: dict[int, float], here: list[float], axis: str, value: float,
                system: str) -> dict[int, float]:
    """The kept parameters after a touch-off: the interpreter's own G10 L20 run where the
    machine stands (G92 and its units as a program's)."""
    line = f"G10 L20 P{SYSTEM_NAMES.index(system) + 1} {axis.upper()}{value:.6f}\n"
    interp = Interpreter(line, Options(file="touch_off", origin=tuple(here),
                                       parameters=values))
    list(interp.blocks())  # (G10 L20 moves nothing: it is run for the parameters it sets)
    return kept(interp.params)


def _machine_now(node: Node) -> dict:
    """The executor's ``position`` reply: where the machine stands (after a jog or the
    last program) and which axes are homed."""
    try:
        return node.request("executor", "position", timeout=2.0).data
    except (RequestFailed, TimeoutError) as exc:
        raise ProtocolError(ErrorCode.REFUSED, "the executor did not say where the machine "
                            f"stands ({exc}): is it running? (snapcnc ctl logs executor)",
                            field="origin") from None


def _where_the_machine_stands(node: Node) -> list[float]:
    """``origin: null``: the executor's position now."""
    return list(_machine_now(node)["here"])


def _from_here(node: Node, msg: LoadProgram) -> LoadProgram:
    """The program's origin on a machine that homes: where it stands, once homed (the
    simulation places nothing there: an origin elsewhere is refused)."""
    now = _machine_now(node)
    why = messages.not_homed(now["homed"])
    if why:
        raise ProtocolError(ErrorCode.REFUSED, f"load: {why}")
    here = list(now["here"])
    if msg.origin is not None and max(abs(a - b) for a, b in zip(msg.origin, here)) > 1e-6:
        raise ProtocolError(ErrorCode.REFUSED, f"load_program.origin {list(msg.origin)}: a "
                            f"machine that homes starts a program where it stands ({here}); "
                            "leave origin null", field="origin")
    return dataclasses.replace(msg, origin=here)


def program_dirs(cfg) -> list[Path]:
    """Where ``load_program.path`` may read: ``machine.program_dirs``, or by default the
    interpreter's working directory and the examples."""
    given = cfg.section("machine")["program_dirs"]
    dirs = [Path(d) for d in given] if given else [Path.cwd(), EXAMPLES]
    return [d.resolve() for d in dirs]


def _with_text(msg: LoadProgram, dirs: list[Path]) -> LoadProgram:
    """The program's text: given, or read from ``path`` on this host — a regular file of
    at most ``MAX_PROGRAM_BYTES`` in one of ``dirs`` (the bus must not read the host's
    other files, nor block on a FIFO)."""
    if msg.path is None:
        return msg
    if msg.text:
        raise ProtocolError(ErrorCode.INVALID_FIELD, "load_program: give text or path, not both",
                            field="path")
    where = Path(msg.path).resolve()
    if not any(where.is_relative_to(d) for d in dirs):
        raise ProtocolError(ErrorCode.REFUSED, f"load_program.path: {msg.path} is outside the "
                            "program folders (machine.program_dirs: "
                            f"{', '.join(map(str, dirs))})", field="path")
    try:
        st = where.stat()
    except OSError as exc:
        raise ProtocolError(ErrorCode.INVALID_FIELD, f"load_program.path: cannot read "
                            f"{msg.path}: {exc}", field="path") from None
    if not stat.S_ISREG(st.st_mode):
        raise ProtocolError(ErrorCode.REFUSED, f"load_program.path: {msg.path} is not a regular "
                            "file", field="path")
    if st.st_size > MAX_PROGRAM_BYTES:
        raise ProtocolError(ErrorCode.REFUSED, f"load_program.path: {msg.path} has {st.st_size} "
                            f"bytes (at most {MAX_PROGRAM_BYTES})", field="path")
    try:
        text = where.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(ErrorCode.INVALID_FIELD, f"load_program.path: cannot read "
                            f"{msg.path}: {exc}", field="path") from None
    return dataclasses.replace(msg, text=text, name=msg.name or Path(msg.path).name)


def as_asked(msg: LoadProgram, blocks):
    """The program's blocks as the load asks: from a line, one line at a time."""
    if msg.from_line is not None:
        blocks = from_line(blocks, msg.from_line, tuple(msg.origin))
    return single_blocks(blocks) if msg.single_block else blocks


def validate(msg: LoadProgram, travel: list[tuple[float, float]] | None,
             bound: TimeBound, preview: PathPreview | None = None,
             parameters: dict[int, float] | None = None, library: dict | None = None) -> None:
    """Interpret the whole program; raise the first error as a refusal — a G-code error,
    or a move that would leave the machine's travel (refused before anything moves).
    ``bound`` adds up the lower bound of its cycle time as it goes (what a UI says of the
    time left until the whole program is planned), ``preview`` its path."""
    interp = Interpreter(msg.text, _options(msg, parameters or {}, library))
    try:
        for block in as_asked(msg, interp.check()):
            bound.add(block)
            if preview is not None:
                preview.add(block)
            problem = leaves_travel(block, travel) if travel else None
            if problem and not interp.errors:
                raise ProtocolError(ErrorCode.BAD_PROGRAM, f"{block.src.file}:"
                                    f"{block.src.line}: the move leaves the travel: {problem}",
                                    line=block.src.line)
    except GCodeError as exc:  # (run from a line past the program's end)
        raise ProtocolError(ErrorCode.BAD_PROGRAM, str(exc), line=exc.line) from None
    if interp.errors:
        e = interp.errors[0]
        more = f" (and {len(interp.errors) - 1} more)" if len(interp.errors) > 1 else ""
        raise ProtocolError(ErrorCode.BAD_PROGRAM, f"{e}{more}", line=e.line, column=e.column)


def leaves_travel(block, travel: list[tuple[float, float]]) -> str | None:
    """Why a motion block would leave the travel (None: inside, or not a move)."""
    if isinstance(block, blocks.Arc):
        return move_outside(block.start, block.end, {"center": block.center, "normal":
                                                     block.normal, "sweep": block.sweep},
                            travel)
    if isinstance(block, blocks.Line):
        return move_outside(block.start, block.end, None, travel)
    return None


def _point(p) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"


def say_work_offset(node: Node, interp: Interpreter, job: int, line: int, said):
    """A ``work_offset`` event where the program's zero changes (and at its first block):
    the work frame of the Foxglove view and the UI's work coordinates."""
    now = interp.work_offset()
    if now != said:
        system, offset = now
        node.emit("work_offset", f"{system} zero at machine {offset}", job=job,
                  line=line, data={"system": system, "offset": offset})
    return now


def add_arguments(parser) -> None:
    parser.add_argument("--parameters", metavar="FILE",
                        help="the parameter file (LinuxCNC's .var format) the work offsets "
                        "are kept in; without it they last as long as the process")
    parser.add_argument("--subroutine-dir", metavar="DIR", action="append", default=[],
                        help="a folder searched for o<name> call's name.ngc before "
                        "machine.subroutine_path (the folder of the program snapcnc run or "
                        "tui was given)")
    parser.add_argument("--tool-table", metavar="FILE",
                        help="where the tool table (LinuxCNC's .tbl format) is kept when the "
                        "machine names none (machine.tool_table); without either it lasts "
                        "as long as the process")


def start(node: Node) -> Callable[[], None]:
    try:
        store = parameter_store(getattr(node.options, "parameters", None))
    except (OSError, ParameterFileError) as exc:
        raise SystemExit(f"snapcnc interpreter: {exc} (fix or remove it: the work offsets "
                         "are not reset silently)") from None
    listed_only = node.cfg.tool_table is not None  # (a machine with a tool table: only
    # its tools exist, as in LinuxCNC; without one every tool exists, offsets 0 until set)
    table_path = node.cfg.tool_table or getattr(node.options, "tool_table", None)
    if listed_only and not node.cfg.tool_table.is_file():
        raise SystemExit(f"snapcnc interpreter: machine.tool_table {node.cfg.tool_table} does "
                         "not exist")
    try:
        tools = tool_table_store(table_path)
    except (OSError, ToolTableError) as exc:
        raise SystemExit(f"snapcnc interpreter: {exc} (fix or remove it: the tool offsets "
                         "are not reset silently)") from None

    extra_dirs = [Path(d) for d in getattr(node.options, "subroutine_dir", [])]

    def library(msg: LoadProgram) -> dict:
        """The program's folder (a load by path), ``--subroutine-dir``, then the machine's
        subroutine path; the tool table as it is now."""
        return interpreter_files(node.cfg, msg.path, tools.snapshot(), extra_dirs)

    sender = StreamSender(node, "blocks", WINDOW)
    jobs: queue.Queue = queue.Queue(maxsize=QUEUED)
    dirs = program_dirs(node.cfg)
    used: set[int] = set()  # job ids accepted: a stream is known by its id downstream, so
    # one used again would be taken there for the old job's repeats and dropped

    def check_new_job(job: int, what: str) -> None:
        if not 0 <= job < messages.JOG_JOBS:
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"{what}.job must be in [0, 2^31) "
                                "(from 2^31 on: the executor's jogs)", field="job")
        if job in used:
            raise ProtocolError(ErrorCode.REFUSED,
                                f"{what}.job {job} was used already on "
                                "this machine: every program needs a new job id (for "
                                "example the time in milliseconds)", field="job")

    def load(payload: bytes) -> Reply:
        msg = messages.decode(payload, LoadProgram)
        check_new_job(msg.job, "load_program")
        if msg.tolerance is not None and msg.tolerance < 0:
            raise ProtocolError(ErrorCode.INVALID_FIELD, "load_program.tolerance must be >= 0 (mm)",
                                field="tolerance")
        if msg.speed < 0:
            raise ProtocolError(ErrorCode.INVALID_FIELD, "load_program.speed must be >= 0 "
                                "(0 = as fast as possible)", field="speed")
        msg = _with_text(msg, dirs)
        lines = msg.text.count("\n") + 1
        if msg.from_line is not None and not 1 <= msg.from_line <= lines:
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"load_program.from_line must be a "
                                f"line of the program (1 … {lines}), got {msg.from_line!r}",
                                field="from_line")
        if node.cfg.homing_required:
            msg = _from_here(node, msg)
        elif msg.origin is None:
            msg = dataclasses.replace(msg, origin=_where_the_machine_stands(node))
        bound = TimeBound.of(node.cfg) if msg.validate else None
        if bound is not None:
            validate(msg, node.cfg.soft_travel(), bound, parameters=store.snapshot(),
                     library=library(msg))
        try:  # one program streams at a time; the next ones wait their turn
            jobs.put_nowait(msg)
        except queue.Full:
            raise ProtocolError(ErrorCode.REFUSED,
                                f"{QUEUED} programs are already waiting") from None
        used.add(msg.job)
        with stop_lock:
            if stopped:
                give_up(f"job {msg.job} was loaded")
        node.stats["programs"] = node.stats.get("programs", 0) + 1
        node.emit("program", f"{msg.name} accepted as job {msg.job}", job=msg.job,
                  data={"name": msg.name, "text": msg.text, "profile": msg.profile,
                        "speed": msg.speed, "start": msg.start})  # what a recording keeps of the program
        return Reply(True, {"job": msg.job, "lines": msg.text.count("\n") + 1,
                            # validated: at least this long (s; every move at its top speed)
                            "time_bound": None if bound is None else bound.seconds})

    node.on_command("load", load)

    def check(payload: bytes) -> Reply:
        """A program checked as ``load`` with ``validate`` would, and not loaded: a UI
        shows its error, with the line, as it opens it (before anyone starts it); the
        travel is checked from where the machine stands now."""
        msg = _with_text(messages.decode(payload, LoadProgram), dirs)
        travel = node.cfg.soft_travel()
        if msg.origin is None:
            now = _machine_now(node)
            msg = dataclasses.replace(msg, origin=list(now["here"]))
            if not all(now["homed"]):
                travel = None  # (its coordinates mean nothing yet: checked once homed)
        bound, preview = TimeBound.of(node.cfg), PathPreview()
        validate(msg, travel, bound, preview, store.snapshot(), library(msg))
        return Reply(True, {"lines": msg.text.count("\n") + 1, "time_bound": bound.seconds,
                            "path": preview.polylines(), "path_truncated": preview.truncated,
                            "travel_checked": travel is not None})

    node.on_command("check", check)

    stopped: dict = {}  # the program stopped for a manual retract (G88): its load, its
    # interpreter and blocks where they stopped, the stop block, whether its job has ended
    # there; until continued, given up for another program, or its job ends otherwise
    stop_lock = threading.Lock()

    def give_up(why: str) -> None:
        """The stopped program dropped (stop_lock held)."""
        node.emit("manual_retract", f"the program stopped at line {stopped['stop'].src.line}"
                  f" for a manual retract is given up: {why}", job=stopped["msg"].job,
                  data={"given_up": True})
        stopped.clear()

    def on_report(sample) -> None:
        """The stopped job's report: ended at the stop (continue may run the rest), or
        before it (stopped, faulted: the rest is given up)."""
        msg = messages.decode(sample.payload.to_bytes(), (messages.JobReport, messages.Event))
        if not isinstance(msg, messages.JobReport):
            return
        with stop_lock:
            if stopped and msg.job == stopped["msg"].job:
                if msg.completed:
                    stopped["ended"] = True
                else:
                    give_up(f"its job ended {msg.outcome or 'failed'} before the stop")

    node.subscribe(keys.events(node.machine, "executor"), on_report)

    def stream(msg: LoadProgram, part: tuple | None = None) -> None:
        """Stream ``msg``'s program as its job — or ``part``, the (interpreter, blocks) of
        one stopped for a manual retract, from there on; such a stop ends the stream."""
        m = node.cfg.section("machine")
        sender.begin(JobStart(msg.job, 0, msg.name, msg.profile or m["profile"], msg.speed,
                              msg.origin, msg.text.count("\n") + 1,
                              m["tolerance"] if msg.tolerance is None else msg.tolerance,
                              msg.blend or m["blend"],
                              m["rapid_profile"] if msg.rapid_profile is None
                              else msg.rapid_profile, msg.start))
        error = None
        busy.set()
        stop = None
        try:
            if part is None:
                interp = Interpreter(msg.text, _options(msg, store.snapshot(), library(msg)))
                part = interp, as_asked(msg, interp.blocks())
            interp, program = part
            said = None
            for block in program:
                sender.send_message(block_to_message(block, msg.job))
                said = say_work_offset(node, interp, msg.job, block.src.line, said)
                if interp.kept_changed:  # (G10, G92, G28.1 …: written as they change)
                    interp.kept_changed = False
                    save(interp)
                if interp.tools_changed:  # (G10 L1/L10/L11)
                    interp.tools_changed = False
                    save_tools(interp)
                if isinstance(block, blocks.Pause) and block.retract is not None:
                    stop = block  # (the job ends at the bottom of the hole)
                    with stop_lock:
                        stopped.update(msg=msg, part=part, stop=block, ended=False)
                    break
        except GCodeError as exc:
            error = str(exc)
            node.report(error, job=msg.job, line=exc.line,
                        data={"file": exc.file, "column": exc.column, "code": exc.code})
        finally:
            busy.clear()
        if stop is not None:  # (said before the end: its acknowledgement may come once
            # the job has ended)
            r = stop.retract
            node.emit("manual_retract", f"{stop.src.file}:{stop.src.line}: G88 stops the "
                      f"program at the bottom of the hole for a manual retract: jog the tool "
                      f"out (to {_point(r.top)} or past it), then continue", job=msg.job,
                      line=stop.src.line, data={"top": list(r.top), "clear": list(r.clear),
                                                "out": list(r.out), "file": stop.src.file})
        sender.finish(error)

    busy = threading.Event()  # a program is being interpreted (its offsets are its own)

    def save(interp: Interpreter) -> None:
        try:
            if store.save(kept(interp.params)):
                node.emit("offsets", "the kept offsets changed", data=offsets(store.snapshot()))
        except OSError as exc:
            node.report(f"the parameter file could not be written: {exc}")

    def save_tools(interp: Interpreter) -> None:
        try:
            if tools.save(interp.tools):
                node.emit("tools", "the tool table changed", data=tool_rows(interp.tools))
        except OSError as exc:
            node.report(f"the tool table could not be written: {exc}")

    def touch_off(payload: bytes) -> Reply:
        """G10 L20 from where the machine stands: ``axis`` reads ``value`` in ``system``."""
        msg = messages.decode(payload, messages.TouchOff)
        name = (msg.system or "G54").upper()
        if name not in SYSTEM_NAMES:
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"touch_off.system must be one of "
                                f"{', '.join(SYSTEM_NAMES)}, got {msg.system!r}",
                                field="system")
        if not isinstance(msg.value, (int, float)) or msg.value != msg.value \
                or abs(msg.value) > 1e6:
            raise ProtocolError(ErrorCode.INVALID_FIELD, "touch_off.value must be a number of "
                                f"mm, got {msg.value!r}", field="value")
        try:
            now = node.request("executor", "motion", timeout=2.0).data
        except (RequestFailed, TimeoutError) as exc:
            raise ProtocolError(ErrorCode.REFUSED, f"touch_off: the executor does not say where "
                                f"the machine stands ({exc})") from None
        if stopped:  # (read without the lock: a refusal either way is right)
            raise ProtocolError(ErrorCode.REFUSED, "touch_off is refused while the program "
                                f"stopped at line {stopped['stop'].src.line} for a manual "
                                "retract waits (continue it, or load another program)")
        if now["state"] != "idle" or busy.is_set() or not jobs.empty():
            raise ProtocolError(ErrorCode.REFUSED, "touch_off is refused while a program or a "
                                f"jog runs (state {now['state'].upper()}): in IDLE only",
                                state=now["state"])
        i = "xyz".index(msg.axis)
        if not now["homed"][i]:
            raise ProtocolError(ErrorCode.REFUSED, f"touch_off: {msg.axis} is not homed (its "
                                "coordinates mean nothing yet): home it first")
        values = touched_off(store.snapshot(), now["here"], msg.axis, msg.value, name)
        try:
            store.save(values)
        except OSError as exc:
            raise ProtocolError(ErrorCode.REFUSED, f"touch_off: the parameter file could not "
                                f"be written: {exc}") from None
        out = offsets(store.snapshot())
        node.emit("offsets", f"touch-off: {msg.axis.upper()} = {msg.value:g} in {name} at "
                  f"machine {now['here'][i]:.4f}", data=out)
        zero = out["zero"]
        node.emit("work_offset", f"G54 zero at machine {zero}",
                  data={"system": "G54", "offset": zero})
        return Reply(True, out)

    node.on_command("touch_off", touch_off)

    def go_on(payload: bytes) -> Reply:
        """``continue``: the program stopped for a manual retract goes on from where the
        machine stands (the operator's jogs re-plan its next move from there)."""
        msg = messages.decode(payload, messages.ContinueProgram)
        check_new_job(msg.job, "continue_program")
        try:
            now = node.request("executor", "motion", timeout=2.0).data
        except (RequestFailed, TimeoutError) as exc:
            raise ProtocolError(ErrorCode.REFUSED, "continue: the executor does not say where "
                                f"the machine stands ({exc})") from None
        with stop_lock:
            return continued(msg, now)

    def continued(msg: messages.ContinueProgram, now: dict) -> Reply:
        """``continue``'s checks and the rest queued (stop_lock held)."""
        if not stopped:
            raise ProtocolError(ErrorCode.REFUSED, "continue: no program is stopped for a "
                                "manual retract (G88)")
        stop = stopped["stop"]
        if not stopped["ended"]:
            raise ProtocolError(ErrorCode.REFUSED, f"continue: job {stopped['msg'].job} has "
                                f"not reached its stop at line {stop.src.line} yet",
                                state=now["state"])
        if now["state"] != "idle" or busy.is_set() or not jobs.empty():
            raise ProtocolError(ErrorCode.REFUSED, f"continue is refused in state "
                                f"{now['state'].upper()}: the job stopped at line "
                                f"{stop.src.line} must have ended and no jog run (IDLE)",
                                state=now["state"])
        short = stop.retract.short_of_top(now["here"])
        if short is not None:
            raise ProtocolError(ErrorCode.REFUSED, f"continue: the tool is still in the hole "
                                f"of line {stop.src.line}, {short:.3f} mm short of the R plane "
                                f"({_point(stop.retract.top)}): jog it out first",
                                line=stop.src.line)
        given = stopped["msg"]
        cont = dataclasses.replace(given, job=msg.job, origin=list(now["here"]),
                                   start=msg.start, validate=False)
        jobs.put_nowait((cont, stopped["part"]))
        stopped.clear()
        used.add(msg.job)
        node.emit("program", f"{cont.name} goes on from line {stop.src.line} as job "
                  f"{msg.job}", job=msg.job,
                  data={"name": cont.name, "text": cont.text, "profile": cont.profile,
                        "speed": cont.speed, "start": cont.start, "continues": given.job})
        return Reply(True, {"job": msg.job, "line": stop.src.line,
                            "lines": cont.text.count("\n") + 1})

    node.on_command("continue", go_on)
    node.on_command("offsets", lambda p: no_payload("offsets", p) or Reply(
        True, {**offsets(store.snapshot()),
               "file": None if store.path is None else str(store.path)}))

    node.on_command("tools", lambda p: no_payload("tools", p) or Reply(
        True, {"tools": tool_rows(tools.snapshot()), "only_listed": listed_only,
               "file": None if tools.path is None else str(tools.path)}))

    def loop() -> None:
        while not node.stopping.is_set():
            try:
                msg = jobs.get(timeout=0.1)
            except queue.Empty:
                continue
            msg, part = msg if isinstance(msg, tuple) else (msg, None)
            try:
                stream(msg, part)
            except StreamBroken as exc:
                node.report(f"job {msg.job}: {exc}", job=msg.job)
            except Exception as exc:  # a bug fails the job, never the process
                node.report(f"job {msg.job}: internal error: {exc!r}\n"
                            f"{traceback.format_exc()}", job=msg.job)
                try:  # end the stream, so that nothing downstream waits for it
                    sender.finish(f"interpreter: internal error: {exc!r}")
                except Exception as again:
                    node.report(f"job {msg.job}: could not end the stream: {again!r}",
                                job=msg.job)


    return loop
