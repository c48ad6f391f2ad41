"""Canonical blocks: what a program means, in machine coordinates (mm, mm/s, s, radians).

Every block carries its source (file, line, text).  Arcs are circles or helices: the
centre lies in the plane through the start, ``normal`` is the unit plane normal oriented
so that the motion is counter-clockwise about it (right-hand rule), ``sweep`` is the total
angle (> 0, full turns included) and ``turns`` the P word (1 unless given).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

Vec = tuple[float, float, float]


@dataclass(frozen=True)
class Source:
    file: str
    line: int
    text: str


@dataclass(frozen=True)
class Line:
    kind: str  # "rapid" | "feed"
    start: Vec
    end: Vec
    feed: Optional[float]  # mm/s; None for rapids
    src: Source


@dataclass(frozen=True)
class Arc:
    start: Vec
    end: Vec
    center: Vec
    normal: Vec
    sweep: float
    turns: int
    feed: float
    src: Source


@dataclass(frozen=True)
class Dwell:
    seconds: float
    src: Source


@dataclass(frozen=True)
class Spindle:
    on: bool
    ccw: bool
    rpm: float
    src: Source


@dataclass(frozen=True)
class SpindleOrient:
    """M19 (and G87's): the spindle stopped and held at ``angle`` degrees, reached the
    ``mode`` way (cw, ccw, shortest)."""
    angle: float
    mode: str
    src: Source


@dataclass(frozen=True)
class Coolant:
    flood: bool
    mist: bool
    src: Source


@dataclass(frozen=True)
class ToolChange:
    tool: int
    src: Source


@dataclass(frozen=True)
class Pause:
    optional: bool  # M1: only when the optional-stop switch is on
    src: Source
    single_block: bool = False  # not the program's: single block, after its line
    retract: Optional["ManualRetract"] = None  # G88's: the stop for a manual retract


@dataclass(frozen=True)
class ManualRetract:
    """G88's stop: the operator takes the tool out of the hole by hand (machine mm)."""
    top: Vec  # the R plane over the hole: the tool is out of it at or past this point
    clear: Vec  # where the program goes on from (LinuxCNC's interpreter places it there)
    out: Vec  # unit: the way out of the hole

    def short_of_top(self, here: Vec) -> float | None:
        """How far short of the R plane a tool at ``here`` is, along the way out (None:
        out of the hole, at or past it)."""
        short = sum((t - h) * u for t, h, u in zip(self.top, here, self.out))
        return short if short > 1e-6 else None


@dataclass(frozen=True)
class Message:
    text: str
    kind: str  # "msg" | "debug" | "print" | "warning" (the interpreter's own)
    src: Source


@dataclass(frozen=True)
class PathMode:
    mode: str  # "exact_path" (G61) | "exact_stop" (G61.1) | "blend" (G64)
    tolerance: Optional[float]  # mm, G64 P; None: the machine default
    src: Source
    merge: Optional[float] = None  # mm, G64 Q (naive-CAM merge; 0: none; None: the default)


@dataclass(frozen=True)
class Overrides:
    enabled: bool  # M48 / M49
    src: Source


@dataclass(frozen=True)
class ProfileChoice:
    """``(PROFILE,jerk)``: the program asks for this profile order from here on."""
    profile: str  # trapezoid | jerk | snap
    src: Source


@dataclass(frozen=True)
class End:
    src: Source


Block = (Line | Arc | Dwell | Spindle | SpindleOrient | Coolant | ToolChange | Pause | Message
         | PathMode | Overrides | ProfileChoice | End)
MOTION = (Line, Arc)
