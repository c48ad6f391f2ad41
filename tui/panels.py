"""The main screen's panels: program source, DRO, health, jog.  Each is a ``Static``
whose text is what an operator reads (and what the tests read)."""
from __future__ import annotations

import math

import numpy as np
from rich.text import Text
from textual.widgets import Static

from protocol.messages import Status

AXES = ("x", "y", "z")
# each state a word and a colour of its own, readable at any size (the DRO's first row
# and the header): the ones that stop the machine in red, a held or jogging machine in
# colours no running machine shows
STATE_STYLES = {"idle": "bold", "auto": "bold black on green",
                "hold": "bold black on yellow", "manual": "bold black on cyan",
                "homing": "bold black on magenta", "estop": "bold white on red",
                "fault": "bold white on red"}
JOG_STEPS = (0.01, 0.1, 1.0, 10.0)  # mm, incremental jog
JOG_SPEEDS = (1.0, 5.0, 20.0, 50.0)  # mm/s (capped at the machine's limit)


class SourceView(Static):
    """The program around the current line, that line highlighted; progress above."""

    WINDOW = 9

    def __init__(self, **kw) -> None:
        super().__init__("no program: o opens one", **kw)
        self.name_ = ""
        self.lines: list[str] = []
        self.current = 0
        self.bound: float | None = None  # s: the cycle time is at least this (the load's)
        self.outcome: str | None = None  # how the job ended (its report), once it has
        self.problem: tuple[int, str] | None = None  # (line, message): the program's error
        self.checked = ""  # what the check at open said of a good program

    def set_program(self, name: str, text: str) -> None:
        self.name_, self.lines, self.current = name, text.splitlines(), 0
        self.problem, self.checked = None, "checking ..."
        self.started()
        self.show(0)

    def checked_as(self, problem: tuple[int, str] | None, note: str = "") -> None:
        """The machine's check of the program at open: its error, marked at its line (and
        shown around it), or what it said of a good one."""
        self.problem, self.checked = problem, note
        self.show(problem[0] if problem and problem[0] else self.current)

    def started(self) -> None:
        """A new run of the program: nothing known of its time or its end yet."""
        self.bound = self.outcome = None

    def show(self, line: int, elapsed: float | None = None, ahead: float | None = None,
             final: bool = False) -> None:
        """``ahead``: path time left of what the executor knows; the remaining time once
        ``final`` (the whole program is known), else at least the larger of that and what
        the load's bound leaves — said as a bound.  Once the job has ended, its outcome."""
        self.current = line
        if not self.lines:
            return
        out = Text()
        done = self.outcome == "completed"
        share = " (100 %)" if done else f" ({100 * line / len(self.lines):.0f} %)" if line \
            else ""
        if self.outcome is not None:
            timing = f"  {self.outcome}" + ("" if elapsed is None else f" at {elapsed:.1f} s")
        elif elapsed is None:
            timing = ""
        elif final:
            timing = f"  elapsed {elapsed:.1f} s, remaining {ahead:.1f} s"
        else:
            least = max(ahead, (self.bound or 0.0) - elapsed)
            timing = f"  elapsed {elapsed:.1f} s, remaining at least {least:.1f} s (still " \
                "planning)"
        if elapsed is None and not timing and self.checked and self.problem is None:
            timing = f"  {self.checked}"
        out.append(f"{self.name_}: line {line} of {len(self.lines)}{share}{timing}\n",
                   "bold")
        bad = self.problem[0] if self.problem else None
        if self.problem is not None:
            out.append(f"ERROR {self.problem[1]}\n", "bold white on red")
        lo = max(0, min(line - 1 - self.WINDOW // 2, len(self.lines) - self.WINDOW))
        for i in range(lo, min(len(self.lines), lo + self.WINDOW)):
            mark, wrong = i + 1 == line, i + 1 == bad
            out.append(f"{'!' if wrong else '>' if mark else ' '}{i + 1:5d}  {self.lines[i]}\n",
                       "bold white on red" if wrong else "reverse bold" if mark else "")
        self.update(out)


COLUMN = 10  # characters per axis column: the DRO fits 36 columns (an 80-column screen)


def _row(name: str, values, fmt: str) -> str:
    return f"{name:<5}" + "".join(f"{_number(fmt, v):>{COLUMN}}" for v in values)


def _number(fmt: str, v: float) -> str:
    """``v`` formatted, a value that rounds to zero without its sign ("-0.000")."""
    text = fmt.format(v)
    return fmt.format(0.0) if float(text) == 0 else text


def _s(seconds: float) -> str:
    """A time in the DRO's width: tenths below 100 s, whole seconds above."""
    return f"{seconds:.1f}" if seconds < 100 else f"{seconds:.0f}"


class Dro(Static):
    """Machine and work position per axis (the work row named by its system: G54 …, the
    program zero the interpreter says), speed, feed, v, a, j, snap, state, buffer; an
    axis not homed yet says so in its column's head."""

    def __init__(self, **kw) -> None:
        super().__init__("DRO: waiting for telemetry", **kw)
        self.work_origin = np.zeros(3)
        self.system = "G54"
        self.single_block = False  # the next start runs one line at a time

    def show(self, s: Status | None, connected: bool) -> None:
        if s is None:
            self.update("DRO: no telemetry yet" if connected else "DRO: DISCONNECTED")
            return
        pos = np.asarray(s.position, float)
        speed = math.sqrt(sum(v * v for v in s.velocity))
        out = Text("STATE")
        out.append(f" {s.state.upper()} ", STATE_STYLES.get(s.state, "bold reverse"))
        out.append(f" line {s.line:<6} M1 {'stop' if s.optional_stop else 'skip'}")
        if self.single_block:
            out.append(" SB", "bold black on yellow")
        if not connected:
            out.append(" DISCONNECTED", "bold white on red")
        so_far = "" if s.duration_final else "+"
        lines = [f"feed {s.feed * 100:3.0f}% G0 {s.rapid_override * 100:3.0f}% sp "
                 f"{s.spindle_override * 100:3.0f}% buf {s.frames_in_flight}",
                 None,
                 _row("mach", pos, "{:9.3f}"),
                 _row(self.system, pos - self.work_origin, "{:9.3f}"),
                 _row("v", s.velocity, "{:9.2f}"), _row("a", s.acceleration, "{:9.1f}"),
                 _row("j", s.jerk, "{:9.0f}"), _row("snap", s.snap, "{:9.0f}"),
                 f"v {speed:6.2f} rate {s.rate * 100:5.1f}% t {_s(s.t)}/{_s(s.duration)}"
                 f"{so_far} s"]
        out.append("\n" + lines[0] + "\n" + f"{'':<5}")
        for a, homed in zip(AXES, s.homed):  # (unhomed: its coordinates mean nothing yet)
            out.append(f"{a.upper():>{COLUMN}}" if homed else f"{a.upper() + ' unhomed':>{COLUMN}}",
                       "" if homed else "bold black on yellow")
        out.append("\n" + "\n".join(lines[2:]))
        self.update(out)


class Health(Static):
    """Each process's liveliness and the bus endpoint; a process lost and started again
    says so until the UI closes (a loss is over in a second: easy to miss)."""

    def show(self, endpoint: str, alive: dict[str, bool], source: str,
             losses: dict[str, int] | None = None) -> None:
        """Every process, one a line; on a short screen (``compact``, set by the app's
        layout) one line while all are alive and none was lost, else the ones that are
        or were."""
        out = Text(f"{source} {endpoint}\n", "bold", no_wrap=True, overflow="ellipsis")
        losses = losses or {}
        rows = [(p, ok, losses.get(p, 0)) for p, ok in alive.items()]
        if self.has_class("compact"):
            down = [p for p, ok, _ in rows if not ok]
            before = [f"{p} {lost}x" for p, ok, lost in rows if ok and lost]
            if down:
                out.append(f"○ LOST: {', '.join(down)}", "bold red")
            else:
                out.append(f"● all {len(rows)} processes alive", "green")
            if before:
                out.append(f"  (lost before: {', '.join(before)})", "yellow")
            self.update(out)
            return
        for p, ok, lost in rows:
            note = f" (lost {lost}x)" if lost else ""
            out.append(f"{'●' if ok else '○'} {p:<13}{'alive' if ok else 'LOST'}{note}\n",
                       "bold red" if not ok else "yellow" if lost else "green")
        self.update(out)


class JogPanel(Static):
    """The jog mode (continuous while a key is held, or increments), the step and what
    is held."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.incremental = False
        self.step_index = 2
        self.speed_index = 2  # the machine's jog_velocity by default (20 mm/s)
        self.held: dict[str, int] = {}

    @property
    def step(self) -> float:
        return JOG_STEPS[self.step_index]

    @property
    def speed(self) -> float:
        return JOG_SPEEDS[self.speed_index]

    def show(self) -> None:
        mode = f"increment {self.step:g} mm" if self.incremental else f"continuous (hold; a tap steps {self.step:g} mm)"
        held = ", ".join(f"{a.upper()}{'+' if d > 0 else '-'}" for a, d in self.held.items())
        self.update(f"JOG {mode} at {self.speed:g} mm/s  held: {held or 'none'}\n"
                    "←→ X  ↑↓ Y  PgUp/PgDn Z  i mode  [ ] step  , . speed  g to")
