"""Running part of a program (pure): run from line replays the state and approaches
safely; single block pauses after each line that moves."""
from __future__ import annotations

import numpy as np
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


G88 = "G21 G90 F600 S1000 M3\nG0 X0 Y0 Z5\nG98 G88 X10 Y0 Z-3 R1 P0.5\nX20\nG80\nM2\n"


@pytest.mark.parametrize("text, top, clear, out, after", [
    (G88, (10, 0, 1), (10, 0, 5), (0, 0, 1), (10, 0, 5)),
    (G88.replace("G98", "G99"), (10, 0, 1), (10, 0, 1), (0, 0, 1), (10, 0, 1)),
    ("G21 F600 S1000 M4\nG18 G0 Y5\nG88 X2 Z3 Y-1 R1 P1\nG80\nG0 X0\nM2\n",
     (2, 1, 3), (2, 1, 3), (0, 1, 0), (2, 1, 3)),  # (G99, LinuxCNC's default: to R)
    ("G21 F600 S1000 M3\nG10 L2 P1 X100 Z-50 R90\nG0 X0 Y0 Z5\nG88 X10 Z-3 R1 P1\nG80\n"
     "G0 X0\nM2\n", (100, 10, -49), (100, 10, -49), (0, 0, 1), (100, 10, -49)),
])
def test_g88_stops_at_the_bottom_and_goes_on_from_the_clear_level(text, top, clear, out,
                                                                   after):
    """G88 (LinuxCNC's convert_cycle_g88): down at the feed, the dwell, the spindle off,
    the stop for a manual retract (where the tool is out of the hole, which way, where the
    program goes on), the spindle on again; no move of its own out of the hole."""
    blocks = list(_blocks(text, (0.0, 0.0, 0.0)))
    i = next(i for i, b in enumerate(blocks) if isinstance(b, Pause))
    stop = blocks[i]
    assert stop.retract.top == pytest.approx(top, abs=1e-12)
    assert stop.retract.clear == pytest.approx(clear, abs=1e-12)
    assert stop.retract.out == pytest.approx(out, abs=1e-12)
    feed, dwell, off = blocks[i - 3:i]
    assert feed.kind == "feed" and type(dwell).__name__ == "Dwell" and off.on is False
    depth = np.subtract(top, feed.end)  # (the bottom: straight below the top, into the hole)
    assert np.linalg.norm(depth) > 1 and depth == pytest.approx(np.linalg.norm(depth) *
                                                                 np.asarray(out))
    assert isinstance(blocks[i + 1], Spindle) and blocks[i + 1].on
    nxt = next(b for b in blocks[i:] if isinstance(b, Line))
    assert nxt.start == pytest.approx(after)


def test_g88_offline_the_operators_retract_is_a_rapid_straight_out_of_the_hole():
    from protocol.config import parse_machine
    from planning.stream import plan_program
    plan = plan_program(G88, parse_machine())
    traj = plan.trajectory()
    t = np.linspace(0.0, plan.cycle_time, 4000)
    p = traj.evaluate(t, 1)[0].T
    at_hole = p[np.isclose(p[:, 0], 10.0, atol=1e-9)]
    assert at_hole[:, 2].min() == pytest.approx(-3.0, abs=1e-6)  # the bottom
    assert not np.any((p[:, 2] < 5.0 - 1e-6) & (p[:, 0] > 10.0 + 1e-9) & (p[:, 0] < 20.0 - 1e-9))
    assert p[-1] == pytest.approx([20.0, 0.0, 5.0])  # (the second hole: retracted too)
    retracts = [r for r in plan.blocks if r.kind == "rapid" and r.length == pytest.approx(8.0)]
    assert [r.line for r in retracts] == [3, 4]  # out of each hole: 8 mm, from Z-3 to Z5
