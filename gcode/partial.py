"""Running part of a program, as LinuxCNC's operator does (pure: blocks in, blocks out).

- **Run from line** (:func:`from_line`): the program is interpreted from its start — so
  every modal state, parameter, offset and the position are what they would be — but
  nothing before line N moves or waits; the state that reaches the machine only through
  blocks is replayed (the last path mode, profile choice, tool, coolant and spindle),
  then a **safe approach** from where the machine stands to where the program is just
  before line N: up to the higher of the two Z, across at that height, down — all rapids
  — and the program goes on from line N.  (LinuxCNC 2.9 moves straight to line N's end
  with line N's own motion; the approach here never drags the tool through the part.)
- **The operator's retract** (:func:`operator_retract`): at G88's stop for a manual
  retract, what a run with nobody at the machine does instead (``snapcnc plan``, ``check
  --time``, an unattended ``snapcnc run``): the tool straight out of the hole to the
  level the program goes on from, a rapid.
- **Single block** (:func:`single_blocks`): a pause after every line that moves (the
  machine stops at rest at its end, in HOLD until resume), as cycle-start-per-line.
"""
from __future__ import annotations

from typing import Iterable, Iterator

from gcode.blocks import (MOTION, Block, Coolant, End, Line, Overrides, PathMode, Pause,
                          ProfileChoice, Source, Spindle, SpindleOrient, ToolChange, Vec)
from gcode.errors import GCodeCode, GCodeError

REPLAYED = (PathMode, ProfileChoice, ToolChange, Coolant, Spindle, Overrides)


def from_line(blocks: Iterable[Block], line: int, here: Vec) -> Iterator[Block]:
    """The blocks of a run from ``line``, the machine standing at ``here``."""
    at = tuple(here)
    state: dict[type, Block] = {}
    blocks = iter(blocks)
    for b in blocks:
        if b.src.line >= line:
            break
        if isinstance(b, End):
            raise GCodeError(GCodeCode.FLOW, f"run from line {line}: the program ends at line "
                             f"{b.src.line}, before it", line=line, file=b.src.file)
        if isinstance(b, MOTION):
            at = b.end
        elif isinstance(b, SpindleOrient):  # (the spindle's last state too: stopped)
            state[Spindle] = b
        elif isinstance(b, REPLAYED):
            state[type(b)] = b
    else:
        return  # (nothing from there on: a program without an end, all before the line)
    src = Source(b.src.file, b.src.line, f"(approach to line {line})")
    for kind in REPLAYED[1:]:  # (the spindle last: it starts once the rest is set)
        if kind in state:
            yield state[kind]
    yield PathMode("exact_stop", None, src)  # (each rapid to rest: no corner cut)
    for a, z in _approach(tuple(here), at):
        yield Line("rapid", a, z, None, src)
    yield state.get(PathMode, PathMode("blend", None, src))  # the program's again
    yield b
    yield from blocks


def _approach(here: Vec, to: Vec) -> list[tuple[Vec, Vec]]:
    """Up to the higher Z, across, down: the rapids from ``here`` to ``to``."""
    top = max(here[2], to[2])
    points = [here, (here[0], here[1], top), (to[0], to[1], top), to]
    return [(a, b) for a, b in zip(points, points[1:]) if a != b]


def single_blocks(blocks: Iterable[Block]) -> Iterator[Block]:
    """The blocks with a pause after each line that moves (its last block)."""
    moved: Source | None = None
    for b in blocks:
        if moved is not None and b.src.line != moved.line:
            yield Pause(False, moved, single_block=True)
            moved = None
        yield b
        if isinstance(b, MOTION):
            moved = b.src
    if moved is not None:
        yield Pause(False, moved, single_block=True)


def operator_retract(stop: Pause, here: Vec) -> Line:
    """The rapid that stands in for the operator at G88's stop (``stop.retract``): from
    ``here`` (the bottom of the hole) straight out to where the program goes on."""
    src = Source(stop.src.file, stop.src.line, "(the operator's retract, G88)")
    return Line("rapid", tuple(float(v) for v in here), stop.retract.clear, None, src)
