"""RS-274/NGC as CAM programs and LinuxCNC users write it (pure: text in, blocks out).

The program is read lazily, line by line, and blocks come out as a generator, so the first
block of a long program is out at once and memory does not grow with the program (the
text itself aside).  O-word jumps move a cursor in the text; loops and recursion are
bounded.  Every word this interpreter does not support is an error naming the feature:
nothing is skipped or guessed.

Choices where LinuxCNC leaves them to the machine (documented in docs/manual.md, "Programs"):
the program starts in G17 G21 G90 G91.1 G94 G54 G40 G49 G64 G80 G99 (motion mode cancelled),
at ``origin``, with block delete on; a file may end without M2/M30 or ``%``; zero-length
moves produce no block; without a tool table (``Options.only_listed_tools`` false) every
tool number exists, with zero offsets until a G10 L1 sets them; system parameters (offsets, G28/G30 homes) and the tool table
are kept in millimetres.  Coordinates go from the program to the machine as LinuxCNC's
canon takes them: G92, then the work system's XY rotation (G10 L2 R), its offset and the
tool's (:meth:`Interpreter.to_machine`).
"""
from __future__ import annotations

import math
import re
import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional

from gcode import arcs, plain
from gcode.blocks import (Arc, Block, Coolant, Dwell, End, Line, ManualRetract, Message,
                          Overrides, PathMode, Pause, ProfileChoice, Source, Spindle,
                          SpindleOrient, ToolChange)
from gcode.cutter import LEFT, RIGHT, CutterComp
from gcode.codes import (GGroup, G_0, G_1, G_10, G_17, G_18, G_19, G_2, G_20, G_21,
                         G_28, G_28_1, G_3, G_30, G_30_1, G_4, G_40, G_41, G_41_1, G_42,
                         G_42_1, G_43, G_43_1, G_43_2, G_49,
                         G_52, G_53, G_54, G_55, G_56, G_57, G_58, G_59, G_59_1, G_59_2,
                         G_59_3, G_61, G_61_1, G_64, G_80, G_90, G_90_1, G_91, G_91_1,
                         G_92, G_92_1, G_92_2, G_92_3, G_93, G_94, G_97, G_98, G_99,
                         MGroup, M_0, M_1, M_19, M_2, M_3, M_30, M_4, M_48, M_49, M_5, M_6, M_61,
                         M_98, M_99,
                         G_73, G_74, G_81, G_82, G_83, G_84, G_85, G_86, G_87, G_88, G_89,
                         M_7, M_8, M_9, PARAMETERS, P_COORD_SYSTEM, P_G28, P_G30, P_G92,
                         P_G92_ON, P_POSITION, P_TOOL, system_code, system_name, system_number,
                         system_offset)
from gcode.errors import GCodeCode, GCodeError, unsupported
from gcode.lexer import LineItems, Word, oword_of, read_line, whole_number
from gcode.parameters import PERSISTENT_SET
from gcode.text import ProgramText, as_text, line_at, search
from gcode.tools import OFFSET_AXES, Tool
from protocol.frames import ORIENT_MODES

INCH = 25.4
AXES = "xyz"
EXTRA_AXES = "abcuvw"
MIN_FEED = 1e-3  # mm/min (or inch/min): a slower F is an error, not a move of years
MAX_DWELL_S = 86400.0  # G4 P: one day
MAX_TURNS = 1000  # G2/G3 P: turns of one helix (its chords are bounded by it)

CYCLES = {73, 74, 81, 82, 83, 84, 85, 86, 87, 88, 89}  # the canned cycles (motion modes ÷ 10)
CALLS = ("call", "m98")  # the frames a subroutine or subprogram call pushes
VERSION = (2.9, 0.0)  # #<_vmajor>, #<_vminor>: the LinuxCNC whose language this reads
# LinuxCNC 2.9's predefined named parameters, read-only, from the interpreter's state
# (codes ×10 as LinuxCNC gives them: G17 → 170; flags 1 or 0; positions in program units)
PREDEFINED: dict[str, Callable[["Interpreter"], float]] = {
    "_vmajor": lambda i: VERSION[0], "_vminor": lambda i: VERSION[1],
    "_line": lambda i: i.line_start[1],
    "_motion_mode": lambda i: 800 if i.motion is None else 10 * i.motion,
    "_plane": lambda i: 10 * i.plane, "_ccomp": lambda i: i.comp_code,
    "_metric": lambda i: not i.inch, "_imperial": lambda i: i.inch,
    "_absolute": lambda i: i.absolute, "_incremental": lambda i: not i.absolute,
    "_inverse_time": lambda i: i.inverse_time, "_units_per_minute": lambda i: not i.inverse_time,
    "_units_per_rev": lambda i: 0,
    "_coord_system": lambda i: system_code(int(i.params[P_COORD_SYSTEM])),
    "_tool_offset": lambda i: any(i.tool_offset),  # (a G43 of length 0: 0, as LinuxCNC)
    "_retract_r_plane": lambda i: i.retract_to_r, "_retract_old_z": lambda i: not i.retract_to_r,
    "_spindle_rpm_mode": lambda i: 1, "_spindle_css_mode": lambda i: 0,
    "_ijk_absolute_mode": lambda i: i.arc_absolute,
    "_lathe_diameter_mode": lambda i: 0, "_lathe_radius_mode": lambda i: 1,
    "_spindle_on": lambda i: i.spindle is not None, "_spindle_cw": lambda i: i.spindle is False,
    "_mist": lambda i: i.mist, "_flood": lambda i: i.flood,
    "_speed_override": lambda i: 1, "_feed_override": lambda i: 1,
    "_adaptive_feed": lambda i: 0, "_feed_hold": lambda i: 1,
    "_feed": lambda i: i.f_word, "_rpm": lambda i: i.rpm,
    "_current_tool": lambda i: i.tool, "_selected_tool": lambda i: i.tool_selected,
    "_call_level": lambda i: sum(1 for f in i.stack if f.kind == "call"),
    "_remap_level": lambda i: 0, "_task": lambda i: 0,
    **{f"_{a}": (lambda n: lambda i: i.get(P_POSITION + n))(n) for n, a in enumerate("xyzabcuvw")},
    **{f"_abs_{a}": (lambda n: lambda i: i.pos[n] / i.unit() if n < 3 else 0.0)(n)
       for n, a in enumerate("xyzabc")},  # (2.9 has no _abs_u, _abs_v, _abs_w)
}
READ_ONLY = set(PREDEFINED) | {"_value", "_value_returned"}  # (set by o-word return)
G83_RAPID_DELTA_IN = 0.010  # inch: how far above the last peck G73/G83 come back down


@dataclass
class CycleWords:
    """A canned cycle's modal sequence: its G code, the sticky R, depth, P and Q as
    given (program units), the level (normal axis) it began at (G98 returns there), and
    G87's I, J, K."""
    code: Optional[int] = None
    r: Optional[float] = None
    z: Optional[float] = None
    p: Optional[float] = None
    q: Optional[float] = None
    initial: Optional[float] = None
    ijk: Optional[tuple[float, float, float]] = None


# G codes ×10 by modal group (gcode.codes names them)
G_GROUPS = {
    GGroup.NON_MODAL: {G_4, G_10, G_28, G_28_1, G_30, G_30_1, G_52, G_53, G_92, G_92_1,
                       G_92_2, G_92_3},
    GGroup.MOTION: {G_0, G_1, G_2, G_3, G_80, G_73, G_74, G_81, G_82, G_83, G_84, G_85, G_86,
                    G_87, G_88, G_89},
    GGroup.PLANE: {G_17, G_18, G_19},
    GGroup.DISTANCE: {G_90, G_91},
    GGroup.ARC_DISTANCE: {G_90_1, G_91_1},
    GGroup.FEED_MODE: {G_93, G_94},
    GGroup.UNITS: {G_20, G_21},
    GGroup.CUTTER_COMP: {G_40, G_41, G_41_1, G_42, G_42_1},
    GGroup.TOOL_LENGTH: {G_43, G_43_1, G_43_2, G_49},
    GGroup.RETURN_MODE: {G_98, G_99},
    GGroup.COORD_SYSTEM: {G_54, G_55, G_56, G_57, G_58, G_59, G_59_1, G_59_2, G_59_3},
    GGroup.PATH_CONTROL: {G_61, G_61_1, G_64},
    GGroup.SPINDLE_MODE: {G_97},
}
G_GROUP_OF = {g: grp for grp, codes in G_GROUPS.items() for g in codes}
UNSUPPORTED_G = {
    **{g: "NURBS and splines (G5, G5.1, G5.2, G5.3, G6.2)" for g in (50, 51, 52, 53, 62)},
    **{g: "threading (G33, G33.1, G76)" for g in (330, 331, 760)},
    **{g: "probing (G38.x)" for g in (382, 383, 384, 385)},
    **{g: "lathe cycles (G70-G72)" for g in (700, 710, 711, 720, 721)},
    70: "lathe diameter mode (G7)", 80: "lathe radius mode (G8)",
    171: "UVW planes (G17.1-G19.1)", 181: "UVW planes (G17.1-G19.1)",
    191: "UVW planes (G17.1-G19.1)",
    950: "feed per revolution (G95)",
    960: "constant surface speed (G96)",
}
M_GROUPS = {MGroup.STOPPING: {M_0, M_1, M_2, M_30}, MGroup.TOOL_CHANGE: {M_6, M_61},
            MGroup.SPINDLE: {M_3, M_4, M_5, M_19}, MGroup.COOLANT: {M_7, M_8, M_9},
            MGroup.OVERRIDES: {M_48, M_49}, MGroup.SUBPROGRAM: {M_98, M_99}}
M_GROUP_OF = {m: grp for grp, codes in M_GROUPS.items() for m in codes}
UNSUPPORTED_M = {60: "pallet change (M60)",
                 50: "feed override control (M50)",
                 51: "spindle override control (M51)", 52: "adaptive feed (M52)",
                 53: "feed stop control (M53)", 62: "digital outputs (M62-M65)",
                 63: "digital outputs (M62-M65)", 64: "digital outputs (M62-M65)",
                 65: "digital outputs (M62-M65)", 66: "waiting on inputs (M66)",
                 67: "analog outputs (M67/M68)", 68: "analog outputs (M67/M68)",
                 70: "modal state save/restore (M70-M73)", 71: "modal state save/restore (M70-M73)",
                 72: "modal state save/restore (M70-M73)", 73: "modal state save/restore (M70-M73)"}
PATH_MODES = {G_61: "exact_path", G_61_1: "exact_stop", G_64: "blend"}


@dataclass
class Options:
    file: str = "<program>"
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # machine position at start, mm
    block_delete: bool = True  # lines starting with '/' are skipped
    tools: dict[int, Tool] = field(default_factory=dict)  # the tool table (gcode.tools)
    only_listed_tools: bool = False  # True: a tool not in ``tools`` is an error (LinuxCNC,
    # a machine with a tool table); False: every tool exists, offsets 0 until G10 L1 sets them
    max_loop_iterations: int = 1_000_000  # per loop, and loop passes plus subroutine
    # calls in the whole program (nested loops or branching recursion, each within its own
    # bound, multiply: a program-wide count keeps the time bounded)
    max_call_depth: int = 100
    warn_without_end: bool = True  # a Message "warning" where the file ends without M2,
    # M30 or % (a line typed in, MDI, has none)
    parameters: dict[int, float] = field(default_factory=dict)  # kept ones at the start
    # (gcode.parameters: the work offsets, G92, G28/G30 of the parameter file)
    subroutine_file: Optional[Callable[[str], Optional[tuple[str, str]]]] = None
    # ``o<name> call`` of a subroutine the program does not define: the (file, text) of
    # ``name.ngc`` where the shell finds it (None: nowhere; gcode stays free of I/O)
    bulk_lines: bool = True  # runs of plain G0/G1 lines read at once (gcode.plain: the
    # same blocks, about ten times sooner); False: every line read one by one


@dataclass
class Frame:
    """An active O-word construct: a call, a loop or an if."""
    kind: str  # call, while, do, repeat, if
    label: str
    resume: tuple[int, int] = (0, 0)  # where to continue (call: after the call; loop: body)
    count: float = 0.0  # repeat: remaining
    iterations: int = 0
    taken: bool = False  # if: a branch has run
    numbered: Optional[list[float]] = None  # call: the caller's #1-#30
    source: Optional[tuple[str, ProgramText]] = None  # call: the caller's (file, text)
    start: tuple[int, int] = (0, 0)  # m98: where the subprogram's body starts (L repeats)
    named: Optional[dict[str, float]] = None  # call: the caller's local names
    seen: Optional[str] = None  # loop: its state at a pass (Interpreter._never_ends)


class Interpreter:
    """Interpret one program; iterate :meth:`blocks` (or call :meth:`check`)."""

    def __init__(self, text: str | ProgramText, options: Options | None = None) -> None:
        self.text = as_text(text)  # (gcode.text: a string, or a file read in windows)
        self.opt = options or Options()
        self.params = [0.0] * PARAMETERS
        self.globals: dict[str, float] = {"_value": 0.0, "_value_returned": 0.0}
        self.locals: dict[str, float] = {}
        self.pos = list(self.opt.origin)
        self.inch = False
        self.absolute = True
        self.arc_absolute = False
        self.plane = 17  # G17 (XY), G18 (XZ), G19 (YZ): the code
        self.inverse_time = False
        self.feed = 0.0  # mm/min (G94: F in the units in effect when it was read, as
        # LinuxCNC converts it when it is sent; a later G20/G21 does not change it) or
        # 1/min (G93)
        self.motion: Optional[int] = None
        self.retract_to_r = True  # G99 (True, LinuxCNC's start) or G98: where a canned
        # cycle retracts
        self.cycle = CycleWords()  # a canned cycle's sticky words and initial level
        self.path_mode: PathMode | None = None  # the last G61/G61.1/G64 (a cycle restores it)
        self.params[P_COORD_SYSTEM] = 1.0  # G54
        for n, v in self.opt.parameters.items():
            self.params[n] = v
        self.kept_changed = False  # a kept parameter was set (the file is written again)
        self.comp: Optional[CutterComp] = None  # G41/G42 in effect (gcode.cutter); then
        # self.pos is the programmed point, the tool's is the compensation's
        self.comp_code = G_40  # #<_ccomp>
        self.arc_not_allowed = False  # just after G40: the next move must be straight
        self.tool_left_at: Optional[list[float]] = None  # after G40, until a move: where
        # compensation left the tool (self.pos is the programmed point)
        self.tool_offset = [0.0, 0.0, 0.0]  # mm, X Y Z: the G43/G43.1 in effect
        self.tools = dict(self.opt.tools)
        self.tools_changed = False  # G10 L1/L10/L11 changed the table (it is written again)
        self.f_word = 0.0  # the last F as written (#<_feed>)
        self.tool_selected = 0
        self.tool = 0
        self.rpm = 0.0
        self.spindle: Optional[bool] = None  # None off, False cw, True ccw
        self.flood = self.mist = False
        self.stack: list[Frame] = []
        self.passes = 0  # loop passes and calls so far (Options.max_loop_iterations)
        self.subs: dict[str, tuple[str, ProgramText, tuple[int, int]]] = {}  # label ->
        # (file, text, where its body starts)
        self.file = self.opt.file  # the file being read: the program's, or a subroutine's
        self.cursor = (0, 1)  # (offset in text, line number) of the next line
        self.line_start = (0, 1)  # the same, of the line just read
        self.percent = False  # program delimited by %
        self.ended = False
        self.errors: list[GCodeError] = []

    # ---- parameters (the lexer's view) ---------------------------------------------------
    def get(self, key: int | str) -> float:
        if isinstance(key, int):
            if P_TOOL <= key <= P_TOOL + 13:
                return self.tool_parameter(key - P_TOOL)
            if P_POSITION <= key < P_POSITION + 9:  # where the program is, in its own terms
                axis = key - P_POSITION
                return self.to_program(self.pos)[axis] / self.unit() if axis < 3 else 0.0
            return self.params[key]  # (the position parameters in machine units, mm:
            # LinuxCNC keeps them in its machine's units, whatever G20/G21 says)
        if key in PREDEFINED:
            return float(PREDEFINED[key](self))
        table = self.globals if key.startswith("_") else self.locals
        if key not in table:
            raise GCodeError(GCodeCode.PARAMETER, f"Named parameter #<{key}> not defined")
        return table[key]

    def exists(self, key: str) -> bool:
        return key in PREDEFINED or key in (self.globals if key.startswith("_") else self.locals)

    def set(self, key: int | str, value: float) -> None:
        if isinstance(key, int):
            if P_POSITION <= key < P_POSITION + 9 or P_TOOL <= key <= P_TOOL + 13:
                raise GCodeError(GCodeCode.PARAMETER, f"Parameter #{key} (the current "
                                 f"{'position' if key >= P_POSITION else 'tool'}) is "
                                 "read-only")
            self.params[key] = value
            self.kept_changed = self.kept_changed or key in PERSISTENT_SET
        elif key in READ_ONLY:
            raise GCodeError(GCodeCode.PARAMETER, f"Cannot assign to read-only parameter "
                             f"#<{key}>")
        elif key.startswith("_"):
            self.globals[key] = value
        else:
            self.locals[key] = value

    def unit(self) -> float:
        """mm per program unit now (G20: 25.4, G21: 1)."""
        return INCH if self.inch else 1.0

    # ---- the tool table ---------------------------------------------------------------
    def tool_entry(self, number: int, col: int) -> Tool:
        """Tool ``number``'s entry; without a table any tool is there, offsets 0."""
        if number in self.tools:
            return self.tools[number]
        if number == 0 or number > 0 and not self.opt.only_listed_tools:
            return Tool(number, number)
        raise GCodeError(GCodeCode.WORD, f"Requested tool {number} not found in the tool "
                         "table", column=col)

    def tool_parameter(self, index: int) -> float:
        """#5400 + ``index``: the current tool's number, offsets, diameter, angles and
        orientation (machine units, mm)."""
        tool = self.tools.get(self.tool, Tool(self.tool, self.tool))
        if index == 0:
            return float(tool.number)
        if index <= 9:
            return tool.offset(OFFSET_AXES[index - 1])
        return [tool.diameter, tool.front_angle, tool.back_angle, float(tool.orientation)
                ][index - 10]

    # ---- driving ----------------------------------------------------------------------------
    def next_line(self) -> tuple[int, str] | None:
        off, number = self.cursor
        text = self.text
        if off > text.size or (off == text.size and off > 0 and text.ends_with_newline):
            return None
        line, after = line_at(text, off)
        self.line_start = (off, number)
        self.cursor = (after, number + 1)
        return number, line[:-1] if line.endswith("\r") else line

    @property
    def read_fraction(self) -> float:
        """How much of the program has been read (0–1): a long command's progress (inside
        a subroutine file, where its call was)."""
        outer = self._call_from_program()
        at, text = (outer.resume[0], outer.source[1]) if outer else (self.cursor[0], self.text)
        return min(1.0, at / max(text.size, 1))

    def _call_from_program(self) -> Optional[Frame]:
        """Inside a subroutine file: the program's call that led into it (None: reading
        the program itself)."""
        if self.file == self.opt.file:
            return None
        return next((f for f in self.stack if f.kind == "call" and f.source[0] == self.opt.file),
                    None)

    def _calling_line(self) -> int:
        """Inside a subroutine file: the program's line that called into it (its blocks
        are that line's, for the plan's rows, the progress and the UI; an error names the
        subroutine file and its own line)."""
        outer = self._call_from_program()
        return outer.resume[1] - 1 if outer is not None else self.line_start[1]

    def blocks(self) -> Iterator[Block]:
        """The program's canonical blocks, lazily; raises GCodeError at the first error."""
        return self._run(collect=False)

    def check(self, runs: bool = False) -> Iterator[Block | plain.LineRun]:
        """Like :meth:`blocks`, but errors are collected in ``self.errors`` and the
        offending line is skipped, so one pass reports every error the state allows.
        ``runs``: a run of plain lines comes as one :class:`gcode.plain.LineRun` (its
        moves as arrays, for a summary) instead of its Line blocks."""
        return self._run(collect=True, runs=runs)

    def _run(self, collect: bool, runs: bool = False) -> Iterator[Block | plain.LineRun]:
        last = Source(self.file, 0, "")
        while not self.ended:
            run = self._plain_run() if self.opt.bulk_lines else None
            if run is not None:
                last = self._source(run.last[1], run.last_text)
                if runs:
                    yield run
                else:
                    yield from run.blocks()
                continue
            nxt = self.next_line()
            if nxt is None:
                break
            number, line = nxt
            last = src = self._source(number, line)
            try:
                yield from self.execute(line, src)
            except GCodeError as exc:
                exc.located(self.file, number)
                if not collect or exc.fatal:
                    if collect:
                        self.errors.append(exc)
                        return
                    raise
                self.errors.append(exc)
        if not self.ended:
            if self.stack:
                top = self.stack[-1]
                exc = GCodeError(GCodeCode.FLOW, f"o{top.label} {top.kind} is never closed",
                                 last.line, 1, self.file, fatal=True)
                if collect:
                    self.errors.append(exc)
                    return
                raise exc
            if self.percent:  # opened by % and never closed (nor ended by M2/M30)
                exc = GCodeError(GCodeCode.SYNTAX, "File ended with no percent sign",
                                 last.line, 1, self.file, fatal=True)
                if collect:
                    self.errors.append(exc)
                    return
                raise exc
            if self._seen_code and self.opt.warn_without_end:  # (LinuxCNC refuses it: "File ended with no percent sign or
                # program end"; run here, and said)
                yield from self._through_comp(Message(
                    f"{self.opt.file} ends without M2, M30 or %: the program ends at its last "
                    "line (LinuxCNC refuses such a file)", "warning", last))
            yield from self._through_comp(End(last))

    def _source(self, number: int, line: str) -> Source:
        """A line's source: in a subroutine file, the program's calling line."""
        return Source(self.file, number, line) if self.file == self.opt.file else \
            Source(self.opt.file, self._calling_line(), line)

    def _plain_run(self) -> Optional[plain.LineRun]:
        """The run of plain lines at the cursor, read at once (None: there is none, or the
        state is one in which plain lines mean more than a straight move: cutter
        compensation, a rotated system, inverse time, an arc or cycle mode, a tool where
        compensation left it). The state is advanced past it as line by line."""
        if (self.comp is not None or self.tool_left_at is not None or self.inverse_time
                or self.motion not in (None, 0, 1) or self.rotation()):
            return None
        start = plain.PlainStart(tuple(self.pos), self.motion, self.feed, self.f_word,
                                 self.unit(), self.absolute,
                                 tuple(self.to_machine((0.0, 0.0, 0.0))), MIN_FEED)
        in_program = self.file == self.opt.file
        base, window = self.text.window(self.cursor[0], plain.RUN_AHEAD)
        run = plain.read_run(window, self.cursor, start, self.opt.file,
                             None if in_program else self._calling_line(), base)
        if run is None:
            return None
        self.pos = list(run.pos)
        self.motion, self.feed, self.f_word = run.motion, run.feed_mm_min, run.f_word
        if run.words:
            self._seen_code = True
        if run.motion_word:
            self.cycle = CycleWords()
        if run.axes:
            self.arc_not_allowed = False
        self.cursor, self.line_start = run.after, run.last
        return run

    # ---- one line -----------------------------------------------------------------------
    def execute(self, line: str, src: Source) -> Iterator[Block]:
        stripped = line.strip()
        if stripped.startswith("%"):
            if stripped != "%" and not stripped[1:].lstrip().startswith(("(", ";")):
                raise GCodeError(GCodeCode.SYNTAX, "Text after % on the program delimiter line",
                                 column=line.index("%") + 2)
            if self.percent or self._seen_code:
                self.ended = True
                yield from self._through_comp(End(src))
            self.percent = True
            return
        if stripped.startswith("/") and self.opt.block_delete:
            return
        items = read_line(line, self)
        if items.oword is not None:
            if items.words:
                raise GCodeError(GCodeCode.SYNTAX, "Words after an O-word control statement",
                                 column=items.words[0].column)
            self._seen_code = True
            self.control(items, src)
            return
        if items.words or items.settings:
            self._seen_code = True
        comp = copy.deepcopy(self.comp) if self.comp is not None else None  # (restored
        # if the line is in error)
        try:
            out: list[Block] = []
            for kind, text in items.comments:
                if kind == "abort":  # LinuxCNC's (ABORT,…): the program ends with its text
                    raise GCodeError(GCodeCode.ABORT, text or "aborted by the program")
                out += self._through_comp(ProfileChoice(text, src) if kind == "profile"
                                          else Message(text, kind, src))
            words = self.group(items.words)
            for key, value in items.settings:
                self.set(key, value)
            for block in self.actions(words, src):
                out += block.blocks if isinstance(block, _Released) else \
                    self._through_comp(block)
        except GCodeError:
            self.comp = comp
            raise
        yield from out  # a line's blocks only once it is all valid

    def _through_comp(self, block: Block) -> list[Block]:
        """A block that does not move, in order behind a move compensation holds (the
        program's end lets everything out first)."""
        if self.comp is None:
            return [block]
        if isinstance(block, End):
            return self.comp.flush() + [block]
        return self.comp.hold(block)

    _seen_code = False

    def group(self, words: list[Word]) -> "Words":
        w = Words()
        for word in words:
            letter = word.letter
            if letter == "g":
                code = round(word.value * 10)
                if abs(word.value * 10 - code) > 1e-6:
                    raise GCodeError(GCodeCode.WORD, "Unknown g code used", column=word.column)
                if code in UNSUPPORTED_G:
                    raise unsupported(UNSUPPORTED_G[code], word.column)
                grp = G_GROUP_OF.get(code)
                if grp is None:
                    raise GCodeError(GCodeCode.WORD, "Unknown g code used", column=word.column)
                motion = GGroup.MOTION
                if grp == motion and motion in w.groups and G_80 in (code, w.groups[motion][0]):
                    if code == G_80:  # "G80 G0": cancel, then the other motion mode
                        continue
                elif grp in w.groups and grp != GGroup.NON_MODAL:
                    raise GCodeError(GCodeCode.MODAL, "Two G codes used from same modal group",
                                     column=word.column)
                if grp == GGroup.NON_MODAL and code != G_53 and GGroup.NON_MODAL in w.groups:
                    raise GCodeError(GCodeCode.MODAL, "Two G codes used from same modal group",
                                     column=word.column)
                if code == G_53:
                    w.g53 = True
                else:
                    w.groups[grp] = (code, word.column)
            elif letter == "m":
                code = round(word.value)
                if abs(word.value - code) > 1e-6:
                    raise GCodeError(GCodeCode.WORD, "Unknown m code used", column=word.column)
                if code in UNSUPPORTED_M or 100 <= code <= 199:
                    raise unsupported(UNSUPPORTED_M.get(code, f"user M code M{code}"),
                                      word.column)
                grp = M_GROUP_OF.get(code)
                if grp is None:
                    raise GCodeError(GCodeCode.WORD, "Unknown m code used", column=word.column)
                if grp in w.mgroups:  # (M7 M8 too: LinuxCNC refuses them on one line)
                    raise GCodeError(GCodeCode.MODAL, "Two m codes used from same modal group",
                                     column=word.column)
                w.mgroups[grp] = (code, word.column)
            elif letter in EXTRA_AXES:
                raise unsupported("rotary and extra axes (A, B, C, U, V, W)", word.column)
            elif letter in "ne":
                raise GCodeError(GCodeCode.WORD, f"Unknown word starting with {letter}",
                                 column=word.column)
            else:
                if letter in w.values:
                    raise GCodeError(GCodeCode.WORD, f"Multiple {letter} words on one line",
                                     column=word.column)
                value = word.value
                if letter == "l":  # LinuxCNC's read_l: a whole number, not negative
                    number = whole_number(value)
                    if number is None:
                        raise GCodeError(GCodeCode.SYNTAX, "Non integer value for integer",
                                         column=word.column)
                    value = float(number)
                    if value < 0:
                        raise GCodeError(GCodeCode.WORD, "Negative l word used",
                                         column=word.column)
                w.values[letter] = (value, word.column)
        return w

    # ---- actions in RS-274/NGC order -------------------------------------------------------------
    def actions(self, w: "Words", src: Source) -> Iterator[Block]:
        """The line's effects in RS-274/NGC's order of execution."""
        k = self.unit()
        g = w.groups
        if GGroup.FEED_MODE in g:
            self.inverse_time = g[GGroup.FEED_MODE][0] == G_93
        yield from self._feed_speed_tool(w, src, k)  # (F before G20/G21: the old units)
        yield from self._switches(w, src)
        g0 = g.get(GGroup.NON_MODAL, (None, 0))
        if g0[0] == G_4:
            p = w.take("p")
            if p is None:
                raise GCodeError(GCodeCode.WORD, "Dwell time missing with G4", column=g0[1])
            if p[0] < 0:
                raise GCodeError(GCodeCode.WORD, "Negative dwell time", column=p[1])
            if p[0] > MAX_DWELL_S:
                raise GCodeError(GCodeCode.WORD, f"Dwell of {p[0]:g} s is longer than "
                                 f"{MAX_DWELL_S:g} s (one day)", column=p[1])
            yield Dwell(p[0], src)
        k = yield from self._modes(w, src, k)
        yield from self._motion_or_axes_code(w, src, k, g0)
        sub = w.mgroups.get(MGroup.SUBPROGRAM)
        p_l = (w.take("p"), w.take("l")) if sub and sub[0] == M_98 else None
        w.leftovers()
        if sub is not None:  # (the line's other words done first, as an O-word call)
            if sub[0] == M_98:
                self.m98(p_l[0], p_l[1], sub[1])
            elif self.m99(sub[1]):
                self.ended = True  # M99 in the main program ends it (LinuxCNC 2.9)
                yield End(src)
                return
        if MGroup.STOPPING in w.mgroups:
            m = w.mgroups[MGroup.STOPPING][0]
            if m in (M_2, M_30):  # (LinuxCNC's program end: the spindle stopped and
                self.ended = True  # the coolant off, where they were on)
                if self.spindle is not None:
                    yield Spindle(False, self.spindle, self.rpm, src)
                    self.spindle = None
                if self.flood or self.mist:
                    self.flood = self.mist = False
                    yield Coolant(False, False, src)
                yield End(src)
            else:
                yield Pause(m == M_1, src)

    def _feed_speed_tool(self, w: "Words", src: Source, k: float) -> Iterator[Block]:
        """F (in the units ``k`` in effect before the line's G20/G21), S (a running
        spindle takes the new speed) and T."""
        if "f" in w.values:
            f, col = w.values["f"]
            if f < 0:
                raise GCodeError(GCodeCode.FEED, "Negative F word found", column=col)
            if 0 < f < MIN_FEED:  # (a move at such a feed would take years)
                raise GCodeError(GCodeCode.FEED, f"F{f:g} is below the slowest feed the machine "
                                 f"runs (F{MIN_FEED:g})", column=col)
            self.feed = f if self.inverse_time else f * k
            self.f_word = f
        if "s" in w.values:
            s, col = w.values["s"]
            if s < 0:
                raise GCodeError(GCodeCode.WORD, "Negative spindle speed used", column=col)
            self.rpm = s
            if self.spindle is not None and MGroup.SPINDLE not in w.mgroups:
                yield Spindle(True, self.spindle, s, src)
        if "t" in w.values:
            t, col = w.values["t"]
            if t < 0 or t != int(t):
                raise GCodeError(GCodeCode.WORD, "Negative tool id used" if t < 0 else
                                 "Tool id must be an integer", column=col)
            self.tool_entry(int(t), col)  # (a tool not in the table: refused here)
            self.tool_selected = int(t)

    def _orient(self, w: "Words", src: Source) -> Iterator[Block]:
        """M19 R<angle> P<way> Q<timeout>, as LinuxCNC: the spindle counts as stopped;
        an orientation only with R or P (R 0, P 0 by default); Q alone orients nothing
        (LinuxCNC waits for an orientation commanded before; this machine's spindle is
        oriented as the entry runs, so there is nothing to wait for)."""
        r, p = w.take("r"), w.take("p")
        w.take("q")  # (LinuxCNC's wait for the orientation: nothing to wait for here)
        if r is not None and w.groups.get(GGroup.PATH_CONTROL, (None,))[0] == G_64:
            raise GCodeError(GCodeCode.WORD, "R word is ambiguous on a line with both G64 "
                             "and M19 - use separate lines", column=r[1])
        mode = 0
        if p is not None:
            if abs(round(p[0]) - p[0]) > 0.001:
                raise GCodeError(GCodeCode.WORD, "P value not an integer with M19 G2 or G3",
                                 column=p[1])
            mode = round(p[0])
            if not 0 <= mode <= 2:
                raise GCodeError(GCodeCode.WORD, "P value must be 0,1,or 2 with M19",
                                 column=p[1])
        if r is not None and not 0 <= r[0] <= 360:
            raise GCodeError(GCodeCode.WORD, "R value must be within 0..360 with M19",
                             column=r[1])
        self.spindle = None
        if r is not None or p is not None:
            yield SpindleOrient(r[0] if r is not None else 0.0, ORIENT_MODES[mode], src)

    def _switches(self, w: "Words", src: Source) -> Iterator[Block]:
        """M6, the spindle (M3/M4/M5), coolant (M7/M8/M9) and overrides (M48/M49)."""
        if MGroup.TOOL_CHANGE in w.mgroups:
            m, col = w.mgroups[MGroup.TOOL_CHANGE]
            if m == M_61:  # the tool in the spindle is now Q, nothing moves
                q = w.take("q")
                if q is None or q[0] < 0 or q[0] != int(q[0]):
                    raise GCodeError(GCodeCode.WORD, "Need non-negative Q-word to specify tool "
                                     "number with M61", column=col)
                self.tool_entry(int(q[0]), q[1])
                self.tool = self.tool_selected = int(q[0])
            else:
                self._refused_in_comp("Cannot change tools with cutter radius compensation "
                                      "on", col)
                self.tool = self.tool_selected
                if self.tool_left_at is not None:  # (LinuxCNC reads where the machine is
                    self.pos = self.tool_left_at   # after a tool change)
                yield ToolChange(self.tool, src)
        if MGroup.SPINDLE in w.mgroups:
            m = w.mgroups[MGroup.SPINDLE][0]
            if m == M_19:
                yield from self._orient(w, src)
            else:
                self.spindle = None if m == M_5 else (m == M_4)
                yield Spindle(m != M_5, m == M_4, self.rpm, src)
        if MGroup.COOLANT in w.mgroups:
            m = w.mgroups[MGroup.COOLANT][0]
            if m == M_9:
                self.flood = self.mist = False
            else:
                self.mist = self.mist or m == M_7
                self.flood = self.flood or m == M_8
            yield Coolant(self.flood, self.mist, src)
        if MGroup.OVERRIDES in w.mgroups:
            yield Overrides(w.mgroups[MGroup.OVERRIDES][0] == M_48, src)

    def _modes(self, w: "Words", src: Source, k: float) -> Iterator[Block]:
        """The plane, units, tool length offset, work system, path control and distance
        modes; returns the unit factor in effect after them."""
        g = w.groups
        if GGroup.PLANE in g:
            plane = g[GGroup.PLANE][0] // 10
            if self.comp is not None and plane != self.plane:
                raise GCodeError(GCodeCode.MODAL, "Cannot change planes with cutter radius "
                                 "compensation on", column=g[GGroup.PLANE][1])
            self.plane = plane
        if GGroup.UNITS in g:
            self.inch = g[GGroup.UNITS][0] == G_20
            if self.comp is not None:  # (allowed, as in LinuxCNC: its gouge check's units)
                self.comp.inch = self.inch
            k = self.unit()
        if GGroup.CUTTER_COMP in g:
            yield _Released(self.cutter_comp(*g[GGroup.CUTTER_COMP], w, k))
        if self.comp is not None:
            for grp, what in ((GGroup.TOOL_LENGTH, "tool offset"),
                              (GGroup.COORD_SYSTEM, "coordinate systems"),
                              (GGroup.PATH_CONTROL, "control mode")):
                if grp in g:
                    raise GCodeError(GCodeCode.MODAL, f"Cannot change {what} with cutter "
                                     "radius compensation on", column=g[grp][1])
        if GGroup.TOOL_LENGTH in g:
            code, col = g[GGroup.TOOL_LENGTH]
            if code == G_49:
                self.tool_offset = [0.0, 0.0, 0.0]
            elif code == G_43:  # the table's offsets of H, or of the tool in the spindle
                h = w.take("h")
                if h is not None and h[0] != int(h[0]):
                    raise GCodeError(GCodeCode.WORD, "H word must be an integer", column=h[1])
                tool = self.tool_entry(int(h[0]) if h is not None else self.tool,
                                       h[1] if h is not None else col)
                self.tool_offset = [tool.offset(a) for a in AXES]
            elif code == G_43_2:  # the table's offsets of H added to those in effect
                h = w.take("h")
                if h is None:
                    raise GCodeError(GCodeCode.WORD, "G43.2: H-word missing", column=col)
                tool = self.tool_entry(int(h[0]), h[1])
                self.tool_offset = [o + tool.offset(a) for o, a in zip(self.tool_offset, AXES)]
            else:  # G43.1: the offsets given on the line (the others as they are)
                given = {a: w.take(a) for a in AXES}
                self.tool_offset = [v[0] * k if v is not None else o
                                    for v, o in zip(given.values(), self.tool_offset)]
        if GGroup.COORD_SYSTEM in g:
            self.params[P_COORD_SYSTEM] = float(system_number(g[GGroup.COORD_SYSTEM][0]))
        if GGroup.PATH_CONTROL in g:
            code, col = g[GGroup.PATH_CONTROL]
            p, q = w.take("p"), w.take("q")
            tol = p[0] * k if p is not None and code == G_64 else None
            # Q, the naive-CAM merge tolerance; omitted: None, the planner's default
            # (a twentieth of the tolerance in effect: docs/lookahead.md)
            merge = q[0] * k if q is not None and code == G_64 else None
            if p is not None and code != G_64:
                raise GCodeError(GCodeCode.WORD, "P word with no g code that uses it", column=p[1])
            if q is not None and code != G_64:
                raise GCodeError(GCodeCode.WORD, "Q word with no g code that uses it", column=q[1])
            self.path_mode = PathMode(PATH_MODES[code], tol, src, merge)
            yield self.path_mode
        if GGroup.RETURN_MODE in g:
            self.retract_to_r = g[GGroup.RETURN_MODE][0] == G_99
        if GGroup.DISTANCE in g:
            self.absolute = g[GGroup.DISTANCE][0] == G_90
        if GGroup.ARC_DISTANCE in g:
            self.arc_absolute = g[GGroup.ARC_DISTANCE][0] == G_90_1
        return k

    def _motion_or_axes_code(self, w: "Words", src: Source, k: float, g0: tuple
                             ) -> Iterator[Block]:
        """G10/G28/G30/G92 with their axis words, or the motion mode's move."""
        g = w.groups
        if g0[0] in (G_10, G_28, G_28_1, G_30, G_30_1, G_52, G_92, G_92_1, G_92_2, G_92_3):
            if GGroup.MOTION in g and w.has_axes():
                raise GCodeError(GCodeCode.MODAL,
                                 "Cannot use two G codes that both use axis values",
                                 column=g0[1])
            yield from self.non_modal(g0[0], g0[1], w, src, k)
        elif GGroup.MOTION in g or (w.has_axes() and self.motion is not None):
            if GGroup.MOTION in g:
                code = g[GGroup.MOTION][0]
                self.motion = None if code == G_80 else code // 10
                if self.motion not in CYCLES:  # the cycle's modal sequence is over
                    self.cycle = CycleWords()
            if self.motion is not None and (w.has_axes() or GGroup.MOTION in g):
                yield from self.motion_block(w, src, k, g.get(GGroup.MOTION, (0, 1))[1])
            elif w.has_axes():
                raise GCodeError(GCodeCode.MODAL,
                                 "Cannot use axis values without a g code that uses "
                                 "them", column=w.first_axis_column())
        elif w.has_axes():
            raise GCodeError(GCodeCode.MODAL,
                             "Cannot use axis values without a g code that uses them",
                             column=w.first_axis_column())

    # ---- cutter compensation (gcode.cutter) --------------------------------------------------
    def cutter_comp(self, code: int, col: int, w: "Words", k: float) -> list[Block]:
        """G40 (off: what compensation holds ends where it is), G41/G42 [D tool] (the
        tool's radius from the table, or the tool in the spindle's), G41.1/G42.1 D
        (a diameter); a negative radius changes the side, as in LinuxCNC."""
        if code == G_40:
            out: list[Block] = []
            comp, self.comp, self.comp_code = self.comp, None, G_40
            if comp is not None and comp.radius > 0.0 and not comp.first:
                out = comp.leave()
                self.arc_not_allowed = True
                self.tool_left_at = list(comp.out_at)  # (the next move starts there; the
                # axes it does not name are the programmed point's)
            return out
        if self.plane not in (17, 18):
            raise GCodeError(GCodeCode.MODAL,
                             "Cutter radius compensation allowed only in XY, XZ planes", column=col)
        if self.comp is not None:
            raise GCodeError(GCodeCode.MODAL, "Cannot turn cutter radius comp on when on",
                             column=col)
        d = w.take("d")
        name = code // 10
        if code in (G_41_1, G_42_1):
            if d is None:
                raise GCodeError(GCodeCode.WORD, f"G{name}.1 with no D word", column=col)
            l_word = w.take("l")
            if l_word is not None and self.plane != 18:
                raise GCodeError(GCodeCode.WORD, f"G{name}.1 with L word, but plane is not "
                                 "G18", column=l_word[1])
            orientation = int(l_word[0]) if l_word is not None else 0
            radius = d[0] * k / 2.0
        else:
            if d is not None and (abs(d[0] - int(d[0] + 0.5)) >= 0.0001 or d[0] < 0):
                raise GCodeError(GCodeCode.WORD, f"G{name} requires D word to be a whole "
                                 "number", column=d[1])
            tool = self.tool_entry(int(d[0] + 0.5) if d is not None else self.tool,
                                   d[1] if d is not None else col)
            orientation = tool.orientation
            if orientation not in (0, 9) and self.plane != 18:
                raise GCodeError(GCodeCode.WORD, f"G{name} with lathe tool, but plane is not "
                                 "G18", column=col)
            radius = tool.diameter / 2.0
        side = LEFT if code in (G_41, G_41_1) else RIGHT
        if radius < 0.0:
            radius, side = -radius, -side
        frame = tuple(self.to_machine_vector([1.0 if j == i else 0.0 for j in range(3)])
                      for i in arcs.PLANES[self.plane])  # (first, second, normal)
        self.comp = CutterComp(side, radius, self.pos, frame, orientation)
        self.comp.inch = self.inch
        self.comp_code = code
        return []

    def _tool_start(self) -> tuple:
        """Where the tool is: the current point, or where compensation left it."""
        start, self.tool_left_at = tuple(self.tool_left_at or self.pos), None
        return start

    def _refused_in_comp(self, what: str, col: int) -> None:
        if self.comp is not None:
            raise GCodeError(GCodeCode.MODAL, what, column=col)

    # ---- coordinates --------------------------------------------------------------------------
    def rotation(self, system: int | None = None) -> float:
        """The XY rotation of a work system (that in effect by default), degrees."""
        return self.params[system_offset(system or int(self.params[P_COORD_SYSTEM]), 9)]

    def to_machine(self, prog, system: int | None = None, g92: bool = True,
                   tool: bool = True) -> list[float]:
        """Machine mm of a point in program coordinates (mm): as LinuxCNC's canon, G92
        first, then the system's XY rotation about its zero, then its offset and the
        tool's (``rotate_and_offset``). ``system``, ``g92``, ``tool``: another system,
        without G92, without the tool offset (G10 L10/L11/L20 solve for those)."""
        p = self.params
        base = system_offset(system or int(p[P_COORD_SYSTEM]), 0)  # (its X, Y, Z, …, R)
        shift = p[P_G92:P_G92 + 3] if g92 and p[P_G92_ON] else (0.0, 0.0, 0.0)
        x, y, z = prog[0] + shift[0], prog[1] + shift[1], prog[2] + shift[2]
        if p[base + 9]:
            c, s = math.cos(math.radians(p[base + 9])), math.sin(math.radians(p[base + 9]))
            x, y = x * c - y * s, x * s + y * c
        t = self.tool_offset if tool else (0.0, 0.0, 0.0)
        return [x + p[base] + t[0], y + p[base + 1] + t[1], z + p[base + 2] + t[2]]

    def to_program(self, machine, system: int | None = None, g92: bool = True
                   ) -> list[float]:
        """Program coordinates (mm) of a machine point: :meth:`to_machine` undone."""
        p = self.params
        base = system_offset(system or int(p[P_COORD_SYSTEM]), 0)
        t = self.tool_offset
        x, y, z = (machine[0] - p[base] - t[0], machine[1] - p[base + 1] - t[1],
                   machine[2] - p[base + 2] - t[2])
        if p[base + 9]:
            c, s = math.cos(math.radians(p[base + 9])), math.sin(math.radians(p[base + 9]))
            x, y = x * c + y * s, -x * s + y * c
        shift = p[P_G92:P_G92 + 3] if g92 and p[P_G92_ON] else (0.0, 0.0, 0.0)
        return [x - shift[0], y - shift[1], z - shift[2]]

    def to_machine_vector(self, vec: list[float]) -> tuple[float, float, float]:
        """A direction in program coordinates, in the machine's (the rotation only)."""
        r = self.rotation()
        if not r:
            return tuple(vec)
        c, s = math.cos(math.radians(r)), math.sin(math.radians(r))
        return (vec[0] * c - vec[1] * s, vec[0] * s + vec[1] * c, vec[2])

    def g92(self, axis: int) -> float:
        """The G92 (or G52) offset of ``axis`` in effect, mm: the parameters #5211… while
        #5210 says so (G92.2 turns it off and keeps them, G92.3 turns it back on)."""
        return self.params[P_G92 + axis] if self.params[P_G92_ON] else 0.0

    def work_offset(self) -> tuple[str, list[float]]:
        """The coordinate system in effect (``G54`` … ``G59.3``) and the program zero it
        and G92 make, in machine mm (the tool length offset not included)."""
        cs = int(self.params[P_COORD_SYSTEM])
        return system_name(cs), [self.params[system_offset(cs, i)] + self.g92(i)
                                 for i in range(3)]

    def target(self, w: "Words", k: float, g53: bool = False) -> list[float]:
        """The end of a move in machine mm: G53's axis words as machine coordinates, or
        the program point with the axes given (G90: the value, G91: added) and the
        others where they are."""
        if g53:
            out = list(self.pos)
            for i, axis in enumerate(AXES):
                val = w.take(axis)
                if val is not None:
                    out[i] = val[0] * k
            return out
        if not self.rotation():  # (the common case: axis by axis, from the program zero)
            out, zero = list(self.pos), self.to_machine((0.0, 0.0, 0.0))
            for i, axis in enumerate(AXES):
                val = w.values.pop(axis, None)
                if val is not None:
                    out[i] = val[0] * k + (zero[i] if self.absolute else self.pos[i])
            return out
        prog = self.to_program(self.pos)
        given = [False, False, False]
        for i, axis in enumerate(AXES):
            val = w.take(axis)
            if val is not None:
                given[i] = True
                prog[i] = val[0] * k if self.absolute else prog[i] + val[0] * k
        out = self.to_machine(prog)
        coupled = given[0] or given[1]  # (rotated, X and Y turn together)
        for i in range(3):  # an axis not given stays exactly where it is (no rounding)
            if not given[i] and not (coupled and i < 2):
                out[i] = self.pos[i]
        return out

    # ---- motion ----------------------------------------------------------------------------
    def motion_block(self, w: "Words", src: Source, k: float, col: int) -> Iterator[Block]:
        if w.g53 and (self.motion not in (0, 1)):
            raise GCodeError(GCodeCode.MODAL, "Must use G0 or G1 with G53", column=col)
        if w.g53 and not self.absolute:
            raise GCodeError(GCodeCode.MODAL, "Cannot use G53 incremental", column=col)
        f_on_line = "f" in w.values
        if self.motion in (0, 1):
            if not w.has_axes():
                return
            if w.g53:
                self._refused_in_comp("Cannot use g53 with cutter radius comp", col)
            end = self.target(w, k, w.g53)
            length = math.dist(self.pos, end)
            feed = None if self.motion == 0 else self.feed_rate(length, f_on_line, col)
            kind = "rapid" if self.motion == 0 else "feed"
            if self.comp is not None and self.comp.radius > 0.0:
                self.pos = end
                self.arc_not_allowed = False
                try:
                    yield _Released(self.comp.straight(kind, end, feed, src))
                except GCodeError as exc:
                    raise exc.located("", 0, max(col, 1))
                return
            self.arc_not_allowed = False
            start = self._tool_start()
            self.pos = end
            if math.dist(start, end) > 0:
                yield Line(kind, start, tuple(end), feed, src)
            return
        if self.motion in CYCLES:
            self._refused_in_comp("Cannot use canned cycles with cutter compensation on", col)
            yield from self.canned_cycle(w, src, k, col)
            return
        yield from self.arc(w, src, k, col, f_on_line)

    # ---- canned cycles (LinuxCNC's interp_cycles.cc) --------------------------------------
    def canned_cycle(self, w: "Words", src: Source, k: float, col: int) -> Iterator[Block]:
        """G73, G74, G81–G89 in the active plane: L repeats (G91: each one
        moved by the plane's words), retract to R (G99) or to the level the cycle began
        at (G98), R/Z/P/Q sticky while the cycle mode lasts; the moves run exact-path
        (G61) and the path mode in effect comes back after them."""
        code = self.motion
        first = self.cycle.code != code
        a, b, c = arcs.PLANES[self.plane]
        depth, plane_name = AXES[c], {17: "xy", 18: "xz", 19: "yz"}[self.plane]
        if self.inverse_time:
            raise GCodeError(GCodeCode.FEED, "Cannot use inverse time feed with canned cycles",
                             column=col)
        if self.feed <= 0:
            raise GCodeError(GCodeCode.FEED, "Cannot feed with zero feed rate", column=col)
        if code in (74, 84, 86, 87, 88):  # tapping (G84 right hand, G74 left), boring
            name = f"g{code}" if code in (86, 87, 88) else f"G{code}"
            if self.spindle is None:
                raise GCodeError(GCodeCode.WORD, f"Spindle not turning in {name}", column=col)
            if code in (74, 84) and self.spindle != (code == 74):
                raise GCodeError(GCodeCode.WORD, f"Spindle turning "
                                 f"{'clockwise' if code == 74 else 'counterclockwise'} in "
                                 f"G{code}", column=col)
        r = w.take("r")
        if r is None and first:
            raise GCodeError(GCodeCode.WORD, "R clearance plane unspecified in cycle",
                             column=col)
        r_value = r[0] if r is not None else self.cycle.r
        z = w.take(AXES[c])
        if z is None and first:
            raise GCodeError(GCodeCode.WORD, f"{depth.upper()} value unspecified in "
                             f"{plane_name} plane canned cycle", column=col)
        z_value = z[0] if z is not None else self.cycle.z
        repeats = w.take("l")
        count = 1 if repeats is None else repeats[0]  # (a whole number ≥ 0: read_l's)
        if count == 0:
            raise GCodeError(GCodeCode.WORD, "Cannot do zero repeats of cycle", column=col)
        p = w.take("p")
        dwell = p[0] if p is not None else None if first else self.cycle.p
        if code in (82, 86, 88, 89) and dwell is None:
            raise GCodeError(GCodeCode.WORD, f"Dwell time p word missing with g{code}",
                             column=col)
        q = w.take("q")
        peck = q[0] if q is not None else None if first else self.cycle.q
        if code in (73, 83) and (peck is None or peck <= 0):
            raise GCodeError(GCodeCode.WORD, f"Q word missing with g{code}", column=col)
        ijk = self.cycle.ijk
        if code == 87:  # back boring: I, J, K sticky while G87 lasts
            given = [w.take(n) for n in "ijk"]
            for n, v in zip("IJK", given):
                if v is None and first:
                    raise GCodeError(GCodeCode.WORD, f"{n} word missing with g87",
                                     column=col)
            ijk = tuple(v[0] if v is not None else old for v, old in
                        zip(given, ijk or (0.0, 0.0, 0.0)))
        here = [v / k for v in self.to_program(self.pos)]  # program coordinates
        if self.cycle.initial is None:  # the level the cycle began at (G98 returns there)
            self.cycle.initial = here[c]
        old, current = self.cycle.initial, here[c]
        pa, pb = w.take(AXES[a]), w.take(AXES[b])
        if self.absolute:
            step_a = step_b = 0.0
            top, bottom = r_value, z_value
            at_a = pa[0] if pa is not None else here[a]
            at_b = pb[0] if pb is not None else here[b]
        else:
            step_a = pa[0] if pa is not None else 0.0
            step_b = pb[0] if pb is not None else 0.0
            top = r_value + old
            bottom = top + z_value
            at_a, at_b = here[a], here[b]
        if top < bottom:
            raise GCodeError(GCodeCode.WORD, f"R less than {depth} in cycle in {plane_name} "
                             "plane", column=col)
        self.cycle = CycleWords(code, r_value, z_value, dwell, peck, self.cycle.initial, ijk)
        restore = self.path_mode
        yield PathMode("exact_path", None, src)
        if old < top:  # below R: straight up to it first
            yield from self._cycle_move("rapid", (here[a], here[b], top), k, src)
            old = current = top
        clear = top if self.retract_to_r else old
        delta = G83_RAPID_DELTA_IN * (1.0 if self.inch else INCH)  # program units
        for n in range(int(count)):
            at_a, at_b = at_a + step_a, at_b + step_b
            # (LinuxCNC's CYCLE_MACRO: the first hole from where the tool is, if above
            # R; every other one from the clear level)
            level = current if n == 0 and current > top else clear
            yield from self._cycle_move("rapid", (at_a, at_b, level), k, src)
            if level > top:
                yield from self._cycle_move("rapid", (at_a, at_b, top), k, src)
            if code == 87:  # (I J K: the words of the plane's axes; the normal's, the
                # top of the counterbore: absolute, or from the bottom in G91)
                middle = ijk[c] + (0.0 if self.absolute else bottom)
                yield from self._back_bore((at_a, at_b), (at_a + ijk[a], at_b + ijk[b]),
                                           top, middle, bottom, clear, k, src)
                continue
            yield from self._cycle_body(code, (at_a, at_b), top, bottom, clear, dwell, peck,
                                        delta, k, src)
        yield restore if restore is not None else PathMode("blend", None, src)

    def _cycle_body(self, code: int, at: tuple[float, float], top: float, bottom: float,
                    clear: float, dwell: float | None, peck: float | None, delta: float,
                    k: float, src: Source) -> Iterator[Block]:
        """One hole: what G73/G81/G82/G83/G85/G88/G89 do between R and the bottom."""
        def to(kind: str, level: float) -> Iterator[Block]:
            return self._cycle_move(kind, (at[0], at[1], level), k, src)
        if code in (73, 83):  # pecks of Q: G83 back out to R each time, G73 by delta
            depth = top - peck
            while depth > bottom:
                yield from to("feed", depth)
                if code == 83:
                    yield from to("rapid", top)
                yield from to("rapid", depth + delta)
                depth -= peck
        if code in (74, 84):  # tapping: in at the feed, the spindle reversed, out at it,
            # the overrides off meanwhile (LinuxCNC 2.9: a floating tap, not synchronized)
            ccw, rpm = self.spindle, self.rpm
            yield Overrides(False, src)
            yield from to("feed", bottom)
            yield Spindle(False, ccw, rpm, src)
            yield Spindle(True, not ccw, rpm, src)
            yield Dwell(dwell or 0.0, src)
            yield from to("feed", clear)
            yield Spindle(False, not ccw, rpm, src)
            yield Spindle(True, ccw, rpm, src)
            yield Overrides(True, src)
            return
        yield from to("feed", bottom)
        if code in (82, 86, 88, 89):
            yield Dwell(dwell, src)
        if code == 88:
            yield from self._manual_retract(at, top, clear, k, src)
            return
        if code == 86:  # the spindle stopped for the rapid out, then started again
            yield Spindle(False, self.spindle, self.rpm, src)
            yield from to("rapid", clear)
            yield Spindle(True, self.spindle, self.rpm, src)
            return
        if code == 85:  # out at the feed to R, G89 to the clear level
            yield from to("feed", top)
        yield from to("feed" if code == 89 else "rapid", clear)

    def _manual_retract(self, at: tuple[float, float], top: float, clear: float, k: float,
                        src: Source) -> Iterator[Block]:
        """G88 (LinuxCNC's convert_cycle_g88) at the bottom, after the dwell: the spindle
        stopped, the program stopped for the operator to take the tool out by hand, the
        spindle on again; the program goes on from the clear level over the hole, where
        LinuxCNC's interpreter then places the tool (no move: the operator's)."""
        top_at, clear_at = (tuple(self._cycle_point((at[0], at[1], level), k))
                            for level in (top, clear))
        out = [0.0, 0.0, 0.0]
        out[arcs.PLANES[self.plane][2]] = 1.0  # (the plane's normal)
        yield Spindle(False, self.spindle, self.rpm, src)
        yield Pause(False, src, retract=ManualRetract(top_at, clear_at,
                                                      self.to_machine_vector(out)))
        yield Spindle(True, self.spindle, self.rpm, src)
        self.pos = list(clear_at)

    def _back_bore(self, at: tuple[float, float], off: tuple[float, float], top: float,
                   middle: float, bottom: float, clear: float, k: float, src: Source
                   ) -> Iterator[Block]:
        """G87 (LinuxCNC's convert_cycle_g87): at R, across to the offset point, the
        spindle stopped and oriented (so the L-shaped tool passes the hole), down to the
        bottom, back onto the hole's axis, the spindle on, up to the counterbore's top at
        the feed and back down, oriented again, out by the offset point, back over the hole
        at the clear level, the spindle on.  The orientation turns the way the spindle
        turned (LinuxCNC passes the spindle's direction as the mode)."""
        ccw, rpm = self.spindle, self.rpm
        way = "ccw" if ccw else "cw"

        def to(kind: str, point: tuple[float, float], level: float) -> Iterator[Block]:
            return self._cycle_move(kind, (point[0], point[1], level), k, src)
        yield from to("rapid", off, top)
        yield Spindle(False, ccw, rpm, src)
        yield SpindleOrient(0.0, way, src)
        yield from to("rapid", off, bottom)
        yield from to("rapid", at, bottom)
        yield Spindle(True, ccw, rpm, src)
        yield from to("feed", at, middle)
        yield from to("feed", at, bottom)
        yield Spindle(False, ccw, rpm, src)
        yield SpindleOrient(0.0, way, src)
        yield from to("rapid", off, bottom)
        yield from to("rapid", off, clear)
        yield from to("rapid", at, clear)
        yield Spindle(True, ccw, rpm, src)

    def _cycle_move(self, kind: str, plane_point: tuple[float, float, float], k: float,
                    src: Source) -> Iterator[Block]:
        """A rapid or feed to a point given as (first, second, normal) of the plane in
        program coordinates and units."""
        end = self._cycle_point(plane_point, k)
        start = self._tool_start()
        self.pos = end
        if math.dist(start, end) > 0:
            yield Line(kind, start, tuple(end), None if kind == "rapid" else self.feed / 60.0,
                       src)

    def _cycle_point(self, plane_point: tuple[float, float, float], k: float) -> list[float]:
        """Machine mm of a point given as (first, second, normal) of the plane in program
        coordinates and units."""
        prog = [0.0, 0.0, 0.0]
        for axis, v in zip(arcs.PLANES[self.plane], plane_point):
            prog[axis] = v * k
        return self.to_machine(prog)

    def feed_rate(self, length: float, f_on_line: bool, col: int) -> float:
        gname = "g1" if self.motion == 1 else f"g{self.motion}"
        if self.inverse_time:
            if not f_on_line:
                raise GCodeError(GCodeCode.FEED, f"F word missing with inverse time {gname} move",
                                 column=col)
            if self.feed <= 0:
                raise GCodeError(GCodeCode.FEED,
                                 f"Cannot do {gname} with zero feed rate", column=col)
            return length * self.feed / 60.0 if length > 0 else math.inf
        if self.feed <= 0:
            raise GCodeError(GCodeCode.FEED, f"Cannot do {gname} with zero feed rate", column=col)
        return self.feed / 60.0

    def arc(self, w: "Words", src: Source, k: float, col: int, f_on_line: bool
            ) -> Iterator[Block]:
        a, b, n = arcs.PLANES[self.plane]
        offs = {17: ("i", "j", "k"), 18: ("k", "i", "j"), 19: ("j", "k", "i")}[self.plane]
        bad = w.values.get(offs[2])
        if bad is not None:
            plane = {17: "XY", 18: "XZ", 19: "YZ"}[self.plane]
            raise GCodeError(GCodeCode.ARC,
                             f"{offs[2].upper()} word given for arc in {plane}-plane",
                             column=bad[1])
        r, ia, ib = w.take("r"), w.take(offs[0]), w.take(offs[1])
        if r is None and ia is None and ib is None:
            raise GCodeError(GCodeCode.ARC, "R i j k words all missing for arc", column=col)
        if r is not None and (ia is not None or ib is not None):
            raise GCodeError(GCodeCode.ARC, "Mixed radius-ijk format for arc", column=r[1])
        p = w.take("p")  # no axis words: the end is the start (a full circle with I/J/K)
        turns = 1
        if p is not None:
            if p[0] < 1 or p[0] != int(p[0]):
                raise GCodeError(GCodeCode.ARC, "P word (turns) must be a positive integer",
                                 column=p[1])
            if p[0] > MAX_TURNS:
                raise GCodeError(GCodeCode.ARC, f"P{p[0]:g}: at most {MAX_TURNS} turns in one arc",
                                 column=p[1])
            turns = int(p[0])
        start = list(self.pos)
        end = self.target(w, k)
        cw = self.motion == 2
        sp, ep = self.to_program(start), self.to_program(end)  # (the arc's own frame)
        s2, e2 = (sp[a], sp[b]), (ep[a], ep[b])
        if r is not None:
            if r[0] == 0:
                raise GCodeError(GCodeCode.ARC, "Zero-radius arc", column=r[1])
            try:
                c2 = arcs.center_from_radius(s2, e2, r[0] * k, cw,
                                             arcs.radius_tolerance(self.inch) * k)
            except GCodeError as exc:
                raise exc.located("", 0, r[1])
        else:
            da = ia[0] * k if ia is not None else 0.0
            db = ib[0] * k if ib is not None else 0.0
            c2 = (da, db) if self.arc_absolute else (s2[0] + da, s2[1] + db)
            prog = lambda p2: (p2[0] / k, p2[1] / k)  # noqa: E731
            try:
                arcs.check_radius(prog(s2), prog(c2), prog(e2), self.plane, self.inch)
            except GCodeError as exc:
                raise exc.located("", 0, col)
        sweep = arcs.sweep_angle(s2, c2, e2, cw, turns)
        radius = math.hypot(s2[0] - c2[0], s2[1] - c2[1])
        length = math.hypot(radius * sweep, ep[n] - sp[n])
        feed = self.feed_rate(length, f_on_line, col)
        center_p = [0.0, 0.0, 0.0]
        center_p[a], center_p[b], center_p[n] = c2[0], c2[1], sp[n]
        center = self.to_machine(center_p)
        if n == 2 or not self.rotation():  # (along the normal: the start's, unrounded)
            center[n] = start[n]
        normal_p = [0.0, 0.0, 0.0]
        normal_p[n] = -1.0 if cw else 1.0
        normal = self.to_machine_vector(normal_p)
        if self.arc_not_allowed:
            raise GCodeError(GCodeCode.ARC, "The move just after exiting cutter compensation "
                             "mode must be straight, not an arc", column=col)
        self.pos = end
        if self.comp is not None and self.comp.radius > 0.0:
            try:
                released = self.comp.arc(end, center, turns * (
                    -1 if cw else 1), feed, src, arcs.abs_tolerance(self.inch) * k)
            except GCodeError as exc:
                raise exc.located("", 0, col)
            yield _Released(released)
            return
        yield Arc(tuple(start), tuple(end), tuple(center), tuple(normal), sweep, turns,
                  feed, src)

    # ---- G10, G28, G30, G92 -------------------------------------------------------------------
    def non_modal(self, code: int, col: int, w: "Words", src: Source, k: float
                  ) -> Iterator[Block]:
        if code not in (G_28, G_30, G_53):
            self.kept_changed = True  # (G10, G28.1/G30.1, G92 …: the kept parameters)
        if code == G_10:
            self.g10(w, k, col)
        elif code in (G_28, G_30):
            self._refused_in_comp("Cannot use g28 or g30 with cutter radius comp", col)
            base = P_G28 if code == G_28 else P_G30
            if w.has_axes():
                given = [a for a in AXES if a in w.values]
                mid = self.target(w, k)
                start = self._tool_start()
                if mid != list(start):
                    yield Line("rapid", start, tuple(mid), None, src)
                self.pos = mid
            else:
                given = list(AXES)
            home = list(self.pos)
            for a in given:
                i = AXES.index(a)
                home[i] = self.params[base + i]
            start = self._tool_start()
            if home != list(start):
                yield Line("rapid", start, tuple(home), None, src)
            self.pos = home
        elif code in (G_28_1, G_30_1):
            self._refused_in_comp("Cannot set reference point with cutter compensation in "
                                  "effect", col)
            base = P_G28 if code == G_28_1 else P_G30
            for i in range(3):
                self.params[base + i] = self.pos[i]
        elif code in (G_92, G_52, G_92_1, G_92_2, G_92_3) and self.comp is not None:
            raise GCodeError(GCodeCode.MODAL, "Cannot change axis offsets with cutter radius "
                             "comp", column=col)
        elif code in (G_92, G_52):
            # the axes named get their offset (G92: the current point becomes the value;
            # G52: the value is the offset), the others keep the one in effect
            if not w.has_axes():
                raise GCodeError(GCodeCode.WORD, "All axes missing with G52 or G92",
                                 column=col)
            current = [self.g92(i) for i in range(9)]
            unshifted = [p + current[i] for i, p in enumerate(self.to_program(self.pos))]
            self.params[P_G92:P_G92 + 9] = current
            for i, a in enumerate(AXES):
                v = w.take(a)
                if v is None:
                    continue
                self.params[P_G92 + i] = v[0] * k if code == G_52 else unshifted[i] - v[0] * k
            self.params[P_G92_ON] = 1.0
        elif code == G_92_1:
            for i in range(9):
                self.params[P_G92 + i] = 0.0
            self.params[P_G92_ON] = 0.0
        elif code == G_92_2:  # off, the parameters kept (LinuxCNC)
            self.params[P_G92_ON] = 0.0
        else:  # G92.3: back on, from the parameters
            self.params[P_G92_ON] = 1.0
        return

    def g10(self, w: "Words", k: float, col: int) -> None:
        """G10 L2 (a system's offsets and rotation R), L20 (the current point becomes the
        values in it), L1 (a tool's table entry), L10 and L11 (a tool's offsets so that the
        current point becomes the values, in the current system or in G59.3)."""
        l, p = w.take("l"), w.take("p")
        if l is None:
            raise GCodeError(GCodeCode.WORD, "Line with G10 does not have L2 or L20", column=col)
        if l[0] in (1, 10, 11):
            self.g10_tool(int(l[0]), p, w, k, col)
            return
        if l[0] not in (2, 20):
            raise GCodeError(GCodeCode.WORD, "Line with G10 does not have L2 or L20", column=l[1])
        if p is None or p[0] != int(p[0]) or not 0 <= p[0] <= 9:
            raise GCodeError(GCodeCode.WORD, "P value out of range with G10 L2" if l[0] == 2 else
                             "P value out of range with G10 L20", column=col)
        cs = int(p[0]) or int(self.params[P_COORD_SYSTEM])
        if cs == int(self.params[P_COORD_SYSTEM]):
            self._refused_in_comp("Cannot change the active coordinate system with cutter "
                                  "radius compensation on", col)
        r = w.take("r")
        if r is not None and l[0] == 20:
            raise GCodeError(GCodeCode.WORD, "R not allowed in G10 L20", column=r[1])
        given = {i: v[0] * k for i, a in enumerate(AXES) if (v := w.take(a)) is not None}
        if l[0] == 2:
            for i, v in given.items():
                self.params[system_offset(cs, i)] = v
            if r is not None:
                self.params[system_offset(cs, 9)] = r[0]
            return
        # L20: system cs's offsets such that the machine point reads the values given there
        # (the other axes as they read now there), its rotation and G92 as they are
        prog = self.to_program(self.pos, cs)
        for i, v in given.items():
            prog[i] = v
        zero = [self.params[system_offset(cs, i)] for i in range(3)]
        placed = [m - z for m, z in zip(self.to_machine(prog, cs), zero)]
        moved = set(given)
        if self.rotation(cs) and moved & {0, 1}:
            moved |= {0, 1}  # (rotated, X and Y move together)
        for i in moved:
            self.params[system_offset(cs, i)] = self.pos[i] - placed[i]

    def g10_tool(self, l: int, p, w: "Words", k: float, col: int) -> None:
        """G10 L1, L10, L11: tool P's table entry (LinuxCNC's: a tool must be in the table,
        the words not given keep their values; the offset in effect does not change until
        the next G43)."""
        if p is None or p[0] != int(p[0]) or p[0] <= 0:
            raise GCodeError(GCodeCode.WORD, f"P value out of range with G10 L{l}", column=col)
        number = int(p[0])
        tool = self.tool_entry(number, p[1])
        given = {a: v[0] * k for a in AXES if (v := w.take(a)) is not None}
        r, q = w.take("r"), w.take("q")
        i_word, j_word = w.take("i"), w.take("j")
        if l == 1:
            offsets = given
        else:  # L10: in the current system and G92; L11: in G59.3, no G92
            system, g92 = (9, False) if l == 11 else (None, True)
            prog = self.to_program(self.pos, system, g92)
            for a, v in given.items():
                prog[AXES.index(a)] = v
            bare = self.to_machine(prog, system, g92, tool=False)  # (with no tool offset)
            offsets = {a: self.pos[AXES.index(a)] - bare[AXES.index(a)] for a in given}
        tool = tool.with_offsets(**offsets)
        changes = {}
        if r is not None:
            changes["diameter"] = 2.0 * r[0] * k
        if i_word is not None:
            changes["front_angle"] = i_word[0]
        if j_word is not None:
            changes["back_angle"] = j_word[0]
        if q is not None:
            changes["orientation"] = int(q[0])
        self.tools[number] = dataclasses.replace(tool, **changes)
        self.tools_changed = True

    # ---- O-words ----------------------------------------------------------------------------
    def control(self, items: LineItems, src: Source) -> None:
        ow = items.oword
        label, kw, col = ow.label, ow.keyword, ow.column
        top = self.stack[-1] if self.stack else None
        if kw == "sub":
            self.subs[label] = (self.file, self.text, self.cursor)  # a redefinition wins
            self.skip_to(label, ("endsub",), src, forbid_sub=True)
        elif kw == "endsub" or kw == "return":
            frame = self._pop_to(label, kw, col)
            if kw == "return":
                if ow.args:
                    self.globals["_value"] = ow.args[0]
                    self.globals["_value_returned"] = 1.0
                else:
                    self.globals["_value_returned"] = 0.0
            self.params[1:31] = frame.numbered
            self.locals = frame.named
            self.file, self.text = frame.source
            self.cursor = frame.resume
        elif kw == "call":
            body = self.subs.get(label) or self.find_sub(label, col)
            depth = sum(1 for f in self.stack if f.kind in CALLS)
            if depth >= self.opt.max_call_depth:
                raise GCodeError(GCodeCode.LIMIT, f"Subroutine calls nested deeper than "
                                 f"{self.opt.max_call_depth} (o{label})", column=col, fatal=True)
            if len(ow.args) > 30:
                raise GCodeError(GCodeCode.FLOW,
                                 "More than 30 arguments to a subroutine", column=col)
            self._count_pass(f"the call of o{label}", col)
            self.stack.append(Frame("call", label, self.cursor, numbered=self.params[1:31],
                                    named=self.locals, source=(self.file, self.text)))
            self.params[1:31] = ow.args + [0.0] * (30 - len(ow.args))
            self.locals = {}
            self.globals.pop("_value_returned", None)
            self.globals["_value_returned"] = 0.0
            self.file, self.text, self.cursor = body
        elif kw == "if":
            frame = Frame("if", label)
            self.stack.append(frame)
            if ow.args[0] != 0.0:
                frame.taken = True
            else:
                self.skip_branch(frame, src)
        elif kw in ("elseif", "else"):
            if top is None or top.kind != "if" or top.label != label:
                raise GCodeError(GCodeCode.FLOW, f"o{label} {kw} without a matching if", column=col,
                                 fatal=True)
            if top.taken:
                self.skip_to(label, ("endif",), src)
                self.stack.pop()
            elif kw == "else" or ow.args[0] != 0.0:
                top.taken = True
            else:
                self.skip_branch(top, src)
        elif kw == "endif":
            self._expect(top, "if", label, kw, col)
            self.stack.pop()
        elif kw == "while":
            self.while_(ow, top, src)
        elif kw == "do":
            self.stack.append(Frame("do", label, self.cursor))
        elif kw == "repeat":
            if ow.args[0] >= 1:
                self.stack.append(Frame("repeat", label, self.cursor, count=ow.args[0]))
            else:
                self.skip_to(label, ("endrepeat",), src)
        elif kw == "endwhile":
            self._expect(top, "while", label, kw, col)
            self.cursor = top.resume  # back to the while line, which tests again
        elif kw == "endrepeat":
            self._expect(top, "repeat", label, kw, col)
            self._repeat_again(top, col)
        elif kw in ("break", "continue"):
            self.break_continue(kw, label, col, src)
        # kw "program" (a bare O1000: a Fanuc program's number, or where a subprogram
        # begins when reached in the flow): nothing to do

    # ---- Fanuc-style subprograms: O1000 … M99, called by M98 P1000 L2 ------------------
    def m98(self, p, l, col: int) -> None:
        """Call subprogram O<P> ``L`` times (default once).  As in LinuxCNC it shares the
        caller's parameters (no #1–#30 of its own) and is found by its bare ``O<P>`` line."""
        if p is None:
            raise GCodeError(GCodeCode.WORD, "Found 'm98' code with no P-word", column=col)
        if p[0] != int(p[0]) or p[0] < 0:
            raise GCodeError(GCodeCode.WORD, "M98 P must be a program number", column=p[1])
        count = 1 if l is None else l[0]
        if count != int(count) or count < 1:
            raise GCodeError(GCodeCode.WORD, "M98 L must be a count of 1 or more",
                             column=l[1])
        number = str(int(p[0]))
        start = self._fanuc_program(number, col)
        depth = sum(1 for f in self.stack if f.kind in CALLS)
        if depth >= self.opt.max_call_depth:
            raise GCodeError(GCodeCode.LIMIT, f"Subroutine calls nested deeper than "
                             f"{self.opt.max_call_depth} (M98 P{number})", column=col,
                             fatal=True)
        self._count_pass(f"M98 P{number}", col)
        self.stack.append(Frame("m98", number, self.cursor, count=count,
                                source=(self.file, self.text), start=start))
        self.cursor = start

    def m99(self, col: int) -> bool:
        """Return from the innermost M98 subprogram (again from its start while its L
        lasts); True where there is none: M99 in the main program ends it."""
        while self.stack and self.stack[-1].kind not in CALLS:
            self.stack.pop()  # (loops and ifs left open inside the subprogram)
        if not self.stack:
            return True
        frame = self.stack[-1]
        if frame.kind == "call":
            raise GCodeError(GCodeCode.FLOW, f"M99 inside o{frame.label} sub: an O-word "
                             "subroutine returns with endsub or return", column=col)
        frame.count -= 1
        if frame.count >= 1:
            self._count_pass(f"M98 P{frame.label}", col)
            self.cursor = frame.start
            return False
        self.stack.pop()
        self.file, self.text = frame.source
        self.cursor = frame.resume
        return False

    def _fanuc_program(self, number: str, col: int) -> tuple[int, int]:
        """Where the body of ``O<number>`` starts (after its line) in this file."""
        key = f"O{number}"
        if key in self.subs:
            return self.subs[key][2]
        digits = r"0*" + re.escape(number) if number != "0" else r"0+"
        found = search(self.text, re.compile(r"^[ \t]*(?:n[ \t]*\d+[ \t]*)?o[ \t]*" + digits
                                             + r"[ \t]*(?:\r?$|[(;]|(sub\b))", re.I | re.M),
                       (0, 1))
        if found is not None and found.match.group(1):
            raise GCodeError(GCodeCode.FLOW, "'O.... sub' subroutine must be called with "
                             "'O.... call'", column=col)
        if found is None:
            raise GCodeError(GCodeCode.FLOW, f"EOF in file:{self.file} seeking o-word: "
                             f"o<{number}> (no O{number} line: M98 P{number} calls it)",
                             column=col)
        self.subs[key] = (self.file, self.text, found.after)
        return found.after

    def while_(self, ow, top: Frame | None, src: Source) -> None:
        label, col = ow.label, ow.column
        true = ow.args[0] != 0.0
        if top is not None and top.label == label and top.kind == "do":
            if true:
                if top.iterations == 0:  # (the first time its closing while is read)
                    self._refuse_endless(label, src, top.resume, self.line_start[0], col)
                self._iterate(top, col)
                self.cursor = top.resume
            else:
                self.stack.pop()
            return
        if top is not None and top.label == label and top.kind == "while":
            if true:
                self._iterate(top, col)
            else:
                self.stack.pop()
                self.skip_to(label, ("endwhile",), src)
            return
        if true:
            end = search(self.text, re.compile(r"^[ \t]*(?:n[ \t]*\d+[ \t]*)?o[ \t]*"
                                               + re.escape(label) + r"[ \t]*endwhile\b",
                                               re.I | re.M), self.cursor)
            if end is not None:
                self._refuse_endless(label, src, self.cursor, end.offset, col)
            self.stack.append(Frame("while", label, self.line_start))
        else:
            self.skip_to(label, ("endwhile",), src)

    _CONSTANT_TRUE = re.compile(r"while\s*\[\s*([-+]?(?:\d+\.?\d*|\.\d+))\s*\]\s*(?:[(;].*)?$",
                                re.I)
    _WAY_OUT = re.compile(r"\b(?:break|return|endsub|call)\b|\bm[ \t]*0*(?:2|30|99)(?!\d)"
                          r"|\([ \t]*abort", re.I)  # (within a line: gcode.text.search)

    def _refuse_endless(self, label: str, src: Source, body: tuple[int, int], end: int,
                        col: int) -> None:
        """A loop whose condition (on ``src``'s line) is a constant that is not 0 and whose
        body (from the cursor ``body`` to the offset ``end``) has no way out — no break,
        return, call, M2, M30, M99 or ABORT — never ends, whatever it does: refused at
        once (LinuxCNC would run until it is stopped)."""
        m = self._CONSTANT_TRUE.search(src.text.strip())
        if m is None or float(m.group(1)) == 0.0 or search(self.text, self._WAY_OUT, body, end):
            return
        raise GCodeError(GCodeCode.LIMIT, f"Loop o{label} never ends: its condition is "
                         "always true and nothing in it leaves it (no break, return, call, "
                         "M2, M30, M99 or ABORT)", column=col, fatal=True)

    def break_continue(self, kw: str, label: str, col: int, src: Source) -> None:
        while self.stack and not (self.stack[-1].label == label
                                  and self.stack[-1].kind in ("while", "do", "repeat")):
            if self.stack[-1].kind in CALLS:
                break
            self.stack.pop()
        if not self.stack or self.stack[-1].label != label or \
                self.stack[-1].kind in CALLS:
            raise GCodeError(GCodeCode.FLOW, f"o{label} {kw} outside a loop o{label}", column=col,
                             fatal=True)
        loop = self.stack[-1]
        if kw == "break":
            self.stack.pop()
            self.skip_to(label, {"while": ("endwhile",), "do": ("while",),
                                 "repeat": ("endrepeat",)}[loop.kind], src)
        elif loop.kind == "while":
            self.cursor = loop.resume
        elif loop.kind == "repeat":
            if not self._repeat_again(loop, col):
                self.skip_to(label, ("endrepeat",), src)
        else:  # do: go to its closing while, which tests
            self.skip_to(label, ("while",), src, land_on=True)

    def _expect(self, top: Frame | None, kind: str, label: str, kw: str, col: int) -> None:
        if top is None or top.kind != kind or top.label != label:
            raise GCodeError(GCodeCode.FLOW, f"o{label} {kw} without a matching {kind}", column=col,
                             fatal=True)

    def _repeat_again(self, loop: Frame, col: int) -> bool:
        """Count a pass of a repeat loop: back to its body, or out (popped) when done."""
        self._iterate(loop, col)
        loop.count -= 1
        if loop.count >= 1:
            self.cursor = loop.resume
            return True
        self.stack.pop()
        return False

    def _iterate(self, loop: Frame, col: int) -> None:
        loop.iterations += 1
        if loop.iterations >= self.opt.max_loop_iterations:
            raise GCodeError(GCodeCode.LIMIT, f"Loop o{loop.label} stopped after "
                             f"{self.opt.max_loop_iterations} iterations", column=col,
                             fatal=True)
        if loop.kind in ("while", "do"):
            self._never_ends(loop, col)
        self._count_pass(f"loop o{loop.label}", col)

    def _never_ends(self, loop: Frame, col: int) -> None:
        """A loop whose pass changed nothing — no parameter, position or mode — comes
        back to the same state with its condition still true: the interpreter being
        deterministic, it would never end (``o1 while [1]``). Compared between passes
        2^k and 2^k + 1, so a loop that stalls later is found within twice its passes."""
        n = loop.iterations
        if (n - 1) & (n - 2) == 0 and loop.seen is not None:  # the pass after a kept one
            if loop.seen == self._state():
                raise GCodeError(GCodeCode.LIMIT, f"Loop o{loop.label} never ends: a pass "
                                 "changes nothing (no parameter, position or mode) and its "
                                 "condition stays true", column=col, fatal=True)
        if n & (n - 1) == 0:  # a power of two: keep this pass's state
            loop.seen = self._state()

    def _state(self) -> str:
        """All the interpreter's state but the text, the counts and the errors found."""
        skip = ("text", "opt", "passes", "errors", "stack", "line_start", "subs")
        state = [(k, v) for k, v in sorted(vars(self).items()) if k not in skip]
        state.append(("subs", sorted((k, v[0], v[2]) for k, v in self.subs.items())))
        frames = [(f.kind, f.label, f.resume, f.count, f.taken, f.numbered, f.named)
                  for f in self.stack]
        return repr((state, frames))

    def _count_pass(self, what: str, col: int) -> None:
        self.passes += 1
        if self.passes >= self.opt.max_loop_iterations:
            raise GCodeError(GCodeCode.LIMIT, f"The program stopped at {what}: "
                             f"{self.opt.max_loop_iterations} loop passes and subroutine "
                             "calls in all (nested loops or recursion that does not end?)",
                             column=col, fatal=True)

    def _pop_to(self, label: str, kw: str, col: int) -> Frame:
        """Leave the innermost call (LinuxCNC does not check a return's label)."""
        while self.stack and self.stack[-1].kind not in CALLS:
            self.stack.pop()
        if not self.stack or self.stack[-1].kind == "m98":
            raise GCodeError(GCodeCode.FLOW, f"o{label} {kw} outside a subroutine" + (
                " (in an M98 subprogram: M99 returns from it)" if self.stack else ""),
                column=col, fatal=True)
        return self.stack.pop()

    def skip_branch(self, frame: Frame, src: Source) -> None:
        """After a false if/elseif: go to its next elseif, else or endif, which then runs."""
        self.skip_to(frame.label, ("elseif", "else", "endif"), src, land_on=True)

    def skip_to(self, label: str, keywords: tuple[str, ...], src: Source,
                forbid_sub: bool = False, land_on: bool = False) -> str:
        """Move past (or, with ``land_on``, onto) the next line ``o<label> <keyword>``."""
        while True:
            here = self.cursor
            nxt = self.next_line()
            if nxt is None:
                raise GCodeError(GCodeCode.FLOW, f"o{label}: no matching {' or '.join(keywords)}",
                                 src.line, 1, fatal=True)
            found = oword_of(nxt[1])
            if found is None:
                continue
            if forbid_sub and found[1] == "sub":
                raise GCodeError(GCodeCode.FLOW, "Nested subroutine definition", nxt[0], 1,
                                 fatal=True)
            if found[0] == label and found[1] in keywords:
                if land_on:
                    self.cursor = here
                return found[1]

    def find_sub(self, label: str, col: int) -> tuple[str, ProgramText, tuple[int, int]]:
        """A subroutine defined later in the file, or else in a file of its own, as
        LinuxCNC searches ``name.ngc``: its ``sub`` line found from the start."""
        found = self._sub_in(self.file, self.text, label)
        if found is None and label.startswith("<") and self.opt.subroutine_file is not None:
            try:
                got = self.opt.subroutine_file(label[1:-1])
            except (OSError, ValueError) as exc:  # (a file there that cannot be read)
                raise GCodeError(GCodeCode.FLOW, str(exc), column=col) from None
            if got is not None:
                found = self._sub_in(got[0], as_text(got[1]), label)
                if found is None:
                    raise GCodeError(GCodeCode.FLOW, f"{got[0]} does not define o{label} sub",
                                     column=col)
        if found is None and self.opt.subroutine_file is None:
            raise unsupported(f"subroutines from separate files (o{label} is not defined in "
                              "this program)", col)
        if found is None:
            where = (f"; no {label[1:-1]}.ngc in the program's folder or on "
                     "machine.subroutine_path" if label.startswith("<") else "")
            raise GCodeError(GCodeCode.FLOW, f"EOF in file:{self.file} seeking o-word: "
                             f"o{label}{where}", column=col)
        self.subs[label] = found
        return found

    @staticmethod
    def _sub_in(file: str, text: ProgramText, label: str
                ) -> Optional[tuple[str, ProgramText, tuple[int, int]]]:
        pattern = re.compile(r"^[ \t]*(?:n[ \t]*\d+[ \t]*)?o[ \t]*" + re.escape(label) +
                             r"[ \t]*sub\b", re.I | re.M)
        found = search(text, pattern, (0, 1))
        return None if found is None else (file, text, found.after)


@dataclass
class _Released:
    """Blocks cutter compensation lets out (a move it held, and what it held behind it):
    they are out already, in order, and pass the comp by."""
    blocks: list


class Words:
    """The words of one line, grouped; each use takes its word so leftovers are errors."""

    def __init__(self) -> None:
        self.groups: dict[int, tuple[int, int]] = {}
        self.mgroups: dict[int, tuple[int, int]] = {}
        self.values: dict[str, tuple[float, int]] = {}
        self.g53 = False

    def take(self, letter: str) -> tuple[float, int] | None:
        return self.values.pop(letter, None)

    def has_axes(self) -> bool:
        return any(a in self.values for a in AXES)

    def first_axis_column(self) -> int:
        return min(self.values[a][1] for a in AXES if a in self.values)

    def leftovers(self) -> None:
        for letter in ("f", "s", "t"):
            self.values.pop(letter, None)
        for letter, (_, col) in sorted(self.values.items(), key=lambda kv: kv[1][1]):
            what = {"i": "I word with no G2 or G3 code that uses it",
                    "j": "J word with no G2 or G3 code that uses it",
                    "k": "K word with no G2 or G3 code that uses it",
                    "d": "D word with no g code that uses it",
                    "h": "H word with no G43 code that uses it"}.get(
                letter, f"{letter.upper()} word with no g code that uses it")
            raise GCodeError(GCodeCode.WORD, what, column=col)
