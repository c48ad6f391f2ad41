"""Property-based fuzzing: random and mutated programs never raise anything but GCodeError,
and never hang (loops are bounded; hypothesis bounds each case in time)."""
from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.interpreter.errors import GCodeError
from services.interpreter.interpreter import Interpreter, Options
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
        assert exc.message and exc.line >= 0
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
