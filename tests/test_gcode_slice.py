"""The Foundation's G-code slice: what it accepts, and errors with line and column."""
from __future__ import annotations

import pytest

from services.interpreter.gcode import GCodeError, parse
from tests.conftest import EXAMPLES


def test_modal_motion_feed_and_positions():
    p = parse("G21 G90\nN5 G0 X10 y5 (rapid)\ng1 x20 F600 ; feed\nY7\n\nM30\nG0 X99\n")
    assert [(b.kind, b.line, b.end, b.feed) for b in p.blocks] == [
        ("rapid", 2, (10.0, 5.0, 0.0), None),
        ("feed", 3, (20.0, 5.0, 0.0), 10.0),
        ("feed", 4, (20.0, 7.0, 0.0), 10.0)]
    assert p.ended and p.lines == 7  # nothing after M30 runs


@pytest.mark.parametrize("text, line, column, words", [
    ("G0 X1\nG2 X3 Y4 I1\n", 2, 1, "G2 is not supported"),
    ("G0 X1 Q3", 1, 7, "Q3 is not supported"),
    ("G1 X1", 1, 1, "without a feed rate"),
    ("X1", 1, 1, "without a motion mode"),
    ("G0 X1 X2", 1, 7, "X given twice"),
    ("G0 G1 X1 F10", 1, 4, "two motion words"),
    ("G0 X", 1, 4, "has no number"),
    ("G0 (open", 1, 4, "not closed"),
    ("G0 X1 #1=2", 1, 7, "unexpected character"),
    ("G20 X1", 1, 1, "G20 is not supported"),
    ("M3 S100", 1, 1, "M3 is not supported"),
    ("G1 X1 F0", 1, 7, "must be positive"),
])
def test_unsupported_or_bad_words_name_line_and_column(text, line, column, words):
    with pytest.raises(GCodeError) as err:
        parse(text)
    assert (err.value.line, err.value.column) == (line, column)
    assert words in err.value.message


@pytest.mark.parametrize("name", ["square.ngc", "zigzag.ngc", "move3d.ngc"])
def test_examples_parse(name):
    p = parse((EXAMPLES / name).read_text())
    assert p.blocks and p.ended
