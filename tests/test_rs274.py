"""Differential tests against LinuxCNC's own interpreter (``rs274`` of the Debian package
``linuxcnc-uspace``, 2.9), skipped where it is absent: what each prints (canonical calls
at 4 decimals, DEBUG messages at 6) against what snapcnc's interpreter makes of the same
program.

rs274 run alone has inch machine units: it keeps the position parameters in inches
(snapcnc, a mm machine, in mm) — they are compared in machine units.
"""
from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from gcode.blocks import Arc, Line, Message
from gcode.errors import GCodeError
from gcode.interpreter import Interpreter

RS274 = shutil.which("rs274")
pytestmark = pytest.mark.skipif(RS274 is None, reason="LinuxCNC's rs274 is not installed "
                                "(apt-get install linuxcnc-uspace)")
INCH = 25.4
CALL = re.compile(r"^\s*\d+ N\.\.\.\.\. ([A-Z_]+)\((.*)\)\s*$")


def rs274(tmp_path, text: str) -> tuple[list[tuple[str, str]], str]:
    """(canonical calls as (name, arguments), the text it printed): a fresh parameter
    file and HOME each run."""
    prog, var, tools = tmp_path / "p.ngc", tmp_path / "p.var", tmp_path / "tools.tbl"
    prog.write_text(text)
    var.write_text("")
    tools.write_text("T1 P1 Z0 D0 ;\n")
    res = subprocess.run([RS274, "-g", "-b", "-v", str(var), "-t", str(tools), str(prog)],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path,
                         env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
    out = res.stdout + res.stderr
    calls = [(m.group(1), m.group(2)) for m in map(CALL.match, out.splitlines()) if m]
    return calls, out


def feeds_mm_per_min(calls) -> list[float]:
    """The feed of each STRAIGHT_FEED / ARC_FEED, mm/min: SET_FEED_RATE is converted
    with the length units in effect when it is sent (as LinuxCNC's canon does)."""
    inch, feed, out = False, 0.0, []
    for name, args in calls:
        if name == "USE_LENGTH_UNITS":
            inch = "INCHES" in args
        elif name == "SET_FEED_RATE":
            feed = float(args) * (INCH if inch else 1.0)
        elif name in ("STRAIGHT_FEED", "ARC_FEED"):
            out.append(feed)
    return out


def ours(text: str) -> list:
    return list(Interpreter(text).blocks())


@pytest.mark.parametrize("text", [
    "G21\nG20 G1 X1 F60\nG1 X2\nG21\nG1 X0\nF100\nG20\nG1 X1\nM2\n",
    "G20\nF60\nG1 X1\nG21\nG1 X0 F300\nG20 G1 X2\nG2 X3 Y0 R0.5\nM2\n",
    "G21 F1000\nG1 X10\nG20\nG1 X1\nG3 X0 Y1 R1\nG21 G1 X0 Y0\nM2\n",
])
def test_the_feed_across_unit_changes_is_linuxcncs(tmp_path, text):
    calls, out = rs274(tmp_path, text)
    theirs = feeds_mm_per_min(calls)
    mine = [b.feed * 60.0 for b in ours(text) if isinstance(b, (Line, Arc)) and b.feed]
    assert len(theirs) == len(mine) > 0, out
    assert mine == pytest.approx(theirs, rel=1e-6)


def _messages(calls) -> list[str]:
    return [args.strip('"') for name, args in calls if name == "MESSAGE"]


def test_the_current_position_parameters_are_linuxcncs(tmp_path):
    text = ("G21 G10 L2 P1 X5 Y-3\nG54 G0 X10 Y2 Z-1\n(debug,#5420 #5421 #5422)\n"
            "G92 X1\n(debug,#5420)\nG20\n(debug,#5420 #5421 #5422)\nG91 G0 X0.5\n"
            "(debug,#5420)\nM2\n")
    calls, out = rs274(tmp_path, text)
    theirs = _messages(calls)
    mine = [b.text for b in ours(text) if isinstance(b, Message)]
    assert len(theirs) == 4, out
    for a, b in zip(mine, theirs):
        assert [float(v) for v in a.split()] == pytest.approx(
            [float(v) for v in b.split()], abs=2e-6)


def test_the_position_parameters_agree_in_machine_units(tmp_path):
    """Written by G10 L2, G92 and G28.1 in either units: rs274 (inches) × 25.4 = snapcnc
    (mm); written directly: the same number."""
    text = ("G21 G10 L2 P2 X25.4 Y-12.7\nG20 G10 L2 P3 X1\nG21 G0 X10\nG92 X0\nG92.1\n"
            "G28.1\n#5281 = 7\nG20\n(debug,#5241 #5242 #5261 #5161 #5281)\nM2\n")
    calls, out = rs274(tmp_path, text)
    (theirs,) = _messages(calls)
    (mine,) = [b.text for b in ours(text) if isinstance(b, Message)]
    t, m = [float(v) for v in theirs.split()], [float(v) for v in mine.split()]
    assert [v * INCH for v in t[:4]] == pytest.approx(m[:4], abs=1e-4), out
    assert t[4] == m[4] == 7.0


@pytest.mark.parametrize("units,half,short", [
    ("G21", 5.0, 0.0005), ("G21", 5.0, 0.0012), ("G21", 5.0, 0.0014), ("G21", 5.0, 0.002),
    ("G21", 5.0, 0.02), ("G20", 0.5, 0.00002), ("G20", 0.5, 0.00004),
    ("G20", 0.5, 0.00006), ("G20", 0.5, 0.0005)])
def test_a_semicircle_by_r_is_accepted_and_refused_as_linuxcnc_does(tmp_path, units, half,
                                                                  short):
    text = f"{units} G17\nG2 X{2 * half:g} Y0 R{half - short:.6f} F10\nM2\n"
    calls, out = rs274(tmp_path, text)
    theirs_ok = any(name == "ARC_FEED" for name, _ in calls)
    assert theirs_ok or "Arc radius too small" in out, out
    try:
        (arc,) = [b for b in ours(text) if isinstance(b, Arc)]
        mine_ok = True
    except GCodeError as exc:
        assert "Arc radius too small" in str(exc)
        mine_ok = False
    assert mine_ok == theirs_ok
    if mine_ok:
        k = INCH if units == "G20" else 1.0
        assert arc.center[0] == pytest.approx(half * k, abs=1e-9)  # the chord's midpoint
