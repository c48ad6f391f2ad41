"""The path preview a UI draws before a program runs (gcode/summary.py PathPreview)."""
from __future__ import annotations

import math

import numpy as np

from gcode.interpreter import Interpreter
from gcode.summary import PREVIEW_POINTS, PathPreview, arc_points


def _preview(text: str) -> PathPreview:
    p = PathPreview()
    for block in Interpreter(text).check():
        p.add(block)
    return p


def test_rapids_and_feeds_are_runs_of_their_own_and_arcs_are_sampled_on_the_circle():
    p = _preview("G21 G90 G17 F600\nG0 X10 Y0\nG1 X20\nG3 X30 Y10 I0 J10\nG0 X0 Y0\nM2\n")
    lines = p.polylines()
    assert [r["kind"] for r in lines] == ["rapid", "feed", "rapid"]
    assert lines[0]["points"] == [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]
    feed = np.array(lines[1]["points"])
    assert feed[0].tolist() == [10.0, 0.0, 0.0] and feed[-1].tolist() == [30.0, 10.0, 0.0]
    arc = feed[1:]  # the quarter circle about (20, 10), every 5° at most
    assert len(arc) >= 19
    assert np.allclose(np.hypot(arc[:, 0] - 20.0, arc[:, 1] - 10.0), 10.0)
    step = np.arctan2(np.diff(arc[:, 1]), np.diff(arc[:, 0]))  # (chord directions)
    assert np.all(np.abs(np.diff(step)) <= math.radians(5.0) + 1e-9)


def test_a_long_program_is_thinned_to_the_bound_keeping_each_runs_ends():
    n = 50_000
    text = "G21 G90 F600\n" + "\n".join(f"G1 X{i * 0.01:.3f} Y{(i % 7) * 0.01:.3f}"
                                         for i in range(1, n + 1)) + "\nG0 X0 Y0\nM2\n"
    p = _preview(text)
    assert p.points <= 2 * PREVIEW_POINTS and not p.truncated
    lines = p.polylines()
    total = sum(len(r["points"]) for r in lines)
    assert total <= PREVIEW_POINTS and [r["kind"] for r in lines] == ["feed", "rapid"]
    assert lines[0]["points"][-1][:2] == [n * 0.01, (n % 7) * 0.01]  # the last feed's end
    assert lines[1]["points"][-1] == [0.0, 0.0, 0.0]


def test_a_program_alternating_too_often_is_truncated_and_says_so():
    holes = "\n".join(f"G0 X{i}\nG1 Y1\nG0 Y0" for i in range(3 * PREVIEW_POINTS))
    p = _preview("G21 G90 F600\n" + holes + "\nM2\n")
    assert p.truncated and len(p.runs) <= PREVIEW_POINTS + 1


def test_arc_points_of_a_helix_end_exactly():
    from gcode.blocks import Arc
    a = next(b for b in Interpreter("G21 G17 G90\nG2 X0 Y0 Z-3 I5 J0 P2 F100\nM2\n").check()
             if isinstance(b, Arc))
    pts = arc_points(a, math.radians(5.0))
    assert pts[0].tolist() == list(a.start) and pts[-1].tolist() == list(a.end)
    assert np.all(np.diff(pts[:, 2]) < 0)  # descending all the way
