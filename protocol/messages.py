"""Message types of protocol v1: JSON objects that name their ``type`` and version ``v``.

Each type is a frozen dataclass; :func:`decode` validates a payload field by field and
raises :class:`ProtocolError` naming the field, :func:`encode` writes compact JSON (Python
floats round-trip exactly through JSON), :func:`json_schema` exports the JSON Schema
published with recordings.  Unknown fields are rejected: a misspelt field is an error, not
a silently ignored option.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Annotated, Any, Callable, Literal, Optional, Union

from protocol import VERSION
from protocol.config import PROFILE_RE, profile_error
from protocol.errors import ErrorCode, ProtocolError
from protocol.frames import ORIENT_MODES

MAX_JSON_BYTES = 64 * 1024 * 1024  # a 3 MB CAM program fits with room to spare
Vec3 = Annotated[list[float], "vec3"]  # exactly three numbers: x, y, z (mm or mm/s)
ProfileName = Annotated[str, "profile"]  # protocol.config.PROFILE_RE
REGISTRY: dict[str, type] = {}


def message(name: str):
    """Register a dataclass as message type ``name``."""
    def wrap(cls):
        cls = dataclass(frozen=True)(cls)
        cls.TYPE = name
        REGISTRY[name] = cls
        return cls
    return wrap


# ---- program and stream items -------------------------------------------------------

DERIVATIVES = ("v", "a", "j", "d")  # the limited derivatives in reports (d: snap), as
# motion.profiles names them
JOG_JOBS = 2**31  # job ids from here on are the executor's own jogs; programs use those below


def new_job_id(now_s: float) -> int:
    """A program's job id from the wall clock (ms), below ``JOG_JOBS``."""
    return int(now_s * 1000) % JOG_JOBS


MDI_NAME = "MDI"  # load_program.name of a line typed in (MDI): no warning that it has no M2
VALIDATED_LOAD_TIMEOUT_S = 300.0  # how long a `load` with ``validate`` may take to answer:
# the interpreter checks the whole program first (2,000,001 lines: 38 s on the reference
# machine; a runaway loop is stopped by the program's pass limit within about 90 s)


@message("load_program")
class LoadProgram:
    """Command payload: interpret ``text`` — or the file at ``path`` on the interpreter's
    host — and stream its blocks as job ``job``."""
    job: int
    name: str
    text: str = ""
    profile: Optional[ProfileName] = None  # None: machine default
    speed: float = 1.0  # machine clock: 1 = real time, 0 = as fast as possible
    # machine position the program starts from; None: where the machine stands (after a
    # jog or the last program); the default, machine zero, places the simulated carriage
    # there first (as homing would)
    origin: Optional[Vec3] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    validate: bool = False  # interpret the whole program before streaming anything
    tolerance: Optional[float] = None  # mm; None: the machine's
    blend: Optional[Literal["lookahead", "superposition", "polynomial", "none"]] = None  # None: the machine's
    rapid_profile: Optional[ProfileName] = None  # None: the machine's ("" there: = profile)
    start: bool = True  # False: the machine waits for the executor's ``start`` command
    path: Optional[str] = None  # a G-code file to read instead of ``text``
    from_line: Optional[int] = None  # run from this line (gcode.partial: the program read
    # from its start, nothing before it moving, then a safe approach)
    single_block: bool = False  # a pause after every line that moves (resume: the next)


@message("job_start")
class JobStart:
    """First item of every motion stream of a job: the job's options, forwarded downstream."""
    job: int
    seq: int
    name: str
    profile: ProfileName
    speed: float
    origin: Vec3
    lines: int = 0
    tolerance: float = 0.1  # mm, the path tolerance until the program sets one (G64 P)
    blend: str = "lookahead"
    rapid_profile: str = ""  # G0's profile; "" = the same as ``profile``
    autostart: bool = True  # False: the executor waits for ``start`` before any motion


BLOCK_KINDS = Literal["rapid", "feed", "arc", "dwell", "spindle", "orient", "coolant",
                      "tool_change",
                      "pause", "message", "path_control", "overrides", "profile", "end"]


@message("block")
class Block:
    """A canonical block in machine coordinates (mm, mm/s, s, radians), with its source.

    Fields by kind: rapid/feed: start, end, feed (None for rapids); arc: start, end,
    center (in the plane through the start), normal (unit, motion counter-clockwise
    about it), sweep (> 0, full turns included), turns, feed; dwell: seconds; spindle:
    on, ccw, rpm; orient: angle (degrees, 0-360), mode (cw, ccw, shortest: the spindle
    stopped and held there, M19); coolant: flood, mist; tool_change: tool; pause: optional (M1),
    mode (single_block; manual_retract: G88's stop for the operator to take the tool out
    of the hole — top, the R plane's point over it; normal, the way out; end, where the
    program goes on from);
    message: text, mode (msg, debug, print, warning); path_control: mode (exact_path, exact_stop,
    blend), tolerance (mm, None = machine default), merge (G64 Q, mm: the naive-CAM
    merge of nearly collinear feeds; None = a twentieth of the tolerance in effect);
    overrides: enabled; profile: mode (trapezoid, jerk, snap: the program's choice from
    here on); end.
    """
    job: int
    seq: int
    kind: BLOCK_KINDS
    line: int
    end: Optional[Vec3] = None
    feed: Optional[float] = None
    start: Optional[Vec3] = None
    file: str = ""
    source: str = ""
    center: Optional[Vec3] = None
    normal: Optional[Vec3] = None
    sweep: Optional[float] = None
    turns: Optional[int] = None
    seconds: Optional[float] = None
    on: Optional[bool] = None
    ccw: Optional[bool] = None
    rpm: Optional[float] = None
    flood: Optional[bool] = None
    mist: Optional[bool] = None
    tool: Optional[int] = None
    optional: Optional[bool] = None
    text: Optional[str] = None
    mode: Optional[str] = None
    tolerance: Optional[float] = None
    merge: Optional[float] = None
    enabled: Optional[bool] = None
    angle: Optional[float] = None
    top: Optional[Vec3] = None

    REQUIRED = {"rapid": ("start", "end"), "feed": ("start", "end", "feed"),
                "profile": ("mode",),
                "arc": ("start", "end", "center", "normal", "sweep", "turns", "feed"),
                "dwell": ("seconds",), "spindle": ("on", "ccw", "rpm"),
                "orient": ("angle", "mode"),
                "coolant": ("flood", "mist"), "tool_change": ("tool",),
                "pause": ("optional",), "message": ("text",), "path_control": ("mode",),
                "overrides": ("enabled",), "end": ()}

    def check(self) -> None:
        for name in self.REQUIRED[self.kind]:
            if getattr(self, name) is None:
                raise ProtocolError(ErrorCode.INVALID_FIELD, f"block.{name} is required for a "
                                    f"{self.kind} block", field=name)
        if self.kind in ("feed", "arc") and self.feed <= 0:
            raise ProtocolError(ErrorCode.INVALID_FIELD, "block.feed must be > 0", field="feed")
        if self.kind == "orient" and not (self.mode in ORIENT_MODES and 0 <= self.angle <= 360):
            raise ProtocolError(ErrorCode.INVALID_FIELD, "an orient block needs mode cw, ccw "
                                "or shortest and an angle of 0-360 degrees", field="angle")


@message("move")
class PlannedMove:
    """One planned motion: the exact piecewise polynomial of its path length.

    Arcs also carry their centre, normal and sweep; the executor rebuilds the helix from
    them with the planner's own code.  A polynomial corner blend (kind ``blend``, made by
    the blender) carries its polynomial instead: ``durations`` [T], ``coeffs`` one row of
    coefficients per axis (lowest power first, of the displacement from ``start`` in
    σ = t/T), ``center`` the corner it rounds, ``periods`` its degree and deviation.
    A look-ahead part (kind ``filtered``, made by the blender: motion.fir) carries its
    pulse train: ``durations`` the pulses' (s), ``coeffs`` their velocity vectors (mm/s),
    ``periods`` the kernel's boxes T1, T2, T3 (s) and the deviation it was checked to,
    ``lines`` each pulse's program line.  A move the planner leaves to the look-ahead has
    no pieces (``durations`` []): its geometry, and ``limits[0]`` its speed cap."""
    job: int
    seq: int
    line: int
    kind: Literal["rapid", "feed", "arc", "blend", "filtered"]
    start: Vec3
    end: Vec3
    length: float
    duration: float  # s: the end of the last piece, as the evaluator computes it
    order: int
    durations: list[float]
    coeffs: list[list[float]]  # per piece: s, v, a, j, snap at its start
    periods: dict[str, float]
    bound: str
    limits: list[float]  # v, a, j, d of the 1-D profile (lines: eq. 4.1 and the feed)
    center: Optional[Vec3] = None
    normal: Optional[Vec3] = None
    sweep: Optional[float] = None
    cruise_cap: Optional[float] = None  # arcs: the speed the centripetal rules allow
    law: str = ""  # "" : pieces as above; a point-to-point law (poly5|7|9: coeffs [[Δs]];
    # hermite3:K: one row per piece, t0 t1 s0 s1 dt0 dt1 ds0 ds1): never blended
    lines: Optional[list[int]] = None  # kind filtered: the program line of each pulse


@message("piece")
class TrajectoryPiece:
    """A planned move placed on the machine clock at ``t0`` (s).

    ``committed`` is the time up to which the trajectory is final: no later piece changes
    the motion before it (exact stop: the end of this piece).
    """
    job: int
    seq: int
    t0: float
    committed: float
    move: PlannedMove
    rapid_lines: list[int] = field(default_factory=list)  # its lines whose moves are all
    # rapids (G0): where the rapid override applies


@message("action")
class Action:
    """A non-motion block placed on the machine clock at ``t`` (s)."""
    job: int
    seq: int
    t: float
    block: Block


@message("end")
class StreamEnd:
    """The end of a job's stream: ``count`` items were sent before it (seq = count).

    ``error`` says why the job ended early (e.g. a G-code error at a line): the items
    before it are valid, nothing after it was sent."""
    job: int
    seq: int
    count: int
    error: Optional[str] = None


@message("credit")
class Credit:
    """From a stream's consumer: items through ``consumed`` are processed; ``end`` acks the end."""
    job: int
    consumed: int
    end: bool = False
    summary: dict[str, Any] = field(default_factory=dict)


# ---- status, events, replies --------------------------------------------------------

@message("status")
class Status:
    """Executor telemetry at 50 Hz (may drop; latest wins): the machine state, and the
    motion the machine runs now (not what is being computed ahead of it): path time
    ``t``, position and its derivatives per axis, the operator's feed override and the
    path clock's rate, step frames in flight, and which processes are alive.  ``job`` is
    None until the executor has run one (the machine at rest where it stands)."""
    machine: str
    job: Optional[int]
    state: str  # idle | auto | hold | manual | estop | fault
    line: int
    t: float
    duration: float
    position: Vec3
    velocity: Vec3
    frames_sent: int
    acceleration: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    jerk: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    snap: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    feed: float = 1.0
    rate: float = 1.0
    frames_in_flight: int = 0
    health: dict[str, bool] = field(default_factory=dict)
    machine_time: float = 0.0  # s of machine clock the machine has run
    duration_final: bool = False  # the whole program is known: ``duration`` is its end
    optional_stop: bool = True  # the M1 switch (on: M1 pauses the program as M0 does)
    homed: list[bool] = field(default_factory=lambda: [True, True, True])  # x, y, z
    spindle_override: float = 1.0
    rapid_override: float = 1.0


def not_homed(homed: list[bool]) -> str | None:
    """Why nothing may run on a machine that must home with these axes (``Status.homed``)
    homed; None when all are."""
    if all(homed):
        return None
    names = ", ".join(a for a, h in zip("xyz", homed) if not h)
    return (f"the machine is not homed ({names} not homed): home it first (snapcnc ctl "
            "home; H in the UI)")


@message("cut")
class Cut:
    """Command payload of the machine's ``cut``: keep the ``keep`` oldest entries the
    machine holds for the job (the ring's, then the link FIFO's), drop the rest and every
    frame up to ``through_seq`` still on its way (the executor replaces them all: a hold
    reaches the machine within ``keep`` entries)."""
    job: int
    through_seq: int
    keep: int = 1 << 30  # entries to keep, ring first (the rest is dropped)


@message("home")
class Home:
    """Command payload of the executor's ``home``: home ``axes`` (None: every axis, in
    the machine's ``homing.<axis>.sequence``), each as its homing keys say."""
    axes: Optional[list[Literal["x", "y", "z"]]] = None


@message("continue_program")
class ContinueProgram:
    """Command payload of the interpreter's ``continue``: the program stopped for a manual
    retract (G88) goes on, as job ``job`` (a new id), from where the machine stands —
    refused unless the machine is IDLE with the tool out of the hole (at or past the R
    plane).  ``start`` False: the machine then waits for the executor's ``start``."""
    job: int
    start: bool = True


@message("touch_off")
class TouchOff:
    """Command payload of the interpreter's ``touch_off`` (G10 L20 semantics): the work
    coordinate ``axis`` has where the machine stands now is ``value`` (program units of
    the machine: mm), in ``system`` (None: the one in effect; "G54" … "G59.3")."""
    axis: Literal["x", "y", "z"]
    value: float
    system: Optional[str] = None


@message("optional_stop")
class OptionalStop:
    """Command payload of the executor's ``optional_stop``: the switch M1 obeys (on: a
    program's M1 pauses it as M0 does; off: M1 is passed)."""
    on: bool


@message("feed_override")
class FeedOverride:
    """Command payload of the executor's ``feed``: 0 … 2 (1 = the programmed feed)."""
    override: float


@message("rapid_override")
class RapidOverride:
    """Command payload of the executor's ``rapid_override``: 0 … 1 of the rapids' speed
    (LinuxCNC's, which goes to 100 %)."""
    override: float


@message("spindle_override")
class SpindleOverride:
    """Command payload of the executor's ``spindle_override``: 0 … 2 times the programmed
    spindle speed (1 = as programmed)."""
    override: float


@message("jog")
class Jog:
    """Command payload of the executor's ``jog`` (machine coordinates, mm, mm/s).

    ``continuous``: ``axis`` moves in ``direction`` (+1, −1) until the travel's end, 0
    brings it to rest (the thesis's flag 0→1 and 1→0; several axes: along their sum);
    ``increment``: ``axis`` by ``distance`` from where the jog under way goes (clipped to
    the travel when soft limits are on); ``to``: to ``target`` (refused outside the
    travel).  ``speed`` None: ``machine.jog_velocity``.  A jog during a jog continues
    into the new motion without stopping (``motion.jog``)."""
    mode: Literal["continuous", "increment", "to"]
    axis: Optional[Literal["x", "y", "z"]] = None
    direction: int = 0
    distance: float = 0.0
    target: Optional[Vec3] = None
    speed: Optional[float] = None


@message("configure")
class Configure:
    """Command payload of the launcher's ``configure`` (the thesis's "send a
    configuration"): a machine file's TOML to run with from now on.  Validated first;
    then, in IDLE only, every process restarts with it (``machine.name`` and ``[bus]``
    stay: they are how the clients reach the machine)."""
    toml: str


@message("logs_request")
class LogsRequest:
    """Command payload of the launcher's ``logs``: the last ``lines`` lines of a process's
    log (``logs/<machine>/<process>.log`` under ``snapcnc up``, ``run`` and ``tui``)."""
    process: str
    lines: int = 50


@message("job_report")
class JobReport:
    """The executor's account of a finished (or failed) job.

    ``outcome``: ``completed`` (every move ran, no limit exceeded), ``stopped`` (by the
    operator), ``faulted`` (the machine stopped in ESTOP or FAULT, or a process on the
    motion path was lost), ``failed`` (a G-code error, a limit exceeded, …: ``error``).
    ``cycle_time`` is the path time of the program (a completed job's cycle); of a job
    that ended early, the path time it got to (``path_time``)."""
    job: int
    completed: bool
    name: str
    profile: str
    cycle_time: float
    frames_sent: int
    frames_received: int
    final_steps: list[int]
    final_position: Vec3
    encoder_counts: dict[str, int]
    encoder_position: dict[str, float]
    max_abs: dict[str, list[float]]  # v, a, j, d -> per axis
    axis_limits: dict[str, list[float]]  # v, a, j, d -> per axis
    violations: list[str]
    underruns: int = 0  # 1 when the ring ran dry mid-program (the machine then FAULTs)
    clock_slips: int = 0  # times the simulator itself fell behind its real-time clock
    limited: list[str] = field(default_factory=lambda: list(DERIVATIVES))  # checked
    machine_state: str = "ok"  # the machine after the job: ok, estop or fault
    min_fill: Optional[int] = None  # fewest ring entries ready while the program ran
    min_margin: Optional[int] = None  # fewest entries in the ring and the link FIFO together
    clock_wall: float = 0.0  # s of wall time from the machine's first period to its last
    machine_time: float = 0.0  # s of machine time (periods × T_s) up to the last entry
    io: list[dict[str, Any]] = field(default_factory=list)  # relay switches, with periods
    illegal_transitions: int = 0  # quadrature transitions the decoders could not count
    contour: dict[str, Any] = field(default_factory=dict)  # motion.contour summary (mm)
    error: Optional[str] = None
    path_time: Optional[float] = None  # s of the trajectory run
    outcome: Literal["completed", "stopped", "faulted", "failed", ""] = ""  # see below
    line: int = 0  # the program line the machine was on at the end (where it stopped)


@message("event")
class Event:
    """Something a process says: an error it caught, a job it finished, a state change."""
    process: str
    kind: str
    message: str
    job: Optional[int] = None
    line: Optional[int] = None
    data: dict[str, Any] = field(default_factory=dict)


@message("reply")
class Reply:
    """A successful command reply."""
    ok: bool
    data: dict[str, Any] = field(default_factory=dict)


@message("error")
class ErrorReply:
    """A refused or failed command: code and message, and where when known."""
    code: str
    message: str
    process: Optional[str] = None
    field: Optional[str] = None
    line: Optional[int] = None
    column: Optional[int] = None
    state: Optional[str] = None  # refused in this machine state (executor commands)


@message("info")
class Info:
    """Answer to ``cmd/info``: who a process is and what it has done."""
    process: str
    version: str
    pid: int
    stats: dict[str, Any] = field(default_factory=dict)


# ---- encode / decode / validate -----------------------------------------------------

def to_obj(msg: Any) -> dict:
    """The message as a JSON object. Fields are taken as they are (not copied, unlike
    ``dataclasses.asdict``: 3–10× the cost on a move's lists); only a field that may hold
    a message is converted."""
    obj = {"type": msg.TYPE, "v": VERSION}
    obj.update(_plain(msg))
    return obj


def _plain(msg: Any) -> dict:
    _, fields, nested, _ = _fields(type(msg))
    return {name: _plain_value(getattr(msg, name)) if name in nested
            else getattr(msg, name) for name in fields}


def _plain_value(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(value)
    if isinstance(value, (list, tuple)):
        return [_plain_value(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain_value(v) for k, v in value.items()}
    return value


def encode(msg: Any, **fields: Any) -> bytes:
    """``msg`` as compact JSON; ``fields`` replace some of its own (a stream item's
    ``seq``: cheaper than a copy of the message made for it)."""
    obj = to_obj(msg)
    if fields:
        unknown = fields.keys() - _fields(type(msg))[1].keys()
        if unknown:
            raise TypeError(f"{msg.TYPE} has no field {', '.join(sorted(unknown))}")
        obj.update(fields)
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def decode(payload: bytes, expect: type | tuple[type, ...] | None = None) -> Any:
    """Parse and validate a JSON message; ``expect`` restricts the accepted types."""
    if len(payload) > MAX_JSON_BYTES:
        raise ProtocolError(ErrorCode.OVERSIZED, f"payload of {len(payload)} bytes exceeds "
                            f"{MAX_JSON_BYTES}")
    try:
        obj = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(ErrorCode.MALFORMED, f"payload is not JSON: {exc}") from None
    return from_obj(obj, expect)


def from_obj(obj: Any, expect: type | tuple[type, ...] | None = None) -> Any:
    if not isinstance(obj, dict):
        raise ProtocolError(ErrorCode.MALFORMED, "payload must be a JSON object")
    name = obj.get("type")
    cls = REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"unknown message type {name!r}", field="type")
    if obj.get("v") != VERSION:
        raise ProtocolError(ErrorCode.UNSUPPORTED_VERSION,
                            f"{name}: version {obj.get('v')!r} is not supported (v{VERSION})",
                            field="v")
    if expect is not None:
        allowed = expect if isinstance(expect, tuple) else (expect,)
        if cls not in allowed:
            names = ", ".join(c.TYPE for c in allowed)
            raise ProtocolError(ErrorCode.UNKNOWN_TYPE,
                                f"expected {names}, got {name}", field="type")
    body = {k: v for k, v in obj.items() if k not in ("type", "v")}
    return _build(cls, body, name)


@functools.lru_cache(maxsize=None)
def _fields(cls: type) -> tuple[dict[str, Any], dict[str, dataclasses.Field], frozenset,
                                dict[str, Callable]]:
    """Type hints, fields, the fields that may hold a message (converted by ``to_obj``)
    and each field's fast check (:func:`_fast`)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    return (hints, fields, frozenset(n for n in fields if _may_nest(hints[n])),
            {n: _fast(hints[n]) for n in fields})


def _may_nest(tp: Any) -> bool:
    """A field of this type may hold a message (``Any``: it may hold anything)."""
    if tp is Any or dataclasses.is_dataclass(tp):
        return True
    return any(_may_nest(a) for a in typing.get_args(tp)
               if not isinstance(a, (str, bool, int, float)))  # (not Literal's values)


def _build(cls: type, body: dict, where: str) -> Any:
    hints, fields, _, fast = _fields(cls)
    for k in body:
        if k not in fields:
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"{where}: unknown field {k!r}", field=k)
    values = {}
    for name, f in fields.items():
        if name not in body:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ProtocolError(ErrorCode.INVALID_FIELD, f"{where}.{name} is required",
                                    field=name)
            continue
        value = body[name]
        ok, out = fast[name](value)
        values[name] = out if ok else _check(hints[name], value, f"{where}.{name}")
    msg = cls(**values)
    if hasattr(msg, "check"):
        msg.check()
    return msg


def _check(tp: Any, value: Any, path: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin is Annotated:
        out = _check(args[0], value, path)
        if "vec3" in args[1:] and len(out) != 3:
            raise _bad(path, "3 numbers", value)
        if "profile" in args[1:] and profile_error(out):
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"{path}: {profile_error(out)}",
                                field=path.split(".", 1)[-1])
        return out
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _check(inner[0], value, path)
    if origin is Literal:
        if value not in args:
            raise _bad(path, f"one of {', '.join(map(repr, args))}", value)
        return value
    if origin is list:
        if not isinstance(value, list):
            raise _bad(path, "a list", value)
        return [_check(args[0], v, f"{path}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise _bad(path, "an object", value)
        return {k: _check(args[1], v, f"{path}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise _bad(path, "true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _bad(path, "an integer", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(_as_float(value)):
            raise _bad(path, "a finite number", value)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise _bad(path, "a string", value)
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise _bad(path, "an object", value)
        return _build(tp, {k: v for k, v in value.items() if k not in ("type", "v")}, path)
    raise TypeError(f"unsupported field type {tp!r} at {path}")



_NO = (False, None)


@functools.lru_cache(maxsize=None)
def _fast(tp: Any) -> Callable[[Any], tuple[bool, Any]]:
    """A check of a field of type ``tp`` for the common case: (True, value as
    :func:`_check` returns it) where the value is valid, else (False, None) — and then
    :func:`_check` runs, which names what is wrong and where (the fast check builds no
    paths: a move's lists are checked 5–10× sooner). A type it does not know (a nested
    message, a profile name) always takes the full check."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return lambda v: (True, v)
    if origin is Annotated:
        if "profile" in args[1:]:
            return lambda v: _NO
        inner = _fast(args[0])
        if "vec3" in args[1:]:
            def vec3(v):
                ok, out = inner(v)
                return (True, out) if ok and len(out) == 3 else _NO
            return vec3
        return inner
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        inner = _fast(rest[0])
        none = type(None) in args
        return lambda v: (True, None) if v is None and none else inner(v)
    if origin is Literal:
        return lambda v: (True, v) if v in args else _NO
    if origin is list:
        if args[0] is float:
            def floats(v):
                if type(v) is list and all(type(x) is float for x in v) and \
                        math.isfinite(sum(v)):
                    return True, v
                return _NO
            return floats
        item = _fast(args[0])
        def items(v):
            if type(v) is not list:
                return _NO
            out = []
            for x in v:
                ok, y = item(x)
                if not ok:
                    return _NO
                out.append(y)
            return True, out
        return items
    if origin is dict:
        value = _fast(args[1])
        def mapping(v):
            if type(v) is not dict:
                return _NO
            out = {}
            for k, x in v.items():
                ok, y = value(x)
                if not ok or type(k) is not str:
                    return _NO
                out[k] = y
            return True, out
        return mapping
    if tp is float:
        def number(v):
            if type(v) is float:
                return (True, v) if math.isfinite(v) else _NO
            return (True, float(v)) if type(v) is int and math.isfinite(_as_float(v)) \
                else _NO
        return number
    if tp in (bool, int, str):
        return lambda v: (True, v) if type(v) is tp else _NO
    return lambda v: _NO


def _as_float(value: int | float) -> float:
    """``value`` as a float; an integer too large for one (a JSON number of 400 digits) is
    infinite, so refused as a number rather than raising ``OverflowError``."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _bad(path: str, want: str, value: Any) -> ProtocolError:
    shown = repr(value)
    shown = shown if len(shown) <= 60 else shown[:57] + "..."
    return ProtocolError(ErrorCode.INVALID_FIELD, f"{path} must be {want}, got {shown}",
                         field=path.split(".", 1)[-1])


def error_reply(exc: ProtocolError, process: str) -> ErrorReply:
    w = exc.where
    return ErrorReply(exc.code, exc.message, process, w.get("field"), w.get("line"),
                      w.get("column"), w.get("state"))


# ---- JSON Schema --------------------------------------------------------------------

def json_schema(cls: type) -> dict:
    """JSON Schema (draft 2020-12) of one message type, as published with recordings."""
    schema = _schema_of(cls)
    schema["properties"] = {"type": {"const": cls.TYPE}, "v": {"const": VERSION},
                            **schema["properties"]}
    schema["required"] = ["type", "v"] + schema["required"]
    if hasattr(cls, "REQUIRED"):  # fields each kind needs
        schema["allOf"] = [{"if": {"properties": {"kind": {"const": kind}}},
                            "then": {"required": list(names)}}
                           for kind, names in cls.REQUIRED.items() if names]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": cls.TYPE, "description": (cls.__doc__ or "").strip(), **schema}


def _schema_of(cls: type) -> dict:
    hints = _fields(cls)[0]
    props, required = {}, []
    for f in dataclasses.fields(cls):
        props[f.name] = _schema_type(hints[f.name])
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    return {"type": "object", "properties": props, "required": required,
            "additionalProperties": False}


def _schema_type(tp: Any) -> dict:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return {}
    if origin is Annotated:
        out = _schema_type(args[0])
        if "vec3" in args[1:]:
            out.update(minItems=3, maxItems=3)
        if "profile" in args[1:]:
            out["pattern"] = PROFILE_RE
        return out
    if origin in (Union, types.UnionType):
        inner = [_schema_type(a) for a in args if a is not type(None)]
        return {"anyOf": inner + [{"type": "null"}]}
    if origin is Literal:
        return {"enum": list(args)}
    if origin is list:
        return {"type": "array", "items": _schema_type(args[0])}
    if origin is dict:
        return {"type": "object", "additionalProperties": _schema_type(args[1])}
    if dataclasses.is_dataclass(tp):
        return _schema_of(tp)
    return {"type": {bool: "boolean", int: "integer", float: "number", str: "string"}[tp]}


def all_schemas() -> dict[str, dict]:
    return {name: json_schema(cls) for name, cls in REGISTRY.items()}
