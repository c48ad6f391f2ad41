"""Runs of plain lines read in bulk (gcode.plain) give exactly the blocks, errors and state
that reading every line one by one gives: on every corpus program, on programs written
for each edge, and on random programs that mix plain lines with everything else."""
from __future__ import annotations

import random

import pytest

from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from gcode.plain import MAX_RUN, LineRun
from gcode.summary import ProgramSummary, TimeBound
from protocol.config import parse_machine
from tests.conftest import CORPUS


def _checked(text: str, bulk: bool, **opts) -> tuple:
    """What check() gives: the blocks, the errors (as said), and the state at the end."""
    interp = Interpreter(text, Options(bulk_lines=bulk, **opts))
    blocks = list(interp.check())
    return (blocks, [str(e) for e in interp.errors], interp.pos, interp.feed, interp.motion,
            interp.f_word, interp.line_start, interp.cursor)


def _run(text: str, bulk: bool, **opts) -> tuple:
    """What blocks() gives: the blocks up to the first error, and that error."""
    out, error = [], None
    try:
        for block in Interpreter(text, Options(bulk_lines=bulk, **opts)).blocks():
            out.append(block)
    except GCodeError as exc:
        error = str(exc)
    return out, error


def _runs(text: str, **opts) -> int:
    return sum(isinstance(b, LineRun) for b in Interpreter(text, Options(**opts)).check(runs=True))


def _same(text: str, **opts) -> None:
    assert _checked(text, True, **opts) == _checked(text, False, **opts)
    assert _run(text, True, **opts) == _run(text, False, **opts)


CASES = {
    "absolute mm": "G21 G90\nG1 F600\nX1 Y2\nX3\nY4 Z-1\nG0 X0 Y0\nM2\n",
    "inch, feed before G20": "G20 F60\nG1 X1\nX2 Y1\nF30\nX3\nG21\nX4\nY5\nM2\n",
    "incremental": "G91 G1 F500\nX1 Y1\nX1\nX-0.5 Z2\nY.25\nG90\nX0\nY0\nM2\n",
    "offsets": "G10 L2 P2 X10 Y-5 Z3\nG55\nG92 X1 Y1\nG1 F300 X2 Y2\nX3\nG92.1\nX4\nY4\n"
               "G43.1 Z2\nX5\nY5\nG49\nX6\nY6\nM2\n",
    "rotated system": "G10 L2 P1 R30\nG1 F100 X1\nY1\nX2\nG10 L2 P1 R0\nX3\nY3\nM2\n",
    "case, blanks, CRLF, N": "g1 f100\r\nN10 x1 y2\r\n  N20\tX 2 Y 3 \r\nn30 G01 Z1\r\nX5\r\nM2\r\n",
    "zero length and empty": "G1 F100 X1\nX1\n\nX1 Y0\nN5\nG0\nG1\nX2\nM2\n",
    "no motion mode": "F100\nX1\nY2\nG1 X3\nX4\nM2\n",
    "zero feed": "G1 X1\nX2\nF100\nX3\nX4\nF0\nX5\nX6\nM2\n",
    "slow feed": "G1 F100 X1\nX2\nF0.0001\nX3\nX4\nM2\n",
    "out of range": "G1 F100 X1\nX2\nX2000000000\nX3\nX4\nM2\n",
    "long number": "G1 F100 X1\nX2\nX1.0000000000000000000000000000000000000000001\nX3\nX4\nM2\n",
    "long N": "G1 F100 X1\nN1234567890 X2\nX3\nX4\nM2\n",
    "odd words": "G1 F100 X1\nX2 (c)\nX3 ; c\nF100 X4\nX5 Y5 X5\nG1.5 X6\n#1=2\nX#1\nX7\nM2\n",
    "inverse time": "G93 G1 X1 F60\nX2 F60\nX3\nG94 F100\nX4\nX5\nM2\n",
    "after an arc": "G1 F100 X1\nG2 X3 Y0 R1\nX5\nX6\nG1 X7\nX8\nM2\n",
    "canned cycle": "G1 F100 X1 Z5\nG81 X2 Y2 R2 Z-1\nX3\nX4\nG80\nG1 X5\nX6\nM2\n",
    "compensation": "G1 F100 X0 Y0\nG41.1 D2 X10\nY10\nX0\nY0\nG40 X-5\nY-5\nX-6\nM2\n",
    "loop of plain lines": "#1=0\no1 while [#1 LT 3]\nG1 F100 X[#1]\nX1\nY1\nX0\nY0\n#1=[#1+1]\n"
                           "o1 endwhile\nG1 X2\nX3\nM2\n",
    "subroutine": "o10 sub\nG1 F100 X1\nX2\nY2\nX0\no10 endsub\no10 call\nX9\nX8\nM2\n",
    "tool change": "G1 F100 X1\nX2\nT1 M6\nX3\nX4\nG43 H1\nX5\nX6\nM2\n",
    "percent": "%\nG1 F100 X1\nX2\nX3\n%\nX4\nX5\n",
    "no end": "G1 F100 X1\nX2\nX3",
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bulk_gives_what_line_by_line_gives(name):
    _same(CASES[name])


def test_runs_are_taken_and_bounded():
    """The cases above do go through runs (so the comparison checks the bulk path), and a
    long program is read as runs of at most MAX_RUN lines with the same blocks."""
    assert sum(_runs(text) for text in CASES.values()) >= 20
    text = "G21 G90 G1 F1200\n" + "".join(f"X{i * 0.01:.4f} Y{(i % 7) * 0.1:.4f}\n"
                                            for i in range(2 * MAX_RUN + 100)) + "M2\n"
    assert _runs(text) == 3
    _same(text)


def test_a_subroutine_files_runs_are_credited_to_the_calling_line():
    files = {"plainsub": ("plainsub.ngc", "o<plainsub> sub\nG1 F100 X1\nX2\nY3\no<plainsub> endsub\n")}
    text = "G0 X0\no<plainsub> call\nX5\nM2\n"
    opts = {"subroutine_file": files.get, "file": "main.ngc"}
    _same(text, **opts)
    lines = [b.src.line for b in Interpreter(text, Options(**opts)).blocks() if hasattr(b, "end")]
    assert lines == [2, 2, 2, 3]


def _random_program(rng: random.Random) -> str:
    """Mostly plain lines in random modes, between lines that change the modes or are
    not plain (arcs, comments, parameters, errors)."""
    out = []
    for _ in range(rng.randint(1, 40)):
        r = rng.random()
        if r < 0.12:
            out.append(rng.choice(["G20", "G21", "G90", "G91", "G0", "G1", "F0", "F200",
                                   "F.0001", "G54", "G55", "G10 L2 P2 X1 Y2 Z3", "G92 X1",
                                   "G92.1", "G43.1 Z1", "G49", "G93", "G94", "G80"]))
        elif r < 0.2:
            out.append(rng.choice(["G2 X1 Y1 R2", "G3 X0 Y0 I1 J0", "(c) X1", "X1 ; c",
                                   "#1=3", "X#1", "G1 X1 X2", "M3 S1000", "G4 P0.1",
                                   "G81 X1 Y1 R1 Z-1", "X1 A2", "", "N7", "%"]))
        else:
            words = []
            if rng.random() < 0.3:
                words.append(rng.choice(["G0", "G1", "g01", "G00"]))
            for axis in "XYZ":
                if rng.random() < 0.6:
                    words.append(f"{axis}{rng.choice(['', '-'])}{rng.uniform(0, 50):.{rng.randint(0, 4)}f}")
            if rng.random() < 0.15:
                words.append(f"F{rng.choice(['0', '100', '2500.5', '.5'])}")
            out.append(rng.choice([" ", ""]).join(words))
    if rng.random() < 0.7:
        out.append("M2")
    return "\n".join(out) + "\n"


def test_random_programs_read_alike():
    rng = random.Random(20261224)
    taken = 0
    for _ in range(1000):
        text = _random_program(rng)
        _same(text)
        taken += _runs(text)
    assert taken >= 1000  # (runs were read: the comparison is of the bulk path)


def test_a_runs_summary_is_its_lines_summary():
    rng = random.Random(7)
    cfg = parse_machine()
    for _ in range(100):
        text = _random_program(rng)
        bulk, single = (ProgramSummary(), TimeBound.of(cfg)), (ProgramSummary(), TimeBound.of(cfg))
        for b in Interpreter(text, Options()).check(runs=True):
            bulk[0].add(b)
            bulk[1].add(b)
        for b in Interpreter(text, Options(bulk_lines=False)).check():
            single[0].add(b)
            single[1].add(b)
        a, c = bulk[0], single[0]
        assert (a.blocks, a.moves, a.arcs, a.bbox, a.dwell) == (c.blocks, c.moves, c.arcs, c.bbox,
                                                                c.dwell)
        assert a.length == pytest.approx(c.length, rel=1e-12, abs=1e-12)
        assert bulk[1].seconds == pytest.approx(single[1].seconds, rel=1e-12, abs=1e-12)


@pytest.mark.skipif(not (CORPUS / "linuxcnc").is_dir(), reason="corpus not present")
def test_every_corpus_program_reads_alike():
    programs = sorted((CORPUS / "linuxcnc").rglob("*.ngc"))
    assert len(programs) > 400
    for path in programs:
        text = path.read_text(errors="replace")
        assert _checked(text, True, file=str(path)) == _checked(text, False, file=str(path)), path
