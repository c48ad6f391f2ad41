"""Running part of a program (pure): run from line replays the state and approaches
safely; single block pauses after each line that moves."""
from __future__ import annotations

import pytest

from gcode.blocks import Line, Pause, Spindle
from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from gcode.partial import from_line, single_blocks

PROGRAM = ("G21 G90 G64 P0.05\nM3 S1000\nG0 X10 Y10 Z5\nG1 Z-1 F600\nG1 X20\n"
           "G1 Y20\nG0 Z5\nM2\n")


def _blocks(text, here=(0.0, 0.0, 20.0)):
    return Interpreter(text, Options(origin=here)).blocks()


def test_run_from_line_replays_the_modes_and_approaches_over_the_part():
    out = list(from_line(_blocks(PROGRAM), 6, (0.0, 0.0, 20.0)))
    kinds = [type(b).__name__ for b in out]
    assert kinds[:5] == ["Spindle", "PathMode", "Line", "Line", "PathMode"]
    assert out[0] == Spindle(True, False, 1000.0, out[0].src)
    assert out[1].mode == "exact_stop"  # the approach: each rapid to rest
    assert out[4].mode == "blend" and out[4].tolerance == 0.05  # the program's G64 P0.05
    approach = [b for b in out if isinstance(b, Line) and "approach" in b.src.text]
    assert [(b.start, b.end) for b in approach] == [
        ((0.0, 0.0, 20.0), (20.0, 10.0, 20.0)), ((20.0, 10.0, 20.0), (20.0, 10.0, -1.0))]
    assert all(b.kind == "rapid" and b.src.line == 6 for b in approach)
    rest = out[5:]
    assert rest[0].src.line == 6 and rest[0].start == (20.0, 10.0, -1.0)
    assert rest[0].end == (20.0, 20.0, -1.0)


def test_run_from_line_below_the_part_goes_up_first_and_past_the_end_is_an_error():
    out = list(from_line(_blocks(PROGRAM, (50.0, 50.0, -3.0)), 7, (50.0, 50.0, -3.0)))
    approach = [(b.start, b.end) for b in out if isinstance(b, Line)
                and "approach" in b.src.text]
    assert approach == [((50.0, 50.0, -3.0), (50.0, 50.0, -1.0)),
                        ((50.0, 50.0, -1.0), (20.0, 20.0, -1.0))]
    with pytest.raises(GCodeError, match="ends at line 8"):
        list(from_line(_blocks(PROGRAM + "\n\n(after)\n"), 10, (0.0, 0.0, 0.0)))


def test_single_block_pauses_once_after_each_line_that_moves():
    out = list(single_blocks(_blocks("G0 X1\nG2 X3 I1 F100\n(c)\nM3 S100\nG1 X4 F100\nM2\n")))
    pauses = [b.src.line for b in out if isinstance(b, Pause)]
    assert pauses == [1, 2, 5]
    assert all(b.single_block and not b.optional for b in out if isinstance(b, Pause))
    i = next(i for i, b in enumerate(out) if isinstance(b, Pause))
    assert out[i - 1].src.line == 1 and out[i + 1].src.line == 2
