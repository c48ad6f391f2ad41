"""Differential tests against LinuxCNC's own interpreter (``rs274`` of the Debian package
``linuxcnc-uspace``, 2.9), skipped where it is absent: what each prints (canonical calls
at 4 decimals, DEBUG messages at 6) against what snapcnc's interpreter makes of the same
program.

rs274 run alone has inch machine units: it keeps the position parameters in inches
(snapcnc, a mm machine, in mm) — they are compared in machine units.
"""
from __future__ import annotations

import math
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


def our_messages(text: str) -> list[str]:
    """What snapcnc's DEBUG/PRINT/MSG comments say, in order."""
    return [b.text for b in ours(text) if isinstance(b, Message)]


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
    mine = our_messages(text)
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
    (mine,) = our_messages(text)
    t, m = [float(v) for v in theirs.split()], [float(v) for v in mine.split()]
    assert [v * INCH for v in t[:4]] == pytest.approx(m[:4], abs=1e-4), out
    assert t[4] == m[4] == 7.0


@pytest.mark.parametrize("text", [
    "G21 G0 X1\nG52 X10 Y5\n(debug,#5420 #5421)\nG0 X0 Y0\nG52 X0 Y0\n(debug,#5420 #5421)\n"
    "G0 X0\n(debug,#5420 #5421)\nM2\n",
    "G21 G0 X1 Y1\nG92 X3 Y3\nG52 X10\n(debug,#5420 #5421)\nG0 X0\n(debug,#5420 #5421)\nM2\n",
    "G21 G91 G52 X10\nG52 X5\nG90 G0 X1\n(debug,#5420)\nG52 Y0\n(debug,#5420)\nM2\n",
    "G21 G0 X4\nG92 X1\nG92.2\n(debug,#5420 #5210)\nG0 X5\nG92.3\n(debug,#5420 #5210)\n"
    "G92 Y2\n(debug,#5420 #5421)\nG92.1\n(debug,#5420 #5210)\nM2\n",
])
def test_local_and_g92_offsets_are_linuxcncs(tmp_path, text):
    """G52 sets the G92 offset of the axes it names to its values (LinuxCNC 2.9), G92.2
    turns the offset off keeping #5211…, G92.3 back on: the current position the
    program sees after each (#5420…, program units) and #5210, as rs274 prints them."""
    calls, out = rs274(tmp_path, text)
    theirs = _messages(calls)
    mine = our_messages(text)
    assert theirs and len(mine) == len(theirs), out
    for a, b in zip(mine, theirs):
        assert [float(v) for v in a.split()] == pytest.approx(
            [float(v) for v in b.split()], abs=2e-6), out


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


def moves(calls, spindle: bool = False) -> list[tuple]:
    """What rs274 does, through the program's end: each move that goes somewhere (kind,
    x, y, z), each dwell ("dwell", s), and with ``spindle`` the spindle started (on, ccw),
    stopped while on (off) and oriented (angle, mode), and each program stop ("stop")."""
    out, here, on = [], (0.0, 0.0, 0.0), False
    for name, args in calls:
        if name == "PROGRAM_END":
            break
        if name in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED"):
            p = tuple(float(v) for v in args.split(",")[:3])
            if p != here:
                out.append(("rapid" if name == "STRAIGHT_TRAVERSE" else "feed", *p))
            here = p
        elif name == "DWELL":
            out.append(("dwell", float(args)))
        elif not spindle:
            continue
        elif name.startswith("START_SPINDLE_"):
            out.append(("spindle", True, "COUNTER" in name))
            on = True
        elif name == "STOP_SPINDLE_TURNING" and on:
            out.append(("spindle", False))
            on = False
        elif name == "ORIENT_SPINDLE":
            _, angle, mode = args.split(",")
            out.append(("orient", float(angle), int(mode)))
            on = False
        elif name == "PROGRAM_STOP":
            out.append(("stop",))
    return out


def our_moves(text: str, k: float = 1.0, spindle: bool = False) -> list[tuple]:
    """The same of snapcnc's blocks (positions divided by ``k``)."""
    from gcode.blocks import Dwell, End, Pause, Spindle, SpindleOrient
    from protocol.frames import ORIENT_MODES
    out, on = [], False
    for b in ours(text):
        if isinstance(b, End):
            break
        if isinstance(b, Line):
            out.append((b.kind, *(v / k for v in b.end)))
        elif isinstance(b, Dwell):
            out.append(("dwell", b.seconds))
        elif not spindle:
            continue
        elif isinstance(b, Spindle) and (b.on or on):
            out.append(("spindle", True, b.ccw) if b.on else ("spindle", False))
            on = b.on
        elif isinstance(b, SpindleOrient):
            out.append(("orient", b.angle, ORIENT_MODES.index(b.mode)))
            on = False
        elif isinstance(b, Pause) and not b.optional:
            out.append(("stop",))
    return out


CYCLE_PROGRAMS = {
    "g81": "G21 G0 Z5\nG1 F100\nG81 X1 Y1 Z-2 R1\nX3\nY4 Z-3\nG80\nG0 X0 Y0\nM2\n",
    "g81-g99": "G21 G0 Z10\nG99 G81 X1 Y1 Z-2 R2 F200\nX5\nG98 X8\nG80\nM2\n",
    "g81-below-r": "G21 G0 Z-1\nG81 X2 Y2 Z-4 R3 F100\nG80\nM2\n",
    "g82": "G21 G0 Z5\nG82 X1 Y2 Z-1.5 R0.5 P0.75 F150\nX2\nG80\nM2\n",
    "g83": "G21 G0 Z5\nG83 X2 Y0 Z-3.3 R1 Q1 F120\nG80\nM2\n",
    "g73": "G21 G0 Z3\nG73 X-1 Y1 Z-2.5 R0.5 Q0.7 F90\nX-2\nG80\nM2\n",
    "g85-g89": "G21 G0 Z4\nG85 X1 Y1 Z-2 R1 F60\nG98 G89 X2 Z-1 R0.5 P0.5\nX3\nG80\nM2\n",
    "g89-needs-r-again": "G21 G0 Z4\nG85 X1 Y1 Z-2 R1 F60\nG89 X2 P0.5\nM2\n",
    "g91-repeats": "G21 G0 Z5\nG91 G98 G83 X2 Y0.5 Z-3 R-4 Q1 L3 F120\nG90 G80\nM2\n",
    "g18": "G21 G18 G0 Y5\nG81 X1 Z1 Y-2 R1 F100\nG80\nM2\n",
    "g19": "G21 G19 G0 X5\nG81 Y1 Z2 X-2 R1 F100\nG80\nM2\n",
    "inch": "G20 G0 Z0.5\nG83 X1 Y1 Z-0.2 R0.1 Q0.05 F10\nG80\nM2\n",
    "g98-after-g99": "G21 G0 Z4\nG99 G81 X1 Y1 Z-2 R1 F60\nG98 G82 X2 Z-2 R1 P1\nX3\nG80\nM2\n",
    "g82-then-g89-sticky-p": "G21 G0 Z4\nG82 X1 Y1 Z-2 R1 P1 F60\nG89 X2\nM2\n",
    "r-raised": "G21 G0 Z4\nG99 G81 X1 Y1 Z-2 R1 F60\nX2 R2\nX3 R0.5 L2 G91\nG90 G80\nM2\n",
    "g84": "G21 F100 S500 M3\nG0 Z5\nG84 X1 Y1 Z-2 R1\nX2 P0.5\nG98 X3\nG80\nM2\n",
    "g74": "G21 F100 S500 M4\nG0 Z5\nG74 X1 Y1 Z-2 R1 P2\nG91 G74 X1 R-3 Z-3\nG90 G80\n"
           "M2\n",  # (L repeats: LinuxCNC 2.9 refuses them with G74 alone; taken here)
    "g84-l": "G21 F100 S500 M3\nG0 Z5\nG91 G84 X1 Y1 Z-2 R-1 L2\nG90 G80\nM2\n",
    "g86": "G21 F100 S500 M3\nG0 Z5\nG98 G86 X1 Y1 Z-2 R1 P1\nG99 X2\nG80\nM2\n",
}


@pytest.mark.parametrize("name", sorted(CYCLE_PROGRAMS))
def test_canned_cycles_move_as_linuxcncs(tmp_path, name):
    text = CYCLE_PROGRAMS[name]
    calls, out = rs274(tmp_path, text)
    if "R clearance plane unspecified in cycle" in out:  # (a new cycle code needs R)
        with pytest.raises(GCodeError, match="R clearance plane unspecified in cycle"):
            ours(text)
        return
    theirs = moves(calls)
    mine = our_moves(text, INCH if name == "inch" else 1.0)
    assert len(mine) == len(theirs), (mine, out)
    for m, t in zip(mine, theirs):
        assert m[0] == t[0] and m[1:] == pytest.approx(t[1:], abs=6e-5), (m, t)


@pytest.mark.parametrize("text,message", [
    ("G21 G0 Z5\nG81 X1 Y1 Z-2 F100\n", "R clearance plane unspecified in cycle"),
    ("G21 G0 Z5\nG81 X1 Y1 R1 F100\n", "Z value unspecified in xy plane canned cycle"),
    ("G21 G0 Z5\nG81 X1 Z2 R1 F100\n", "R less than z in cycle in xy plane"),
    ("G21 G18 G0 Y5\nG81 X1 Y2 R1 F100\n", "R less than y in cycle in xz plane"),
    ("G21 G0 Z5\nG83 X1 Z-2 R1 F100\n", "Q word missing with g83"),
    ("G21 G0 Z5\nG73 X1 Z-2 R1 Q-1 F100\n", "Q word missing with g73"),
    ("G21 G0 Z5\nG82 X1 Z-2 R1 F100\n", "Dwell time p word missing with g82"),
    ("G21 G0 Z5\nG81 X1 Z-2 R1 L0 F100\n", "Cannot do zero repeats of cycle"),
    ("G21 G0 Z5\nG81 X1 Z-2 R1\n", "Cannot feed with zero feed rate"),
    ("G21 F100 S500 M4\nG0 Z5\nG84 X1 Y1 Z-2 R1\n", "Spindle turning counterclockwise in G84"),
    ("G21 F100\nG0 Z5\nG84 X1 Y1 Z-2 R1\n", "Spindle not turning in G84"),
    ("G21 F100 S500 M3\nG0 Z5\nG74 X1 Y1 Z-2 R1\n", "Spindle turning clockwise in G74"),
    ("G21 F100\nG0 Z5\nG86 X1 Y1 Z-2 R1 P1\n", "Spindle not turning in g86"),
    ("G21 F100 S500 M3\nG0 Z5\nG86 X1 Y1 Z-2 R1\n", "Dwell time p word missing with g86"),
    ("G21 F100\nG0 Z5\nG87 X1 Y1 Z-2 R1 I2 J0 K-1\n", "Spindle not turning in g87"),
    ("G21 F100\nG0 Z5\nG88 X1 Y1 Z-2 R1 P1\n", "Spindle not turning in g88"),
    ("G21 F100 S500 M3\nG0 Z5\nG88 X1 Y1 Z-2 R1\n", "Dwell time p word missing with g88"),
    ("G21 F100 S500 M3\nG0 Z5\nG87 X1 Y1 Z-2 R1 J0 K-1\n", "I word missing with g87"),
    ("G21 F100 S500 M3\nG0 Z5\nG87 X1 Y1 Z-2 R1 I1 K-1\n", "J word missing with g87"),
    ("G21 F100 S500 M3\nG0 Z5\nG87 X1 Y1 Z-2 R1 I1 J1\n", "K word missing with g87"),
    ("M19 P3\n", "P value must be 0,1,or 2 with M19"),
    ("M19 P1.5\n", "P value not an integer with M19 G2 or G3"),
    ("M19 R-30\n", "R value must be within 0..360 with M19"),
    ("M19 R400\n", "R value must be within 0..360 with M19"),
    ("M19 M3\n", "Two m codes used from same modal group"),
    ("S100 M3\nM19\nG0 Z1\nG84 X0 Z-1 R0.5 F10\n", "Spindle not turning in G84"),
])
def test_canned_cycle_and_orientation_errors_are_linuxcncs(tmp_path, text, message):
    _, out = rs274(tmp_path, text + "M2\n")
    with pytest.raises(GCodeError) as exc:
        ours(text)
    assert message in out and message in str(exc.value), out


@pytest.mark.parametrize("text", [
    "G21 F100 S500 M3\nG0 Z5\nG87 X1 Y1 Z-2 R1 I2 J0 K-1\nX4 Y3\nG80\nM2\n",
    "G21 F100 S500 M4\nG0 Z5\nG91 G87 X1 Y1 Z-3 R-4 I1 J0.5 K1 L2\nG90 G80\nM2\n",
    "G21 F100 S500 M3\nG18 G0 Y5\nG87 X1 Z1 Y-2 R1 I0.5 J-1 K0.25\nX2\nG80\nM2\n",
    "G21 F100 S500 M3\nG19 G0 X5\nG98 G87 Y1 Z1 X-2 R1 I-1.5 J0.5 K-0.5\nG80\nM2\n",
    "G21 F100 S500 M3\nG0 Z5\nG99 G87 X1 Y1 Z-2 R1 I2 J0 K-1\nG81 X5 Z-1 R1\nG80\nM2\n",
    "G21 S800 M3\nM19 R45 Q2 P1\nM3\nM19 R10\nM19 P2\nM19 Q1\nM19 R360 P0\nM2\n",
    "G21 F100 S500 M3\nG0 X0 Y0 Z5\nG98 G88 X10 Y0 Z-3 R1 P0.5\nX20\nG80\nG0 X30\nM2\n",
    "G21 F100 S500 M4\nG0 Z5\nG91 G99 G88 X10 Z-3 R-2 P1 L2\nG90 G80\nG0 X0\nM2\n",
    "G20 F4 S500 M3\nG18 G0 Y0.5\nG88 X1 Z1 Y-0.1 R0.1 P0.25\nZ2\nG80\nM2\n",
    "G21 F100 S500 M3\nG19 G0 X5\nG98 G88 Y1 Z1 X-2 R1 P0.5\nG81 Y3 X-1 R1\nG80\nM2\n",
    "G21 F100 S500 M3\nG0 Z5\nG88 X1 Y1 Z-2 R1 P1\nM0\nG0 X3\nM2\n",
])
def test_back_boring_and_spindle_orientation_are_linuxcncs(tmp_path, text):
    """G87, G88 and M19 move, switch and orient the spindle and stop the program (G88's
    stop for a manual retract, M0) as rs274 does, in order.  The
    orientation's mode is M19's P; in G87 LinuxCNC passes the spindle's direction enum
    (2 clockwise, 3 counter-clockwise) where snapcnc orients the way the spindle turned
    (0 clockwise, 1 counter-clockwise)."""
    calls, out = rs274(tmp_path, text)
    theirs = moves(calls, spindle=True)
    mine = our_moves(text, INCH if "G20" in text else 1.0, spindle=True)
    assert "error" not in out.lower() and len(mine) == len(theirs) > 0, (mine, out)
    g87_mode = {2: 0, 3: 1}
    for m, t in zip(mine, theirs):
        if t[0] == "orient" and "G87" in text:
            t = (*t[:2], g87_mode[t[2]])
        assert m[0] == t[0] and m[1:] == pytest.approx(t[1:], abs=6e-5), (m, t)


@pytest.mark.parametrize("text", [
    "#1=2\n(debug,%d#1 #1 %.3f#1 #1 %f#1)\n(print,%d#1)\nM2\n",
    "#1=-2.6\n#<x>=1234.56789\n(debug,%d#1 %.1f#<x> #<x>)\nM2\n",
    "#1=EXISTS[#99999]\n#2=EXISTS[#5]\n#<_mine>=1\n#3=EXISTS[#<_mine>]\n(debug,#1 #2 #3)\nM2\n",
])
def test_debug_formats_and_exists_are_linuxcncs(tmp_path, text):
    calls, out = rs274(tmp_path, text)
    theirs = _messages(calls) + [line for line in out.splitlines() if line.strip() == "2"]
    mine = our_messages(text)
    assert mine[0] == theirs[0], out
    if "print" in text:
        assert mine[1] == "2" and "2" in theirs[1:]


@pytest.mark.parametrize("text", [
    "o100 sub\n(debug,in)\no100 end sub\no100 call\nM2\n",  # blanks inside a keyword
    "#2=10\no100 sub\n(debug,in #2)\no100 endsub\no[#2*10] call\nM2\n",  # O from a value
    "#<n>=100\no100 sub\n(debug,in)\no100 endsub\no#<n> call\no [100] call\nM2\n",
    "o100 sub\n(debug,#1 #2)\no100 endsub\no100 call [1] (one) [2]\nM2\n",  # a comment
    "o100 sub\n(debug,#1)\no100 e n d s u b\no 100 c a l l [3]\nM2\n",
])
def test_o_words_read_as_linuxcnc_reads_them(tmp_path, text):
    calls, out = rs274(tmp_path, text)
    theirs = _messages(calls)
    assert theirs, out
    assert our_messages(text) == theirs


PREDEFINED_PROGRAMS = [
    "G21 G55 G91 G1 X5 Y2 F300\nG2 X1 Y1 R1\n(debug,#<_x> #<_y> #<_metric> #<_imperial> "
    "#<_vmajor> #<_vminor> #<_line> #<_feed> #<_motion_mode> #<_plane> #<_coord_system> "
    "#<_absolute> #<_incremental>)\nM2\n",
    "(debug,#<_motion_mode> #<_feed> #<_line> #<_plane> #<_coord_system> #<_ccomp> "
    "#<_retract_r_plane> #<_retract_old_z> #<_spindle_rpm_mode> #<_spindle_css_mode>)\n"
    "(debug,#<_ijk_absolute_mode> #<_lathe_diameter_mode> #<_lathe_radius_mode> "
    "#<_spindle_cw> #<_speed_override> #<_feed_override> #<_adaptive_feed>)\n"
    "(debug,#<_feed_hold> #<_value> #<_value_returned> #<_remap_level> #<_units_per_rev> "
    "#<_task> #<_call_level>)\nM2\n",  # (LinuxCNC refuses a line over 256 characters)
    "G20 F60\nG21\n(debug,#<_feed>)\nG1 X1\nS500 M4 M8\n(debug,#<_feed> #<_spindle_on> "
    "#<_spindle_cw> #<_rpm> #<_flood> #<_mist>)\nG18 G59.3 G98 G93 G1 X2 F2\n"
    "(debug,#<_plane> #<_coord_system> #<_inverse_time> #<_units_per_minute> "
    "#<_retract_old_z> #<_retract_r_plane> #<_motion_mode>)\nG80 G94 G90.1 G43\n"
    "(debug,#<_motion_mode> #<_ijk_absolute_mode> #<_tool_offset>)\nG49 M3\n"
    "(debug,#<_tool_offset> #<_spindle_cw>)\nM2\n",
    "G21 G43.1 Z2\n(debug,#<_tool_offset>)\nG43.1 Z0\n(debug,#<_tool_offset>)\nM2\n",
    "G20 G10 L2 P1 X1\nG0 X2 Y1\n(debug,#<_x> #<_abs_x> #<_y> #<_abs_y> #<_a> #<_abs_c> #<_abs_w>)\nM2\n",
    "o1 sub\n(debug,#<_call_level>)\no2 call\no1 endsub\no2 sub\n(debug,#<_call_level>)\n"
    "o2 endsub\no1 call\n(debug,#<_call_level> #<_line>)\nM2\n",
    "#<_mine>=3\n(debug,#<_mine> EXISTS[#<_x>] EXISTS[#<_nothing>])\n"
    "#1=EXISTS[#<_vmajor>]\n(debug,#1)\nM2\n",
]


@pytest.mark.parametrize("text", PREDEFINED_PROGRAMS)
def test_predefined_named_parameters_are_linuxcncs(tmp_path, text):
    calls, out = rs274(tmp_path, text)
    theirs = _messages(calls)
    assert theirs and "rror" not in out, out
    assert our_messages(text) == theirs


@pytest.mark.parametrize("text,message", [
    ("#<_x>=1\nM2\n", "Cannot assign to read-only parameter #<_x>"),
    ("#<_value>=1\nM2\n", "Cannot assign to read-only parameter #<_value>"),
    ("G21 G52 X1 G0 Y1\nM2\n", "Cannot use two g codes that both use axis values"),
    ("G21 G52\nM2\n", "All axes missing with g52 or g92"),
    ("#1=5\n(ABORT,stop here #1)\nG0 X1\nM2\n", "stop here"),
    ("M7 M8\nM2\n", "Two m codes used from same modal group"),
    ("%\nG0 X1\n", "File ended with no percent sign"),
    ("o104 sub\n(debug,104)\no104 endsub\no[10.46*10] call\nM2\n",
     "Non integer value for integer"),
])
def test_programs_linuxcnc_refuses_are_refused(tmp_path, text, message):
    calls, out = rs274(tmp_path, text)
    assert message.lower() in out.lower()
    with pytest.raises(GCodeError) as exc:
        ours(text)
    assert message.lower() in str(exc.value).lower()


# ---- the whole canonical motion, offsets applied (benchmarks.differential) -------------
def _both(tmp_path, text: str, files: dict[str, str] | None = None):
    """rs274's and snapcnc's motion of ``text`` (with subroutine ``files`` beside it)."""
    from benchmarks.differential import TOOLS, rs274 as theirs, snapcnc
    for name, body in (files or {}).items():
        (tmp_path / name).write_text(body)
    program = tmp_path / "main.ngc"
    program.write_text(text)
    return theirs(program, TOOLS, [tmp_path]), snapcnc(program, TOOLS, [tmp_path])


def _agree(theirs, ours) -> None:
    assert theirs.error is None and ours.error is None, (theirs.error, ours.error)
    assert len(theirs.motions) == len(ours.motions) > 0, (theirs.motions, ours.motions)
    for t, o in zip(theirs.motions, ours.motions):
        assert t.agrees(o), (t.describe(), o.describe())


ROTATED = {
    "g10-l2-r": "G21 F100\nG10 L2 P1 X10 Y5 R30\nG0 X1 Y2\nG1 X4 Y-1\nG2 X6 Y1 I1 J1\n"
                "G3 X4 Y3 R2\nG91 G1 X1 Y1\nG90 G0 X0 Y0\nM2\n",
    "l20-in-rotated": "G21 F100\nG10 L2 P1 X10 Y5 R30\nG0 X1 Y2\nG10 L20 P1 X3\nG0 X2 Y3\n"
                      "G1 X0 Y0\nM2\n",
    "l20-other-system": "G21\nG10 L2 P1 R30\nG10 L2 P2 X1 R10\nG55\nG0 X2\nG10 L20 P1 X3\n"
                        "G54 G0 X1 Y1\nM2\n",
    "g92-in-rotated": "G21\nG10 L2 P1 X25.4 R10\nG92 X1\nG0 X1 Y1\nG20 G0 X1 Y1\nG21 G92.1\n"
                      "G0 X0 Y0\nM2\n",
    "xz-arc-rotated": "G20 G90 G61\nG10 L2 P0 X-2 Y1 R60\nF1000\nG0 X0 Y0 Z0\nG1 X1.5 Z.5\n"
                      "G18\nG2 X.5 Z1.5 K1\nG3 X1.5 Z.5 R1\nG19 G2 Y1 Z.5 J.5 K0\nG17\nG0 X0 Y0 "
                      "Z0\nM2\n",
    "helix-rotated-g55": "G21 F300\nG10 L2 P2 X3 Y4 Z1 R-45\nG55 G0 X5 Y0\nG3 X0 Y5 Z2 R5 P2\n"
                         "G53 G0 X0 Y0\nG28.1\nG0 X2\nG28\nM2\n",
}




TOOLED = {
    "g43-h": "G21\nT2 M6\nG43 H2\nG0 X1 Z0\nG43 H5\nG0 Z1\nG49\nG0 Z1\nM2\n",
    "g43-current": "G21\nT3 M6\nG0 Z5\nG43\nG0 X1\nG0 Z0\nM2\n",
    "g10-l1": "G21\nG10 L1 P2 Z3 R0.5\nT2 M6\nG0 Z10\nG43\nG0 Z0\nG10 L1 P2 X0.5\nG43\nG0 X0\n"
              "(debug,#5400 #5401 #5403 #5410)\nM2\n",
    "g10-l10": "G21\nT1 M6\nG0 X1 Y1 Z4\nG43\nG10 L10 P2 Z0.5\nT2 M6\nG43\nG0 Z0.5\n"
               "(debug,#5403)\nM2\n",
    "g10-l11": "G21\nG10 L2 P9 Z-7\nG0 Z5\nG92 Z1\nG10 L11 P2 Z3\nT2 M6\nG43\nG0 Z3\nM2\n",
    "g43-1": "G21\nG0 Z5\nG43.1 X1 Z2\nG0 X0\nG0 Z0\nG43.1 Z3\nG0 X0 Z0\nM2\n",
    "g43-2": "G21\nT1 M6 G43\nG0 Z0\nG43.2 H2\nG0 X1 Z0\nG43.2 H3\nG0 Z1\nM2\n",
    "m61": "G21\nM61 Q4\nG0 Z5\n(debug,#5400)\nM2\n",
}




@pytest.mark.parametrize("text,message", [
    ("G21\nT25\nM2\n", "Requested tool 25 not found in the tool table"),
    ("G21\nG43 H30\nM2\n", "Requested tool 30 not found in the tool table"),
    ("G21\nG10 L1 P40 Z1\nM2\n", "Requested tool 40 not found in the tool table"),
    ("G21\nG10 L1 Z3\nM2\n", "P value out of range with G10 L1"),
    ("G21\nG10 L10 Z1\nM2\n", "P value out of range with G10 L10"),
    ("G21\nM61\nM2\n", "Need non-negative Q-word to specify tool number with M61"),
    ("G21\nM61 Q99\nM2\n", "Requested tool 99 not found in the tool table"),
    ("G21 G10 L20 P1 X1 R30\nM2\n", "R not allowed in G10 L20"),
    ("G21\nM98\nM30\n", "Found 'm98' code with no P-word"),
    ("G21\no100 sub\nG0 X1\no100 endsub\nM98 P100\nM30\n",
     "'O.... sub' subroutine must be called with 'O.... call'"),
    ("G21\nM98 P7\nM30\n", "EOF in file:"),
])
def test_tool_and_subprogram_errors_are_linuxcncs(tmp_path, text, message):
    theirs, ours = _both(tmp_path, text)
    assert message in theirs.error and message in ours.error, (theirs.error, ours.error)


SUBPROGRAMS = {
    "m98-l": "G21\nM98 P1000 L2\nG0 X9\nM30\nO1000\n(debug,in 1000)\nG91 G0 X1\nG90\nM99\n",
    "m98-nested": "O0001\nG21\nM98 P1000 L2\nM30\nO1000\nG91 G0 X1\nM98 P2000\nG90\nM99\n"
                  "O2000\nG91 G0 Y1 Z-1\nG90\nM99\n",
    "m98-shares-parameters": "G21\n#1=5\nM98 P1000\nG0 X#1\nM30\nO1000\nG0 Y#1\n#1=7\nM99\n",
    "m99-in-main": "G21\nG0 X1\nM99\nG0 X5\nM2\n",
}




def test_subroutines_in_files_of_their_own_are_linuxcncs(tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "inlib.ngc").write_text("(a comment)\no<inlib> sub\nG0 Y#1\no<side> call [#1 + 1]\n"
                                   "o<inlib> endsub\n")
    files = {"side.ngc": "o<side> sub\nG91 G0 X#1\nG90\no<side> endsub\nM2\n"}
    text = "G21\no<side> call [3]\no<inlib> call [4]\n#<_mine>=2\no<inlib> call [#<_mine>]\nM2\n"
    from benchmarks.differential import TOOLS, rs274 as theirs, snapcnc
    for name, body in files.items():
        (tmp_path / name).write_text(body)
    program = tmp_path / "main.ngc"
    program.write_text(text)
    _agree(theirs(program, TOOLS, [tmp_path, lib]), snapcnc(program, TOOLS, [tmp_path, lib]))


COMPENSATED = {
    "square-left": "G21 F100\nG0 X-10 Y-10\nG41 D2\nG1 X0 Y0\nX20\nY20\nX0\nY0\nG40\n"
                   "G0 X-10 Y-10\nM2\n",
    "square-right": "G21 F100\nG0 X-10 Y-10\nG42 D2\nG1 X0 Y0\nX20\nY20\nX0\nY0\nG40\n"
                    "G0 X-10 Y-10\nM2\n",
    "concave": "G21 F100\nG0 X-10 Y-10\nG41 D2\nG1 X0 Y0\nX20\nY10\nX10\nY20\nX0\nY0\nG40\n"
               "G0 X-10 Y-10\nM2\n",
    "arcs": "G21 F100\nG0 X-10 Y0\nG41 D2\nG1 X0 Y0\nG2 X20 Y0 R10\nG1 Y-10\nG3 X0 Y-10 R10\n"
            "G1 Y0\nG40\nG0 X-10\nM2\n",
    "arcs-right": "G21 F100\nG0 X-10 Y0\nG42 D2\nG1 X0 Y0\nG2 X20 Y0 I10 J0\nG1 Y-10\n"
                  "G3 X0 Y-10 I-10 J0\nG1 Y0\nG40\nG0 X-10\nM2\n",
    "entry-arc": "G21 F100\nG0 X0 Y0\nG41 D2\nG3 X20 Y0 R10\nG1 Y-10\nG40\nG1 X30\nM2\n",
    "arc-arc": "G21 F100\nG0 X-10 Y0\nG42 D2\nG1 X0 Y0\nG2 X10 Y0 R5\nG2 X20 Y0 R5\n"
               "G3 X30 Y0 R5\nG1 Y-10\nG40\nG0 X0\nM2\n",
    "concave-arc-line": "G21 F100\nG0 X-10 Y10\nG41 D2\nG1 X0 Y10\nG3 X10 Y0 R10\nG1 X20\n"
                        "G40\nG0 Y10\nM2\n",
    "z-moves": "G21 F100\nG0 X-10 Y-10 Z5\nG41 D3\nG1 X0 Y0\nZ-1\nX20\nZ0\nY20\nG40\n"
               "G0 Z5\nM2\n",
    "rapid-corner": "G21 F100\nG0 X-10 Y-10\nG41 D2\nG0 X0 Y0\nX20\nY20\nG40\nG0 X-10\nM2\n",
    "g41-1-inch": "G20 F10\nG0 X-1 Y-1\nG42.1 D0.25\nG1 X0 Y0\nX2\nG3 X2 Y2 R1\nG1 X0\nY0\n"
                  "G40\nG0 X-1\nM2\n",
    "helix-rotated": "G21 F100\nG10 L2 P1 X5 Y5 R30\nG0 X-10 Y0 Z0\nG41 D2\nG1 X0 Y0\n"
                     "G2 X0 Y0 I10 J0 Z-2\nG40\nG0 X-10\nM2\n",
    "exit-then-z": "G21 F100\nG0 X-10 Y-10\nG41 D2\nG1 X0 Y0\nX20\nG0 Z5\nG40\nG0 Z6\n"
                   "T1 M6\nG0 Z7\nM2\n",
    # G40 moves a held arc's end back: its sweep grows by 0.0013 rad (past the 0.001
    # used before), within LinuxCNC's .0254 (a millimetre program's; .001 in inches)
    "arc-grows-at-exit": "G21 F300\nG0 X-30 Y-30 Z2\nG10 L2 P1 X4.741\nG41.1 D0.704\n"
                         "G1 X0 Y0\nX-7.717 Y20.682\nX17.189 Y26.449\nX9.640 Y48.930\n"
                         "G2 X9.763 Y56.466 R13.067\nG40\nG0 X-30 Y-30\nM2\n",
    # the XZ plane (G18): Z first, X second; a lathe tool's tip (G41.1/G42.1 L) shifted
    "xz-left": "G21 G18 F100\nG0 X-10 Z-10\nG41 D2\nG1 X0 Z0\nZ20\nX20\nG2 X20 Z0 R10\n"
               "G1 X0\nG40\nG0 X-10 Z-10\nM2\n",
    "xz-right-arcs-y": "G21 G18 F100\nG0 X-10 Z-10\nG42 D3\nG1 X0 Z0\nG3 X10 Z10 R10\n"
                       "G1 Z20\nG2 X20 Z30 I10 K0\nG1 X30 Y2\nZ0\nG40\nG0 X-10 Z-10\nM2\n",
    "xz-incremental": "G21 G18 F100\nG0 X-10 Z-10\nG41.1 D4\nG1 X0 Z0\nG91 Z20\n"
                      "G2 X10 Z10 I5 K5\nG90 G1 X20\nG40\nG0 X-10\nM2\n",
    "xz-entry-arc": "G21 G18 F100\nG0 X5 Z-5\nG41.1 D4\nG2 X15 Z5 R10\nG1 X20\nG40\n"
                    "G0 X0\nM2\n",
    "xz-rotated": "G21 F100\nG10 L2 P1 X3 Y4 R30\nG18\nG0 X-10 Z-10\nG41.1 D4\nG1 X0 Z0\n"
                  "Z20\nG3 X10 Z30 R10\nG1 X20\nG40\nG0 X-10\nM2\n",
    "xz-lathe-3": "G21 G18 F100\nG0 X-10 Z-10\nG41.1 D2 L3\nG1 X0 Z0\nZ20\nX20\n"
                  "G2 X20 Z0 R10\nG1 X0\nG40\nG0 X-10 Z-10\nM2\n",
    "xz-lathe-6-right": "G21 G18 F100\nG0 X0\nG42.1 D3 L6\nG1 X-5 Z0\nZ-20\nX-10\nG40\n"
                        "G0 X10\nM2\n",
    "xz-lathe-rotated": "G21 F100\nG10 L2 P1 R-20\nG18\nG0 X-10 Z-10\nG42.1 D3 L2\n"
                        "G1 X0 Z0\nZ15\nG2 X10 Z25 R10\nG1 X20\nG40\nG0 X-10\nM2\n",
}




@pytest.mark.parametrize("text,message", [
    ("G21 F100\nG0 X-10 Y-10\nG41 D20\nG1 X0 Y0\nX20\nY0.5\nX0\nM2\n",
     "Straight feed in concave corner cannot be reached by the tool without gouging"),
    ("G21 F100\nG41 D2\nG1 X0.2\nM2\n",
     "Length of cutter compensation entry move is not greater than the tool radius"),
    ("G21 F100\nG0 X-10\nG41 D2\nG1 X0\nX10\nG40\nG2 X20 R5\nM2\n",
     "The move just after exiting cutter compensation mode must be straight, not an arc"),
    ("G21 F100\nG41 D1\nG42 D1\nM2\n", "Cannot turn cutter radius comp on when on"),
    ("G21 F100\nG41 D-1\nM2\n", "G41 requires D word to be a whole number"),
    ("G21 F100\nG41.1\nM2\n", "G41.1 with no D word"),
    ("G21 F100\nG0 X-10\nG41 D9\nG1 X0\nG3 X10 Y10 I0 J10\nG2 X15 Y15 I0 J0.1\nM2\n",
     "Radius to end of arc differs from radius to start"),
    ("G21 F100\nG41 D1\nG1 X10\nG10 L2 P1 X3\nM2\n",
     "Cannot change the active coordinate system with cutter radius compensation on"),
    ("G21 F100\nG41 D1\nG1 X10\nG28.1\nM2\n",
     "Cannot set reference point with cutter compensation in effect"),
    ("G21 F100\nG41 D1\nG1 X10\nG61\nM2\n",
     "Cannot change control mode with cutter radius compensation on"),
    ("G21 F100\nG41.1 D2 L3\nG1 X10\nM2\n", "G41.1 with L word, but plane is not G18"),
    ("G21 F100\nG19\nG42.1 D2\nG1 X10\nM2\n",
     "Cutter radius compensation allowed only in XY, XZ planes"),
    ("G21 F100\nG18\nG41.1 D2\nG1 X10\nG17\nM2\n",
     "Cannot change planes with cutter radius compensation on"),
])
def test_cutter_compensation_errors_are_linuxcncs(tmp_path, text, message):
    theirs, ours = _both(tmp_path, text)
    assert message in theirs.error and message in ours.error, (theirs.error, ours.error)


@pytest.mark.parametrize("text, message", [
    ("G21 G18 F100\nG41.1 D2 L2.5\nG1 X10\nG40\nM2\n", "Non integer value for integer"),
    ("G21 G18 F100\nG41.1 D2 L-1\nG1 X10\nG40\nM2\n", "Negative l word used"),
    ("G21 G0 Z5\nG81 X1 Y1 Z-2 R1 L2.5 F100\nG80\nM2\n", "Non integer value for integer"),
    ("G21 G0 Z5\nG81 X1 Y1 Z-2 R1 L-2 F100\nG80\nM2\n", "Negative l word used"),
    ("G21\nG10 L2.5 P1 X1\nM2\n", "Non integer value for integer"),
    ("G21 G0 Z5\nG81 X1 Y1 Z-2 R1 L0 F100\nG80\nM2\n", "Cannot do zero repeats of cycle"),
])
def test_l_words_are_read_as_linuxcnc_reads_them(tmp_path, text, message):
    """An L word is a whole number (within 0.0001) and not negative, whatever it is for
    (LinuxCNC's read_l)."""
    theirs, ours = _both(tmp_path, text)
    assert message in theirs.error and message in ours.error, (theirs.error, ours.error)


def test_l_within_a_ten_thousandth_of_a_whole_number_is_that_number(tmp_path):
    _agree(*_both(tmp_path, "G21 G0 Z5\nG81 X1 Y1 Z-2 R1 L1.99995 F100\nG80\nM2\n"))


def test_a_lathe_tools_entry_arc_is_refused_where_linuxcnc_fails(tmp_path):
    """LinuxCNC 2.9 stops on an entry arc with a lathe orientation (its internal "BUG:
    cutter compensation has generated an invalid arc", for every orientation but 0 and
    9); snapcnc refuses it before any motion, naming the entry arc."""
    for orientation in (3, 6, 10):
        theirs, ours = _both(tmp_path, f"G21 G18 F100\nG0 X5 Z-5\nG41.1 D4 L{orientation}\n"
                                       "G2 X15 Z5 R10\nG1 X20\nG40\nM2\n")
        assert theirs.error is not None and "invalid arc" in theirs.error, theirs.error
        assert ours.error is not None and "entry arc with a lathe tool" in ours.error
        assert len(ours.motions) == len(theirs.motions) == 1  # the rapid before it


CORPUS_AGREEING = ["nc_files/comp-g1.ngc", "nc_files/comp.ngc", "nc_files/lathecomp.ngc",
                   "nc_files/comp311.ngc", "nc_files/comp311_2.ngc",
                   "nc_files/gmoccapy_2_tools_with_cutter_radius_compensation.ngc",
                   "nc_files/useful-subroutines.ngc", "nc_files/arcspiral.ngc",
                   "nc_files/tort.ngc", "nc_files/3dtest.ngc", "nc_files/plasmatest.ngc",
                   "trajectory-planner/arc-feed/full_yz.ngc",
                   "trajectory-planner/performance/contour.ngc"]


@pytest.mark.parametrize("rel", CORPUS_AGREEING)
def test_corpus_programs_move_as_linuxcncs(rel):
    """benchmarks.differential on a few of the corpus's programs (all of them: the
    command, in docs/results.md): every canonical motion the same, offsets applied."""
    from benchmarks.differential import CORPUS, compare
    if not (CORPUS / rel).is_file():
        pytest.skip("corpus not present")
    row = compare(CORPUS / rel, CORPUS)
    assert row["outcome"] == "both run: motion agrees", row
    assert row["agree"] == row["motions"][0] == row["motions"][1] > 0


def _compensated_program(rng, plane: int = 17) -> str:
    """A random G41/G42 path of lines and R arcs, some moving the plane's normal axis, in
    and out. In G18 the plane's axes are Z and X (written in place of X and Y) and the
    tool a G41.1/G42.1 diameter with a random lathe orientation (L0–L9), in a work
    system rotated at random."""
    side = rng.choice(['G41', 'G42'])
    if plane == 18:
        head = [f"G10 L2 P1 X{rng.uniform(-5, 5):.3f} R{rng.choice([0, 0, 15, -40]):g}",
                "G18", f"{side}.1 D{rng.uniform(0.5, 6):.3f} L{rng.randint(0, 9)}"]
    else:
        head = [f"{side} D{rng.randint(1, 20)}"]
    lines = ["G21 F300", "G0 X-30 Y-30 Z2", *head, "G1 X0 Y0"]
    x = y = 0.0
    for _ in range(rng.randint(3, 9)):
        if rng.random() < 0.35:
            ex, ey = x + rng.uniform(-20, 20), y + rng.uniform(-20, 20)
            chord = math.hypot(ex - x, ey - y)
            r = max(rng.uniform(3, 15), chord / 2 * rng.uniform(1.05, 2.0))
            lines.append(f"{rng.choice(['G2', 'G3'])} X{ex:.3f} Y{ey:.3f} R{r:.3f}")
            x, y = ex, ey
        else:
            x, y = x + rng.uniform(-25, 25), y + rng.uniform(-25, 25)
            z = f" Z{rng.uniform(-2, 0):.3f}" if rng.random() < 0.2 else ""
            lines.append(f"G1 X{x:.3f} Y{y:.3f}{z}")
    text = "\n".join(lines + ["G40", "G0 X-30 Y-30", "M2"]) + "\n"
    if plane == 18:  # (X, Y, Z) → (Z, X, Y): the XY path drawn in the XZ plane
        text = re.sub(r"(?<=[ \n])([XYZ])(?=-?[\d.])",
                      lambda m: {"X": "Z", "Y": "X", "Z": "Y"}[m.group(1)], text)
    return text


@pytest.mark.parametrize("plane, seed", [(17, 20261222), (18, 20261225)])
def test_random_compensated_paths_move_or_are_refused_as_linuxcncs(tmp_path, plane, seed):
    """40 random paths (seeded) in each plane: each moves as rs274's, to its 4 decimals,
    or both refuse it with the same message (a gouge, a tool too large for an arc)."""
    import random
    rng = random.Random(seed)
    ran = refused = 0
    for n in range(40):
        theirs, ours = _both(tmp_path, _compensated_program(rng, plane))
        if theirs.error is not None:
            assert ours.error is not None and theirs.error.split(":")[0] in ours.error, n
            refused += 1
        else:
            assert ours.error is None, (n, ours.error)
            assert len(theirs.motions) == len(ours.motions), n
            ran += 1
        for t, o in zip(theirs.motions, ours.motions):
            assert t.agrees(o), (n, t.describe(), o.describe())
    assert ran >= 20 and refused >= 3, (ran, refused)  # (both kinds were checked)


AS_LINUXCNC = {f"{kind}-{name}": text for kind, table in (
    ("rotated", ROTATED), ("tools", TOOLED), ("fanuc", SUBPROGRAMS),
    ("compensated", COMPENSATED)) for name, text in table.items()}


@pytest.mark.parametrize("name", sorted(AS_LINUXCNC))
def test_rotated_systems_tools_subprograms_and_compensation_move_as_linuxcncs(tmp_path, name):
    """Every motion as rs274's, offsets applied (benchmarks.differential's comparison)."""
    _agree(*_both(tmp_path, AS_LINUXCNC[name]))
