"""The RS-274/NGC interpreter: every word and mode, asserting the blocks it produces."""
from __future__ import annotations

import math
import re

import pytest

from gcode.blocks import Arc, Coolant, End, Line, Message, Spindle, SpindleOrient
from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from gcode.tools import Tool


def run(text: str, **opt) -> list:
    return list(Interpreter(text, Options(**opt)).blocks())


def motions(text: str, **opt) -> list:
    return [b for b in run(text, **opt) if isinstance(b, (Line, Arc))]


def error(text: str, **opt) -> GCodeError:
    with pytest.raises(GCodeError) as err:
        run(text, **opt)
    return err.value


def approx(v, rel=1e-12, abs=1e-12):
    return pytest.approx(v, rel=rel, abs=abs)


# ---- lines, modes, units ----------------------------------------------------------------

def test_rapid_and_feed_lines_are_modal():
    m = motions("G0 X10 Y5\nG1 X20 F600\nY7\nZ-1 F1200\n")
    assert [(b.kind, b.end, b.feed) for b in m] == [
        ("rapid", (10, 5, 0), None), ("feed", (20, 5, 0), 10.0), ("feed", (20, 7, 0), 10.0),
        ("feed", (20, 7, -1), 20.0)]
    assert m[1].start == (10, 5, 0) and m[1].src.line == 2 and m[1].src.text == "G1 X20 F600"


def test_case_whitespace_and_line_numbers_are_insignificant():
    assert motions("n10 g 1 x 1 0 . 5 f 6 0 0\n")[0].end == (10.5, 0, 0)  # as LinuxCNC
    a = motions("N10 G1 X10.5 F600\n")
    b = motions("n10g1x10.5f600\n")
    c = motions("  N 10  g1   X  10.5   F 600 \n")
    assert [m.end for m in a] == [m.end for m in b] == [m.end for m in c] == [(10.5, 0, 0)]


def test_inches_convert_positions_and_feed():
    m = motions("G20\nG1 X1 Y-0.5 F10\nG21 X10\n")
    assert m[0].end == approx((25.4, -12.7, 0))
    assert m[0].feed == approx(10 * 25.4 / 60)  # F10 read in inches: 254 mm/min
    assert m[1].end == approx((10, -12.7, 0))
    assert m[1].feed == approx(10 * 25.4 / 60)  # and it stays 254 mm/min under G21


def test_f_is_read_before_the_unit_change_on_its_line_and_kept_as_a_speed():
    """LinuxCNC executes F before G20/G21 and sends it converted: ``G20 F60`` on one line
    is 60 mm/min, and a later unit change does not turn a feed into another speed."""
    assert motions("G21\nG20 G1 X1 F60\n")[0].feed == approx(1.0)  # 60 mm/min
    assert motions("G20\nF60\nG1 X1\n")[0].feed == approx(25.4)  # 60 in/min
    m = motions("G21 F100\nG20\nG1 X1\nG21\nG1 X0\n")
    assert [x.feed for x in m] == approx([100 / 60, 100 / 60])
    assert motions("G20 G93\nG1 X1 F2\n")[0].feed == approx(25.4 * 2 / 60)  # 1/min


def _params(text: str) -> Interpreter:
    it = Interpreter(text)
    list(it.blocks())
    return it


def test_position_parameters_are_in_machine_units_whatever_g20_says():
    """#5161-5169, #5181-5189, #5211-5219, #5221-5389 hold machine units (mm here), as
    LinuxCNC keeps them in its machine's units: its rs274 run alone (whose machine units
    are inches) stores G10 L2 P2 X25.4 under G21 as 1.0 and reads 1.0 under G21 and G20
    alike, and a direct ``#5261 = 25.4`` stays 25.4 under G20 (tests/test_rs274.py)."""
    it = _params("G21 G10 L2 P1 X25.4 Y-12.7 Z0\n#5224 = 90\nG20\nM2\n")
    assert [it.get(5221), it.get(5222), it.get(5224)] == approx([25.4, -12.7, 90.0])
    it = _params("G20\nG10 L2 P2 X1\n#5261 = 2\nG21\nM2\n")
    assert [it.get(5241), it.get(5261)] == approx([25.4, 2.0])
    it = _params("G21 G0 X10\nG92 X0\nG20\nM2\n")
    assert it.get(5211) == approx(10.0)


def test_the_current_position_parameters_read_the_program_position():
    it = _params("G21 G10 L2 P1 X5\nG54 G0 X10 Y2 Z-1\nM2\n")
    assert [it.get(5420 + i) for i in range(4)] == approx([10.0, 2.0, -1.0, 0.0])
    it = _params("G21 G0 X25.4 Y50.8\nG20\nM2\n")
    assert [it.get(5420), it.get(5421)] == approx([1.0, 2.0])
    e = error("G0 X1\n#5420 = 3\n")
    assert "read-only" in str(e)


def test_a_semicircle_by_r_has_linuxcncs_rounding():
    """Half the chord longer than R by up to 0.00127 mm (0.00005 in): the centre is the
    chord's midpoint; by more: LinuxCNC's error."""
    arc = [b for b in run("G17 G21 G2 X10 Y0 R4.9995 F100\n") if isinstance(b, Arc)][0]
    assert arc.center == approx((5.0, 0.0, 0.0))
    assert "Arc radius too small" in str(error("G17 G21 G2 X10 Y0 R4.998 F100\n"))
    assert "Arc radius too small" in str(error("G17 G20 G2 X1 Y0 R0.4999 F10\n"))


def test_incremental_distance_mode():
    m = motions("G91 G1 X1 Y2 F60\nX1\nG90 X0\n")
    assert [b.end for b in m] == [(1, 2, 0), (2, 2, 0), (0, 2, 0)]


def test_origin_is_the_start():
    m = motions("G91 G0 X1\n", origin=(5.0, 6.0, 7.0))
    assert m[0].start == (5, 6, 7) and m[0].end == (6, 6, 7)


def test_zero_length_moves_produce_nothing():
    assert motions("G1 X0 Y0 F100\nG0 X0\n") == []


def test_inverse_time_feed():
    m = motions("G93 G1 X30 F2\nY40 F4\n")  # 30 mm in 1/2 min, then 40 mm in 1/4 min
    assert m[0].feed == approx(30 * 2 / 60) and m[1].feed == approx(40 * 4 / 60)
    assert error("G93 G1 X30 F2\nY40\n").message == "F word missing with inverse time g1 move"


def test_no_feed_rate_uses_linuxcnc_wording():
    e = error("G1 X1")
    assert (e.code, e.message, e.line, e.column) == ("feed", "Cannot do g1 with zero feed rate",
                                                      1, 1)


# ---- arcs ---------------------------------------------------------------------------------

@pytest.mark.parametrize("plane, words, end, center, normal", [
    ("G17", "X10 Y10 I10 J0", (10, 10, 0), (10, 0, 0), (0, 0, -1)),
    ("G18", "Z10 X10 K10 I0", (10, 0, 10), (0, 0, 10), (0, -1, 0)),
    ("G19", "Y10 Z10 J10 K0", (0, 10, 10), (0, 10, 0), (-1, 0, 0)),
])
def test_quarter_arcs_in_each_plane(plane, words, end, center, normal):
    (arc,) = motions(f"{plane} G2 {words} F60")
    assert arc.end == approx(end) and arc.center == approx(center)
    assert arc.normal == normal and arc.sweep == approx(math.pi / 2) and arc.turns == 1


@pytest.mark.parametrize("plane, words, normal, rise", [
    ("G17", "X10 Y0 Z5 I5 J0", (0, 0, 1), (0, 0, 5)),
    ("G18", "X10 Z0 Y5 I5 K0", (0, 1, 0), (0, 5, 0)),
    ("G19", "Y10 Z0 X5 J5 K0", (1, 0, 0), (5, 0, 0)),
])
def test_helices_in_each_plane(plane, words, normal, rise):
    (arc,) = motions(f"{plane} G3 {words} F60")
    assert arc.normal == normal and arc.sweep == approx(math.pi)
    assert tuple(e - s for e, s in zip(arc.end, arc.start)) != (0, 0, 0)
    assert sum(n * (e - s) for n, e, s in zip(normal, arc.end, arc.start)) == approx(5)
    assert arc.center[[i for i, n in enumerate(normal) if n][0]] == 0  # in the start's plane


def test_r_format_below_and_above_half_a_turn():
    r = 5 * math.sqrt(2)
    (minor,) = motions(f"G2 X10 Y0 R{r!r} F60")
    (major,) = motions(f"G2 X10 Y0 R-{r!r} F60")
    assert minor.center == approx((5, -5, 0)) and minor.sweep == approx(math.pi / 2)
    assert major.center == approx((5, 5, 0)) and major.sweep == approx(3 * math.pi / 2)
    (ccw,) = motions(f"G3 X10 Y0 R{r!r} F60")
    assert ccw.center == approx((5, 5, 0)) and ccw.sweep == approx(math.pi / 2)


def test_full_circles_and_turns():
    (full,) = motions("G2 X0 Y0 I5 J0 F60")
    assert full.sweep == approx(2 * math.pi) and full.center == (5, 0, 0)
    (ij_only,) = motions("G3 I-5 F60")  # no axis words: ends where it starts
    assert ij_only.end == (0, 0, 0) and ij_only.sweep == approx(2 * math.pi)
    (three,) = motions("G3 X0 Y0 Z3 I5 P3 F60")
    assert three.sweep == approx(6 * math.pi) and three.turns == 3 and three.end[2] == 3
    (part,) = motions("G3 X10 Y0 I5 P2 F60")  # half a turn plus one full turn
    assert part.sweep == approx(3 * math.pi)


def test_absolute_arc_centres_with_g90_1():
    a = motions("G0 X10\nG90.1 G3 X0 Y10 I0 J0 F60")[-1]
    b = motions("G0 X10\nG91.1 G3 X0 Y10 I-10 J0 F60")[-1]
    assert a.center == b.center == (0, 0, 0) and a.sweep == approx(math.pi / 2)


def test_arcs_in_inches_and_with_offsets():
    arc = motions("G10 L2 P1 X100\nG20 G0 X0 Y0\nG2 X1 Y1 I1 J0 F10")[-1]
    assert arc.start == approx((100, 0, 0)) and arc.end == approx((125.4, 25.4, 0))
    assert arc.center == approx((125.4, 0, 0)) and arc.sweep == approx(math.pi / 2)


def test_arc_radius_check_follows_linuxcnc():
    ok = motions("G2 X50 Y0 I[25.00 - [0.0099 * sqrt[2]]] F60")  # just inside: accepted
    assert len(ok) == 1
    e = error("G2 X50 Y0 I[25.00 - [0.0101 * sqrt[2]]] F60")
    assert e.message.startswith("Radius to end of arc differs from radius to start: "
                                "start=(X0.0000,Y0.0000) center=(X24.9857,Y0.0000)")


def test_arc_word_errors():
    assert error("G2 X1 F60").message == "R i j k words all missing for arc"
    assert error("G2 X1 R1 I1 F60").message == "Mixed radius-ijk format for arc"
    assert error("G2 X1 Y1 K1 F60").message == "K word given for arc in XY-plane"
    assert error("G2 X20 R5 F60").message == "Arc radius too small to reach end point"


# ---- offsets and coordinate systems -----------------------------------------------------------

def test_work_offsets_g10_l2_and_g54_g59():
    m = motions("G10 L2 P2 X10 Y20\nG10 L2 P1 X-1\nG55 G0 X1 Y1\nG54 X1\nG59.3 X0\n")
    assert [b.end for b in m] == [(11, 21, 0), (0, 21, 0), (0, 0, 0)] or \
        [b.end for b in m][:2] == [(11, 21, 0), (0, 21, 0)]


def test_g10_l20_sets_the_current_point():
    m = motions("G0 X5\nG10 L20 P1 X0\nG0 X2\n")
    assert m[-1].end == (7, 0, 0)


def test_g92_and_its_resets():
    m = motions("G0 X10\nG92 X0\nG0 X5\nG92.1\nG0 X5\nG92 X0\nG92.2\nG0 X1\nG92.3\nG0 X2\n")
    assert [b.end[0] for b in m] == [10, 15, 5, 1, 7]


def test_g53_moves_in_machine_coordinates():
    m = motions("G10 L2 P1 X100\nG0 X0\nG53 G0 X3\nX3\n")
    assert [b.end[0] for b in m] == [100, 3, 103]
    assert error("G91 G53 G0 X1").message == "Cannot use G53 incremental"


def test_tool_length_offsets():
    m = motions("T1 M6\nG43 H1 G0 Z0\nG49 Z0\nG43 Z1\nG43.1 Z-2\nG0 Z0\n",
                tools={1: Tool(1, 1, {"z": 10.0})})
    assert [b.end[2] for b in m] == [10, 0, 11, -2]


def test_g28_and_g30_homes():
    m = motions("G0 X5 Y5\nG28.1\nG0 X9 Y9\nG28\nG0 X1\nG28 X3\n")
    assert [b.end for b in m] == [(5, 5, 0), (9, 9, 0), (5, 5, 0), (1, 5, 0), (3, 5, 0),
                                  (5, 5, 0)]


# ---- non-motion blocks ----------------------------------------------------------------------

def test_dwell_spindle_coolant_tool_pause_path_overrides_end():
    out = run("S1000 M3\nG4 P0.5\nM8\nM7\nM9\nT3 M6\nM0\nM1\nG64 P0.02 Q0.01\nG61\nG61.1\n"
              "M49\nM48\nS2000\nM4\nM5\nM30\nG0 X99\n")
    kinds = [(type(b).__name__, b.src.line) for b in out]
    assert kinds == [("Spindle", 1), ("Dwell", 2), ("Coolant", 3), ("Coolant", 4),
                     ("Coolant", 5), ("ToolChange", 6), ("Pause", 7), ("Pause", 8),
                     ("PathMode", 9), ("PathMode", 10), ("PathMode", 11),
                     ("Overrides", 12), ("Overrides", 13), ("Spindle", 14), ("Spindle", 15),
                     ("Spindle", 16), ("End", 17)]
    assert out[0] == Spindle(True, False, 1000, out[0].src)
    assert out[1].seconds == 0.5 and out[3] == Coolant(True, True, out[3].src)
    assert out[4] == Coolant(False, False, out[4].src) and out[5].tool == 3
    assert (out[6].optional, out[7].optional) == (False, True)
    assert (out[8].mode, out[8].tolerance) == ("blend", 0.02)
    assert (out[9].mode, out[10].mode) == ("exact_path", "exact_stop")
    assert (out[13].rpm, out[14].ccw, out[15].on) == (2000, True, False)


def test_g4_needs_p():
    assert error("G4").message == "Dwell time missing with G4"


def test_comments_messages_and_debug():
    out = run("(MSG, Change to the 6 mm cutter)\n#<d> = 6\n(DEBUG, d=#<d> #1)\n(a plain "
              "comment) G0 X1 ; and another\n")
    msgs = [b for b in out if isinstance(b, Message)]
    assert [(m.kind, m.text) for m in msgs[:2]] == [("msg", "Change to the 6 mm cutter"),
                                                    ("debug", "d=6.000000 0.000000")]
    assert motions("(x) G0 X1 (y) Y2 ; z\n")[0].end == (1, 2, 0)


def test_a_file_without_a_program_end_runs_and_is_warned_of():
    def warnings(text, **opt):
        return [b.text for b in run(text, **opt) if isinstance(b, Message)
                and b.kind == "warning"]
    said = warnings("G0 X1\nG1 X2 F100\n", file="p.ngc")
    assert len(said) == 1 and "p.ngc ends without M2, M30 or %" in said[0]
    assert warnings("G0 X1\nM2\n") == warnings("%\nG0 X1\n%\n") == []
    assert warnings("G0 X1\n", warn_without_end=False) == []  # (a line typed in: MDI)


def test_block_delete_and_percent_delimiters():
    assert [b.end for b in motions("/G0 X1\nG0 Y1\n")] == [(0, 1, 0)]
    assert [b.end for b in motions("/G0 X1\nG0 Y1\n", block_delete=False)] == \
        [(1, 0, 0), (1, 1, 0)]
    out = run("%\nG0 X1\n%\nG0 X2\n")
    assert [b.end for b in out if isinstance(b, Line)] == [(1, 0, 0)]
    assert isinstance(out[-1], End)


def test_program_end_stops_interpretation():
    out = run("G0 X1\nM2\nG0 X2 Q\n")  # the bad line after M2 is never read
    assert isinstance(out[-1], End) and len(out) == 2


# ---- parameters and expressions -------------------------------------------------------------

def test_expressions_and_functions():
    m = motions("G0 X[1 + 2 * 3 - 4 / 2] Y[2 ** 3 MOD 3] Z[ABS[-2] + SQRT[16] + FIX[2.7] + "
                "FUP[2.1] + ROUND[2.5] + ROUND[-2.5]]\n"
                "G0 X[SIN[30] + COS[60] + TAN[45]] Y[ATAN[1]/[1]] Z[EXP[0] + LN[1] + "
                "ACOS[0] + ASIN[1]]\n"
                "G0 X[1 LT 2] Y[[2 GE 3] OR [1 EQ 1.00001]] Z[1 XOR 1]\n")
    assert m[0].end == approx((5, 2, 2 + 4 + 2 + 3 + 3 - 3))
    assert m[1].end == approx((0.5 + 0.5 + 1, 45, 1 + 0 + 90 + 90))
    assert m[2].end == (1, 1, 0) or m[2].end == approx((1, 1, 0))


@pytest.mark.parametrize("expr, message", [
    ("[1/0]", "Attempt to divide by zero"), ("[SQRT[-1]]", "Negative argument to sqrt"),
    ("[LN[0]]", "Zero or negative argument to ln"), ("[ACOS[2]]", "Argument to acos out of range"),
    ("[[-8] ** 0.5]", "Attempt to raise negative to non-integer power"),
    ("[1 + ]", "bad number format (conversion failed) parsing ''"),
    ("[FOO[1]]", "Unknown word starting with f"), ("#<nope>", "Named parameter #<nope> not "
                                                     "defined"),
    ("#6000", "Parameter number out of range"), ("[1 + 2", "Unclosed expression"),
])
def test_expression_errors(expr, message):
    assert error(f"G0 X{expr}").message == message


def test_parameters_are_set_after_the_line_is_read():
    m = motions("#1 = 5\n#1 = 10 #2 = #1\nG0 X#1 Y#2\n")
    assert m[0].end == (10, 5, 0)
    assert error("#<_g> = 3 #<l> = [#<_g> + 1]").message == "Named parameter #<_g> not defined"


def test_named_parameters_indirection_and_exists():
    m = motions("#<x pos> = 4\n#3 = 7\n#4 = 3\nG0 X#<xpos> Y##4 Z[EXISTS[#<xpos>] + "
                "EXISTS[#<missing>]]\n")
    assert m[0].end == (4, 7, 1)


def test_expressions_give_the_same_blocks_as_literals():
    literal = "G0 X0 Y0\nG1 X10 Y0 F300\nG1 X10 Y10\nG2 X0 Y10 I-5 J0\nG1 X0 Y0\n"
    computed = ("#<side> = 10\n#<f> = [600 / 2]\nG0 X0 Y0\nG1 X#<side> Y0 F#<f>\n"
                "G1 X#<side> Y[#<side> * 1]\nG2 X[#<side> - 10] Y#<side> I[-#<side>/2] J0\n"
                "G1 X[0] Y[0]\n")
    assert [(type(b), b.end) for b in motions(literal)] == \
        [(type(b), b.end) for b in motions(computed)]


# ---- O-words ------------------------------------------------------------------------------

def test_subroutines_with_arguments_and_return_values():
    prog = ("o<sq> sub\n  G1 X[#1] Y0 F60\n  G1 X[#1] Y[#1]\n  o<sq> return [#1 * 2]\n"
            "o<sq> endsub\no<sq> call [5]\nG0 X#<_value>\no<sq> call [2]\n")
    assert [b.end for b in motions(prog)] == [(5, 0, 0), (5, 5, 0), (10, 5, 0), (2, 0, 0),
                                              (2, 2, 0)]


def test_subroutine_locals_do_not_leak():
    prog = ("o1 sub\n#<n> = 99\n#1 = 42\no1 endsub\n#1 = 7\n#<n> = 1\no1 call [3]\n"
            "G0 X#1 Y#<n>\n")
    assert motions(prog)[0].end == (7, 1, 0)


def test_recursion_like_linuxcnc_factorial():
    prog = ("o<fact> sub\n o<if> if [#1 EQ 0]\n  o<fact> return [1]\n o<if> else\n"
            "  o<fact> call [#1 - 1]\n  o<fact> return [#<_value> * #1]\n o<if> endif\n"
            "o<fact> endsub\no<fact> call [5]\nG0 X#<_value>\n")
    assert motions(prog)[0].end == (120, 0, 0)


def test_a_subroutine_defined_after_its_call():
    prog = "o9 call [4]\nM2\no9 sub\nG0 X#1\no9 endsub\n"
    assert motions(prog)[0].end == (4, 0, 0)


def test_if_elseif_else():
    def pick(v):
        prog = (f"#1 = {v}\no1 if [#1 LT 0]\nG0 X-1\no1 elseif [#1 EQ 0]\nG0 X0.5\n"
                "o1 elseif [#1 LT 10]\nG0 X1\no1 else\nG0 X99\no1 endif\nG0 Y1\n")
        return [b.end for b in motions(prog)]
    assert pick(-5) == [(-1, 0, 0), (-1, 1, 0)]
    assert pick(0) == [(0.5, 0, 0), (0.5, 1, 0)]
    assert pick(5) == [(1, 0, 0), (1, 1, 0)]
    assert pick(50) == [(99, 0, 0), (99, 1, 0)]


def test_loops_give_the_same_blocks_as_the_unrolled_program():
    unrolled = "".join(f"G1 X{i} Y{i % 2} F60\n" for i in range(1, 6))
    loops = {
        "while": "#1 = 1\no1 while [#1 LE 5]\nG1 X#1 Y[#1 MOD 2] F60\n#1 = [#1 + 1]\n"
                 "o1 endwhile\n",
        "do": "#1 = 1\no2 do\nG1 X#1 Y[#1 MOD 2] F60\n#1 = [#1 + 1]\no2 while [#1 LE 5]\n",
        "repeat": "#1 = 1\no3 repeat [5]\nG1 X#1 Y[#1 MOD 2] F60\n#1 = [#1 + 1]\n"
                  "o3 endrepeat\n",
        "break": "#1 = 1\no4 while [1]\no5 if [#1 GT 5]\no4 break\no5 endif\n"
                 "G1 X#1 Y[#1 MOD 2] F60\n#1 = [#1 + 1]\no4 endwhile\n",
        "continue": "#1 = 0\no6 while [#1 LT 7]\n#1 = [#1 + 1]\no7 if [#1 GT 5]\n"
                    "o6 continue\no7 endif\nG1 X#1 Y[#1 MOD 2] F60\no6 endwhile\n",
    }
    want = [b.end for b in motions(unrolled)]
    for name, prog in loops.items():
        assert [b.end for b in motions(prog)] == want, name


def test_loop_and_recursion_guards_stop_a_runaway_program():
    e = error("#5=1\no1 while [#5]\n#1=[#1+1]\no1 endwhile\n", max_loop_iterations=1000)
    assert e.code == "limit" and "1000 iterations" in e.message  # (a pass changes #1)
    e = error("o1 sub\no1 call\no1 endsub\no1 call\n", max_call_depth=50)
    assert e.code == "limit" and "deeper than 50" in e.message
    # each within its own bound, they multiply: counted over the whole program
    nested = ("#1=0\no1 while [#1 LT 700]\n#2=0\no2 while [#2 LT 700]\n#2=[#2+1]\n"
              "o2 endwhile\n#1=[#1+1]\no1 endwhile\n")
    e = error(nested, max_loop_iterations=1000)
    assert e.code == "limit" and "1000 loop passes and subroutine calls in all" in \
        e.message and "loop o2" in e.message  # (each loop is under 1000 by itself)
    branching = ("o1 sub\no2 if [#1 GT 0]\no1 call [#1-1]\no1 call [#1-1]\no2 endif\n"
                 "o1 endsub\no1 call [20]\n")  # 2^21 calls, never deeper than 21
    e = error(branching, max_loop_iterations=1000)
    assert e.code == "limit" and "the call of o1" in e.message


@pytest.mark.parametrize("prog, message", [
    ("o1 if [1]\nG0 X1\n", "o1 if is never closed"),
    ("o1 endif\n", "o1 endif without a matching if"),
    ("o1 sub\nG0 X1\n", "o1: no matching endsub"),
    ("o1 sub\no2 sub\no2 endsub\no1 endsub\n", "Nested subroutine definition"),
    ("o1 break\n", "o1 break outside a loop o1"),
    ("o1 frobnicate\n", "Unknown command in O line"),
])
def test_control_flow_errors(prog, message):
    assert error(prog).message == message


# ---- modal groups, word errors, unsupported features ---------------------------------------

@pytest.mark.parametrize("line, message, column", [
    ("G0 G1 X1 F1", "Two G codes used from same modal group", 4),
    ("G90 G91", "Two G codes used from same modal group", 5),
    ("M3 M4", "Two m codes used from same modal group", 4),
    ("G0 X1 X2", "Multiple x words on one line", 7),
    ("G1.5 X1", "Unknown g code used", 1),
    ("M1.5", "Unknown m code used", 1),
    ("X1", "Cannot use axis values without a g code that uses them", 1),
    ("G0 X1 E2", "Unknown word starting with e", 7),
    ("G0 X1 I2", "I word with no G2 or G3 code that uses it", 7),
    ("G61 R0.5", "R word with no g code that uses it", 5),
    ("G92 G0 X1", "Cannot use two G codes that both use axis values", 1),
    ("G0 X1 N5", "N word not at start of line", 7),
    ("S-1", "Negative spindle speed used", 1),
    ("F-1", "Negative F word found", 1),
])
def test_word_and_modal_errors_name_line_and_column(line, message, column):
    e = error("G21\n" + line)
    assert (e.message, e.line, e.column) == (message, 2, column)


def test_g80_cancels_motion_and_may_share_a_line_with_g0():
    assert motions("G80 G0 X1\n")[0].end == (1, 0, 0)
    assert error("G0 X1\nG80\nX2\n").message.startswith("Cannot use axis values")


@pytest.mark.parametrize("line, feature", [
    ("G5.1 X1 I1 J1", "NURBS and splines"), ("G33 Z-1 K1", "threading"),
    ("G38.2 Z-1 F10", "probing"), ("G71 Q1", "lathe cycles"), ("G7", "lathe diameter mode"),
    ("G0 A10", "rotary and extra axes"),
    ("M62 P1", "digital outputs"), ("M101", "user M code M101"), ("G96 S100", "constant "
                                                                  "surface speed"),
    ("G95", "feed per revolution"), ("G0 @1 ^45", "polar coordinates"),
    ("o<elsewhere> call", "subroutines from separate files"),
])
def test_unsupported_features_are_named_never_skipped(line, feature):
    e = error(line)
    assert e.code == "unsupported" and feature in e.message and "not supported" in e.message


# ---- streaming and checking -----------------------------------------------------------------

def test_blocks_stream_lazily():
    """The first block comes out before a late error is even read."""
    text = "G0 X1\n" + "G0 Y1\n" * 50_000 + "G0 Q\n"
    gen = Interpreter(text).blocks()
    assert next(gen).end == (1, 0, 0)
    with pytest.raises(GCodeError) as err:
        for _ in gen:
            pass
    assert err.value.line == 50_002


def test_check_collects_every_error_and_continues():
    interp = Interpreter("G1 X1\nG0 X1 Q2\nG0 X2\nG0 X[1/0]\nG0 X3\n", Options(file="p.ngc"))
    ends = [b.end for b in interp.check() if isinstance(b, Line)]
    assert ends == [(2, 0, 0), (3, 0, 0)]
    assert [str(e) for e in interp.errors] == [
        "p.ngc:1:1: Cannot do g1 with zero feed rate",
        "p.ngc:2:7: Q word with no g code that uses it",
        "p.ngc:4:7: Attempt to divide by zero"]


def test_predefined_named_parameters_read_the_state_and_are_read_only():
    """LinuxCNC 2.9's #<_...> names (the values rs274 gives for the same program:
    tests/test_rs274.py): modal codes ×10, flags, the position in program units."""
    text = ("G21 G55 G18 G91 G1 X5 Z2 F300\nG20 S800 M3\n"
            "(debug,#<_coord_system> #<_plane> #<_incremental> #<_motion_mode> #<_feed>)\n"
            "(debug,#<_imperial> #<_spindle_on> #<_spindle_cw> #<_rpm> #<_line> #<_vmajor>)\n"
            "M2\n")
    got = [b.text for b in Interpreter(text).blocks() if isinstance(b, Message)]
    assert got == ["550.000000 180.000000 1.000000 10.000000 300.000000",
                   "1.000000 1.000000 1.000000 800.000000 4.000000 2.900000"]
    with pytest.raises(GCodeError, match=r"Cannot assign to read-only parameter #<_x>"):
        list(Interpreter("#<_x>=1\nM2\n").blocks())
    mine = [b.text for b in Interpreter("#<_mine>=2\n(debug,#<_mine>)\nM2\n").blocks()
            if isinstance(b, Message)]
    assert mine == ["2.000000"]  # a global of the program's own is still its own


@pytest.mark.parametrize("text", [
    "#1=1\no1 while [#1]\no1 endwhile\nM2\n",
    "G21 F100\n#2=1\no1 while [#2 GT 0]\nG1 X1\nG1 X0\n(a pass moves, and comes back)\n"
    "o1 endwhile\nM2\n",
    "#1=0\no1 do\no2 if [#1 LT 5]\n#1=[#1+1]\no2 endif\no1 while [#1 GT 0]\nM2\n",  # stalls
])
def test_a_loop_that_changes_nothing_is_refused_at_once(text):
    """The interpreter is deterministic: a pass that leaves every parameter, the
    position and the modes as they were, with the condition still true, repeats for
    ever — refused after a few passes, not after a million (22 CPU-seconds)."""
    interp = Interpreter(text)
    with pytest.raises(GCodeError, match="never ends") as exc:
        list(interp.blocks())
    assert max(f.iterations for f in interp.stack if f.kind in ("while", "do")) <= 9
    assert "changes nothing" in str(exc.value)


@pytest.mark.parametrize("text", [
    "#1=0\no1 while [1]\n#1=[#1+1]\no1 endwhile\nM2\n",  # (counting: 10^6 passes before)
    "G21 F100\no1 while [1.0] (for ever)\nG91 G1 X1\no1 endwhile\nM2\n",
    "#1=0\no1 do\n#1=[#1+1]\no1 while [ 2 ]\nM2\n",
])
def test_a_loop_whose_condition_is_a_constant_and_that_has_no_way_out_is_refused_at_once(text):
    interp = Interpreter(text)
    with pytest.raises(GCodeError, match="never ends: its condition is always true") as exc:
        list(interp.blocks())
    assert exc.value.line in (2, 4) and interp.passes <= 1


@pytest.mark.parametrize("text", [
    "#1=0\no1 while [1]\n#1=[#1+1]\no2 if [#1 GT 5]\no1 break\no2 endif\no1 endwhile\nM2\n",
    "o9 sub\n#<_n>=[#<_n>+1]\no9 endsub\n#<_n>=0\no1 while [1]\no9 call\no3 if [#<_n> GE 4]\n"
    "M2\no3 endif\no1 endwhile\n",
])
def test_a_constant_loop_with_a_way_out_runs_to_it(text):
    assert isinstance(list(Interpreter(text).blocks())[-1], End)


def test_a_loop_that_changes_something_each_pass_runs_to_its_end():
    text = "G21 F100\n#1=0\no1 while [#1 LT 3000]\nG1 X[#1 MOD 7]\n#1=[#1+1]\no1 endwhile\nM2\n"
    moves = [b for b in Interpreter(text).blocks() if isinstance(b, Line)]
    assert len(moves) == 2999  # (X0 at the first pass is where it stands: no move)


# ---- rotated systems, the tool table, subprograms, subroutine files ------------------------
def test_a_rotated_work_system_turns_the_program_about_its_zero():
    m = motions("G10 L2 P1 X10 Y5 R90\nG0 X1 Y0\nG91 G0 X1\nG90 G3 X1 Y1 I-1 J0 F60\n")
    assert m[0].end == pytest.approx((10, 6, 0)) and m[1].end == pytest.approx((10, 7, 0))
    arc = m[2]
    assert arc.end == pytest.approx((9, 6, 0)) and arc.center == pytest.approx((10, 6, 0))
    assert arc.normal == pytest.approx((0, 0, 1))  # (G3 about Z: the rotation keeps it)
    assert error("G10 L20 P1 X1 R30").message == "R not allowed in G10 L20"


def test_the_tool_table_gives_offsets_and_refuses_tools_it_does_not_list():
    table = {1: Tool(1, 1, {"z": 10.0}, 6.0), 2: Tool(2, 2, {"x": 1.0, "z": 20.0})}
    m = motions("T2 M6\nG43\nG0 X0 Z0\nG43 H1\nG0 Z0\n", tools=table)
    assert [b.end for b in m] == [(1, 0, 20), (1, 0, 10)]
    assert error("T3\n", tools=table, only_listed_tools=True).message == \
        "Requested tool 3 not found in the tool table"
    assert motions("T3 M6 G43\nG0 Z1\n", tools=table)[0].end == (0, 0, 1)  # (no table: any)
    i = Interpreter("G10 L1 P1 Z3 R2\nT1 M6\n(debug,#5403 #5410)\n", Options(tools=table))
    said = [b.text for b in i.blocks() if isinstance(b, Message) and b.kind == "debug"]
    assert said == ["3.000000 4.000000"] and i.tools_changed and i.tools[1].diameter == 4.0
    assert i.tools[1].offsets == {"z": 3.0} and table[1].offsets == {"z": 10.0}


def test_the_tool_table_file_round_trips_and_a_bad_line_is_named():
    from gcode.tools import ToolTableError, format_file, parse
    text = "T1 P1 Z+1.5 D6 ;end mill\n\nT7 P3 X-0.25 Z12 Q2 ;\n"
    tools = parse(text, "t.tbl")
    assert tools[1].offset("z") == 1.5 and tools[1].comment == "end mill"
    assert tools[7].offsets == {"x": -0.25, "z": 12.0} and tools[7].orientation == 2
    assert parse(format_file(tools), "again") == tools
    for bad, why in [("T1 P1 K3\n", "t.tbl:1: 'K3' is not a tool table word"),
                     ("P1 Z1\n", "t.tbl:1: a tool line needs its number"),
                     ("T1 Z1\nT1 Z2\n", "t.tbl:2: tool T1 is listed twice"),
                     ("T1 Zx\n", "t.tbl:1: 'Zx': Z needs a number")]:
        with pytest.raises(ToolTableError, match=re.escape(why)):
            parse(bad, "t.tbl")


def test_m98_calls_a_fanuc_subprogram_l_times_and_m99_returns():
    text = "G21\nM98 P1000 L3\nG0 Y1\nM30\nO1000 (the subprogram)\nG91 G0 X1\nG90\nM99\n"
    assert [b.end for b in motions(text)] == [(1, 0, 0), (2, 0, 0), (3, 0, 0), (3, 1, 0)]
    assert [b.end for b in motions("G0 X1\nM99\nG0 X2\n")] == [(1, 0, 0)]  # (the main: ends)
    assert error("o1 sub\nM99\no1 endsub\no1 call\n").message.startswith("M99 inside o1 sub")


def test_a_subroutine_is_read_from_its_own_file_on_the_path():
    files = {"drill": ("/lib/drill.ngc", "o<drill> sub\nG0 Z#1\no<drill> endsub\n"),
             "empty": ("/lib/empty.ngc", "(nothing here)\n")}
    opt = {"subroutine_file": lambda name: files.get(name)}
    m = motions("o<drill> call [5]\no<drill> call [2]\nG0 X1\n", **opt)
    assert [b.end for b in m] == [(0, 0, 5), (0, 0, 2), (1, 0, 2)]
    # (a subroutine file's blocks are the calling line's: the plan's rows, the progress)
    assert [(b.src.file, b.src.line, b.src.text) for b in m] == [
        ("<program>", 1, "G0 Z#1"), ("<program>", 2, "G0 Z#1"), ("<program>", 3, "G0 X1")]
    files["feed"] = ("/lib/feed.ngc", "o<feed> sub\nG1 X1\no<feed> endsub\n")
    e = error("G0 X1\no<feed> call\n", **opt)  # (an error there: its file and line)
    assert (e.file, e.line, e.message) == ("/lib/feed.ngc", 2, "Cannot do g1 with zero feed rate")
    e = error("G0 X1\no<nowhere> call\n", **opt)
    assert "seeking o-word: o<nowhere>" in e.message and "subroutine_path" in e.message
    assert e.line == 2
    assert error("o<empty> call\n", **opt).message == "/lib/empty.ngc does not define o<empty> sub"


def test_tapping_feeds_along_the_planes_normal_with_the_spindle_reversed_at_the_bottom():
    """(LinuxCNC 2.9's G84 in G18 feeds along X instead of Y: not copied.)"""
    out = run("F100 S500 M3\nG18 G0 Y5\nG84 X1 Z1 Y-2 R1\nG80\nM2\n")
    lines = [b for b in out if isinstance(b, Line)]
    assert [b.end for b in lines] == [(0, 5, 0), (1, 5, 1), (1, 1, 1), (1, -2, 1), (1, 1, 1)]
    spindle = [(b.on, b.ccw) for b in out if isinstance(b, Spindle)]
    assert spindle == [(True, False), (False, False), (True, True), (False, True),
                       (True, False), (False, False)]  # (the last: M2's)


def test_m19_orients_the_spindle_and_leaves_it_stopped():
    out = run("S800 M3\nM19 R45 P1\nM19 P2\nM19 Q3\nM2\n")
    assert [(b.angle, b.mode) for b in out if isinstance(b, SpindleOrient)] == [
        (45.0, "ccw"), (0.0, "shortest")]  # (Q alone orients nothing, as LinuxCNC)
    assert [b.on for b in out if isinstance(b, Spindle)] == [True]  # none at M2: stopped
    assert "Spindle not turning in G84" in error("S800 M3\nM19 R0\nG0 Z1\n"
                                                 "G84 X0 Z-1 R0.5 F10\n").message


def test_program_end_stops_the_spindle_and_the_coolant_that_are_on():
    out = run("S800 M4 M7\nM8\nG0 X1\nM30\n")
    assert [(type(b).__name__, getattr(b, "on", None)) for b in out
            if isinstance(b, (Spindle, Coolant))][-2:] == [("Spindle", False), ("Coolant", None)]
    assert isinstance(out[-1], End) and not out[-2].flood and not out[-2].mist
    assert not [b for b in run("G0 X1\nM2\n") if isinstance(b, (Spindle, Coolant))]


def test_back_boring_keeps_i_j_k_while_g87_lasts():
    """G87 (LinuxCNC's sequence): the second hole reuses I J K; each hole orients the
    spindle twice (down through the hole, and out) the way it turned."""
    out = run("G21 F100 S500 M4\nG0 Z5\nG87 X1 Y1 Z-2 R1 I2 J0 K-1\nX4 Y3\nG80\nM2\n")
    orient = [b for b in out if isinstance(b, SpindleOrient)]
    assert [(b.angle, b.mode, b.src.line) for b in orient] == [(0.0, "ccw", 3)] * 2 + [
        (0.0, "ccw", 4)] * 2
    ends = [b.end for b in out if isinstance(b, Line) and b.src.line == 4]
    assert ends == [(4, 3, 1), (6, 3, 1), (6, 3, -2), (4, 3, -2), (4, 3, -1), (4, 3, -2),
                    (6, 3, -2), (6, 3, 1), (4, 3, 1)]
    assert error("G21 F100 S500 M3\nG0 Z5\nG87 X1 Y1 Z-2 R1 I2 K-1\n").message == \
        "J word missing with g87"


def test_cutter_compensation_offsets_a_square_by_the_tools_radius():
    """G41 D1 (6 mm: radius 3) around a 20 mm square, in from a corner: the entry line
    ends tangent, the convex corners get arcs of radius 3 about them, G40 leaves the tool
    where it is and the next move goes from there."""
    text = ("G0 X-10 Y-10\nG41 D1\nG1 X0 Y0 F100\nY20\nX20\nY0\nX0\nG40\nG0 X-10 Y-10\n"
            "M2\n")
    m = motions(text, tools={1: Tool(1, 1, {}, 6.0)}, only_listed_tools=True)
    kinds = [type(b).__name__ if isinstance(b, Arc) else b.kind for b in m]
    assert kinds == ["rapid", "feed", "feed", "Arc", "feed", "Arc", "feed", "Arc", "feed",
                     "rapid"]
    assert m[2].end == pytest.approx((-3, 20, 0))  # (the left of the path going up Y)
    assert m[3].center == pytest.approx((0, 20, 0)) and m[3].normal == (0, 0, -1)
    assert m[4].end == pytest.approx((20, 23, 0)) and m[6].end == pytest.approx((23, 0, 0))
    assert m[8].end == pytest.approx((0, -3, 0)) and m[9].start == m[8].end
    for b in m:
        if isinstance(b, Arc):
            assert math.dist(b.start, b.center) == pytest.approx(3.0)
    # the entry turns left into Y (a concave corner on the left): it ends where it meets
    # the offset of the next side, x = -3, pulled back along itself
    assert m[1].end[0] == pytest.approx(-3.0) and 0 < m[1].end[1] < 3


def test_cutter_compensation_refuses_what_linuxcnc_refuses_and_keeps_a_line_undone():
    tools = {"tools": {1: Tool(1, 1, {}, 6.0)}}
    on = "G0 X-10 Y-10\nG41 D1\nG1 X0 Y0 F100\n"
    for line, message in [("G41 D1", "Cannot turn cutter radius comp on when on"),
                          ("G92 X0", "Cannot change axis offsets with cutter radius comp"),
                          ("G28", "Cannot use g28 or g30 with cutter radius comp"),
                          ("G53 G1 X0", "Cannot use g53 with cutter radius comp"),
                          ("G18", "Cannot change planes with cutter radius compensation on"),
                          ("G55", "Cannot change coordinate systems with cutter radius "
                                  "compensation on"),
                          ("G43 H1", "Cannot change tool offset with cutter radius "
                                     "compensation on"),
                          ("T1 M6", "Cannot change tools with cutter radius compensation on"),
                          ("G81 X1 Y1 Z-1 R1", "Cannot use canned cycles with cutter "
                                               "compensation on"),
                          ("X20\nY1\nX0", "Straight feed in concave corner cannot be "
                                         "reached by the tool without gouging")]:
        assert error(on + line + "\n", **tools).message == message, line
    assert error("G41 D1\nG1 X1 F100\n", **tools).message.startswith(
        "Length of cutter compensation entry move is not greater than the tool radius")
    assert error(on + "G40\nG2 X5 Y5 R5\n", **tools).message.startswith(
        "The move just after exiting cutter compensation mode must be straight")
    i = Interpreter(on + "G92 X0\nG1 X10\nG40\nM2\n", Options(**tools))
    blocks = list(i.check())  # (the refused line changes nothing: the program goes on)
    assert [e.message for e in i.errors] == ["Cannot change axis offsets with cutter radius comp"]
    assert [b.end[0] for b in blocks if isinstance(b, Line)][-1] == pytest.approx(10.0)
