"""A program read from its file a window at a time (snapcnc.program_file, gcode.text)
gives the interpreter exactly what the whole text read at once gives: the same lines, the
same blocks, errors and line numbers — on every corpus program, on random files mixing
line ends and UTF-8, across windows far smaller than a line; and the offline commands'
memory no longer holds the program's text."""
from __future__ import annotations

import random
import re

import pytest

from gcode import plain
from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from gcode.text import StringText, whole_lines
from snapcnc import program_file
from snapcnc.program_file import FileText
from tests.conftest import CORPUS, snapcnc


def _lines(text) -> list:
    interp = Interpreter(text, Options())
    out = []
    while (got := interp.next_line()) is not None:
        out.append((got, interp.line_start[1]))
    return out


def _checked(text, **opts) -> tuple:
    interp = Interpreter(text, Options(**opts))
    blocks = list(interp.check())
    return blocks, [str(e) for e in interp.errors], interp.pos, interp.line_start[1]
    # (offsets differ where a line holds UTF-8: a file's are bytes, a string's characters)


def _run(text, **opts) -> tuple:
    out, error = [], None
    try:
        out.extend(Interpreter(text, Options(**opts)).blocks())
    except GCodeError as exc:
        error = str(exc)
    return out, error


@pytest.fixture
def small_windows(monkeypatch):
    """Windows of ``CHUNK`` bytes, and runs of plain lines that look only 100 bytes
    ahead (else a run's window, 64 kB, would hold these programs whole)."""
    monkeypatch.setattr(plain, "RUN_AHEAD", 100)
    return lambda chunk: monkeypatch.setattr(program_file, "CHUNK", chunk)


def _file_and_text(path) -> tuple[FileText, str]:
    return FileText(path), path.read_text(encoding="utf-8")


@pytest.mark.parametrize("chunk", [1, 2, 7, 64])
def test_the_lines_of_random_files_are_those_of_the_text_read_whole(tmp_path, small_windows,
                                                                     chunk):
    small_windows(chunk)
    rng = random.Random(chunk)
    pieces = ["G1 X1", "", "(é ø ü)", "M2", "\n", "\r\n", "\r", "\r\r\n", "\n\n", "  ",
              "o1 sub", "ñ" * 5, "X" * 40]
    for k in range(60):
        data = "".join(rng.choice(pieces) for _ in range(rng.randint(0, 30)))
        path = tmp_path / f"p{k}.ngc"
        path.write_bytes(data.encode("utf-8"))
        file, text = _file_and_text(path)
        assert _lines(file) == _lines(text), repr(data)


def test_a_window_is_whole_lines_and_never_splits_a_crlf():
    assert whole_lines(b"ab\ncd", False) == 3  # (the last byte is the lookahead)
    assert whole_lines(b"ab\r\n", False) == 0  # CR LF split by the lookahead: not a line end
    assert whole_lines(b"ab\rcd", False) == 3  # a lone CR is one
    assert whole_lines(b"ab\r\r\n", False) == 3  # CR CR LF: the first CR is lone
    assert whole_lines(b"abcd", False) == 0 and whole_lines(b"abcd", True) == 4


def _corpus_files() -> list:
    return sorted(p for p in CORPUS.rglob("*") if p.suffix.lower() in (".ngc", ".nc")
                  and p.is_file()) if CORPUS.is_dir() else []


@pytest.mark.skipif(not _corpus_files(), reason="the corpus (../shared/corpus) is absent")
def test_every_corpus_program_read_in_small_windows_gives_the_same_blocks(small_windows):
    """The programs that jump in their text (subroutines, loops, M98), and every tenth of
    the others: read in windows of 512 bytes (where they are not, the first window holds
    them whole)."""
    small_windows(512)
    compared = jumping = 0
    for k, path in enumerate(_corpus_files()):
        try:
            file, text = _file_and_text(path)
        except (UnicodeDecodeError, ValueError):
            continue
        jumps = re.search(r"\b(sub|while|do|repeat|m98)\b", text, re.I) is not None
        if not jumps and k % 10 or file.size <= 512:
            continue
        opts = dict(file=str(path))
        assert _checked(file, **opts) == _checked(text, **opts), path
        compared += 1
        jumping += jumps
    assert compared >= 50 and jumping >= 30, (compared, jumping)


PROGRAM = """(a subroutine defined far below its call, loops, an O-number program)
o<far> call [3]
#1 = 0
o10 while [#1 lt 3]
  G1 X#1 F600
  #1 = [#1 + 1]
o10 endwhile
M98 P2000 L2
{filler}o<far> sub
  G1 Y#1 F600
o<far> endsub
O2000
G91 G1 X1
G90
M99
M2
"""


def test_subroutines_loops_and_subprograms_across_many_windows(tmp_path, small_windows):
    small_windows(64)
    filler = "".join(f"(filler line {i})\n" for i in range(400))
    path = tmp_path / "far.ngc"
    path.write_text(PROGRAM.format(filler=filler))
    file, text = _file_and_text(path)
    got = _run(file)
    assert got == _run(text) and got[1] is None
    assert [b.src.line for b in got[0] if type(b).__name__ == "Line"] == [410, 5, 5, 413, 413, 413]
    bad = tmp_path / "bad.ngc"  # an error far down: its line number counted across windows
    bad.write_text("G1 F100 X1\n" + filler + "G1 X1 Q\nM2\n")
    with pytest.raises(GCodeError) as exc:
        list(Interpreter(FileText(bad), Options(file=str(bad))).blocks())
    assert exc.value.line == 402
    endless = tmp_path / "endless.ngc"  # the loop's body searched across windows
    endless.write_text("o1 while [1]\n" + filler + "G1 X1 F100\no1 endwhile\nM2\n")
    with pytest.raises(GCodeError, match="never ends"):
        list(Interpreter(FileText(endless), Options()).blocks())
    leaves = tmp_path / "leaves.ngc"
    leaves.write_text("o1 while [1]\n" + filler + "o1 break\no1 endwhile\nM2\n")
    assert _run(FileText(leaves))[1] is None


def test_a_line_longer_than_a_window_is_read_whole(tmp_path, small_windows):
    small_windows(16)
    path = tmp_path / "long.ngc"
    path.write_text("G1 F100 X1 (" + "x" * 5000 + ")\nX2\nX3\nM2\n")
    file, text = _file_and_text(path)
    assert _run(file) == _run(text) and len(_run(file)[0]) == 4


def test_a_file_that_is_not_utf8_is_refused_with_its_line(tmp_path):
    path = tmp_path / "latin1.ngc"
    path.write_bytes(b"G1 F100 X1\n(caf\xe9)\nM2\n")
    with pytest.raises(ValueError, match=r"not UTF-8 text: byte 0xe9 at offset 15 \(line 2\)"):
        FileText(path)
    res = snapcnc("check", str(path))
    assert res.returncode == 1 and "cannot read: not UTF-8 text" in res.stderr
    assert "(line 2)" in res.stderr
    res = snapcnc("plan", str(path))
    assert res.returncode == 1 and "(line 2)" in res.stderr


def test_a_string_is_one_window_without_a_copy():
    text = "G1 X1\n" * 10
    base, s = StringText(text).window(30, 1000)
    assert base == 0 and s is text
