"""Property-based fuzzing: random and mutated programs never raise anything but GCodeError,
and never hang (loops are bounded; hypothesis bounds each case in time)."""
from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from tests.conftest import EXAMPLES

TOKENS = ["G0", "G1", "G2", "G3", "G4", "G17", "G18", "G19", "G20", "G21", "G90", "G91",
          "G90.1", "G91.1", "G92", "G92.1", "G53", "G54", "G55", "G10 L2 P1", "G10 L20 P2",
          "G28", "G30", "G43 H1", "G49", "G61", "G64 P0.1", "G93", "G94", "M3", "M5", "M6",
          "M8", "M9", "M0", "M2", "M30", "X", "Y", "Z", "I", "J", "K", "R", "F", "P", "S", "T",
          "1", "-2.5", ".5", "0", "[1+2]", "[#1*2]", "#1", "#<a>", "#<_b>", "#1=", "#<a>=",
          "(msg,hi)", "(", ")", "[", "]", ";", "o1 if [1]", "o1 endif", "o2 while [#1 LT 3]",
          "o2 endwhile", "#1=[#1+1]", "o3 sub", "o3 endsub", "o3 call [1]", "o4 do",
          "o4 while [0]", "o5 repeat [2]", "o5 endrepeat", "o2 break", "SIN[30]", "ATAN[1]/[2]",
          "EXISTS[#<a>]", "%", "/", "N10", "*", "@1", "\t", " ", "A1", "E"]
CORPUS_LINES = [line for p in sorted(EXAMPLES.glob("*.ngc"))
                for line in p.read_text().splitlines()]


def _run(text: str) -> None:
    interp = Interpreter(text, Options(max_loop_iterations=200, max_call_depth=20))
    try:
        for i, _ in enumerate(interp.blocks()):
            assert i < 100_000
    except GCodeError as exc:
        assert exc.message and exc.line >= 1  # every error names its line
    for _ in Interpreter(text, Options(max_loop_iterations=200, max_call_depth=20)).check():
        pass


lines = st.lists(st.sampled_from(TOKENS), max_size=8).map(" ".join)


@settings(max_examples=400, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(lines, max_size=12).map("\n".join))
def test_random_programs_fail_only_with_gcode_errors(text):
    _run(text)


@settings(max_examples=300, deadline=2000)
@given(st.text(max_size=200))
def test_arbitrary_text_fails_only_with_gcode_errors(text):
    _run(text)


@settings(max_examples=300, deadline=2000)
@given(st.lists(st.tuples(st.integers(0, len(CORPUS_LINES) - 1), st.integers(0, 40),
                          st.sampled_from(TOKENS + list("xyz[]#<>()=.-+0123456789"))),
                max_size=6))
def test_mutated_programs_fail_only_with_gcode_errors(edits):
    prog = list(CORPUS_LINES)
    for idx, pos, token in edits:
        line = prog[idx]
        prog[idx] = line[:pos] + token + line[pos + 1:]
    _run("\n".join(prog))


# ---- hostile programs (issue 23): bounded errors, never a traceback, a hang or inf ----

HOSTILE = {
    "deep brackets": "G1 X" + "[" * 50000 + "1" + "]" * 50000 + " F100\n",
    "unary minus": "G1 X" + "-" * 100000 + "1 F100\n",
    "long DEBUG number": "#1=" + "9" * 5000 + "\n(DEBUG,#1)\n",
    "long O number": "o" + "1" * 400 + " sub\no" + "1" * 400 + " endsub\n",
    "long coordinate": "G1 X" + "9" * 400 + " F100\n",
    "huge spindle speed": "M3 S[10**300]\n",
    "tiny feed": "G1 X10 F0.000000000001\n",
    "huge dwell": "G4 P1000000000000\n",
    "a million turns": "G17 G2 X0 Y0 I5 J0 P1000000 F1000\n",
}


def test_each_hostile_program_ends_in_a_located_error():
    import time
    for name, text in HOSTILE.items():
        t0 = time.monotonic()
        interp = Interpreter(text + "M30\n", Options())
        for _ in interp.check():  # (errors collected, each located)
            pass
        assert interp.errors, f"{name}: accepted"
        for exc in interp.errors:
            assert exc.line >= 1 and exc.column >= 1, (name, exc)
        assert time.monotonic() - t0 < 5.0, name


hostile_value = st.one_of(
    st.integers(1, 3000).map(lambda n: "[" * n + "1" + "]" * n),
    st.integers(1, 3000).map(lambda n: "-" * n + "1"),
    st.integers(1, 2000).map(lambda n: "9" * n),
    st.integers(0, 400).map(lambda n: f"1e{n}"),
    st.integers(0, 400).map(lambda n: f"[10**{n}]"),
    st.integers(0, 30).map(lambda n: "0." + "0" * n + "1"))


@settings(max_examples=150, deadline=5000)
@given(st.sampled_from(["G1 X{} F100", "G1 X1 F{}", "M3 S{}", "G4 P{}", "#1={}\n(DEBUG,#1)",
                        "G2 X0 Y0 I5 J0 P{} F100", "o{} sub\no{} endsub"]), hostile_value)
def test_generated_hostile_values_fail_only_with_gcode_errors(template, value):
    _run(template.replace("{}", value) + "\nM30\n")
