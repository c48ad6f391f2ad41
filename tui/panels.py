"""The main screen's panels: program source, DRO, health, jog.  Each is a ``Static``
whose text is what an operator reads (and what the tests read)."""
from __future__ import annotations

import math

import numpy as np
from rich.text import Text
from textual.widgets import Static

from protocol.messages import Status

AXES = ("x", "y", "z")
JOG_STEPS = (0.01, 0.1, 1.0, 10.0)  # mm, incremental jog


class SourceView(Static):
    """The program around the current line, that line highlighted; progress above."""

    WINDOW = 9

    def __init__(self, **kw) -> None:
        super().__init__("no program: o opens one", **kw)
        self.name_ = ""
        self.lines: list[str] = []
        self.current = 0

    def set_program(self, name: str, text: str) -> None:
        self.name_, self.lines, self.current = name, text.splitlines(), 0
        self.show(0)

    def show(self, line: int, elapsed: float | None = None, ahead: float | None = None,
             final: bool = False) -> None:
        """``ahead``: path time left of what the executor knows; the remaining time once
        ``final`` (the whole program is known), else only how far it is planned."""
        self.current = line
        if not self.lines:
            return
        out = Text()
        share = f" ({100 * line / len(self.lines):.0f} %)" if line else ""
        timing = "" if elapsed is None else f"  elapsed {elapsed:.1f} s, " + (
            f"remaining {ahead:.1f} s" if final else f"planned {ahead:.1f} s ahead")
        out.append(f"{self.name_}: line {line} of {len(self.lines)}{share}{timing}\n",
                   "bold")
        lo = max(0, min(line - 1 - self.WINDOW // 2, len(self.lines) - self.WINDOW))
        for i in range(lo, min(len(self.lines), lo + self.WINDOW)):
            mark = i + 1 == line
            out.append(f"{'>' if mark else ' '}{i + 1:5d}  {self.lines[i]}\n",
                       "reverse bold" if mark else "")
        self.update(out)


def _row(name: str, values, fmt: str) -> str:
    return f"{name:<6}" + "".join(f"{_number(fmt, v):>12}" for v in values)


def _number(fmt: str, v: float) -> str:
    """``v`` formatted, a value that rounds to zero without its sign ("-0.000")."""
    text = fmt.format(v)
    return fmt.format(0.0) if float(text) == 0 else text


class Dro(Static):
    """Machine and work position per axis, speed, feed, v, a, j, snap, state, buffer."""

    def __init__(self, **kw) -> None:
        super().__init__("DRO: waiting for telemetry", **kw)
        self.work_origin = np.zeros(3)

    def show(self, s: Status | None, connected: bool) -> None:
        if s is None:
            self.update("DRO: no telemetry yet" if connected else "DRO: DISCONNECTED")
            return
        pos = np.asarray(s.position, float)
        speed = math.sqrt(sum(v * v for v in s.velocity))
        lines = [f"STATE {s.state.upper():<7} line {s.line:<5} feed {s.feed * 100:3.0f} %"
                 f"  rate {s.rate * 100:5.1f} %  buffer {s.frames_in_flight}",
                 f"{'':<6}" + "".join(f"{a.upper():>12}" for a in AXES),
                 _row("mach", pos, "{:10.4f}"),
                 _row("work", pos - self.work_origin, "{:10.4f}"),
                 _row("v", s.velocity, "{:10.3f}"), _row("a", s.acceleration, "{:10.1f}"),
                 _row("j", s.jerk, "{:10.0f}"), _row("snap", s.snap, "{:10.0f}"),
                 f"speed {speed:9.3f} mm/s   t {s.t:8.3f} / {s.duration:8.3f} s"]
        if not connected:
            lines[0] += "   DISCONNECTED"
        self.update("\n".join(lines))


class Health(Static):
    """Each process's liveliness and the bus endpoint; a process lost and started again
    says so until the UI closes (a loss is over in a second: easy to miss)."""

    def show(self, endpoint: str, alive: dict[str, bool], source: str,
             losses: dict[str, int] | None = None) -> None:
        out = Text(f"{source} {endpoint}\n", "bold")
        for p, ok in alive.items():
            lost = (losses or {}).get(p, 0)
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
        self.held: dict[str, int] = {}

    @property
    def step(self) -> float:
        return JOG_STEPS[self.step_index]

    def show(self) -> None:
        mode = f"increment {self.step:g} mm" if self.incremental else f"continuous (hold; a tap steps {self.step:g} mm)"
        held = ", ".join(f"{a.upper()}{'+' if d > 0 else '-'}" for a, d in self.held.items())
        self.update(f"JOG {mode}   held: {held or 'none'}\n"
                    "←/→ X  ↑/↓ Y  PgUp/PgDn Z   i mode   [ ] step")
