"""Runs of plain lines, read in bulk (pure).

A CAM program is mostly lines like ``G1 X12.345 Y6.789 F600``. Read one at a time through
the lexer, the modal groups and the move, such a line costs about 30 µs in Python; a run
of them read at once — one regular expression over the run's text, its numbers converted
in a batch, the modal state carried along it with numpy — costs about 2–3 µs a line.

A *plain line* is, in this order and each at most once: ``N`` digits, ``G0``/``G1``
(``G00``, ``G01`` …), ``X``, ``Y``, ``Z`` and ``F`` with plain numbers; blanks between
words; any case; an empty line is one too. A run is taken only where such lines mean the
same whatever else the interpreter holds (:meth:`gcode.interpreter.Interpreter._run`
asks: no cutter compensation, no rotated system, no inverse time, G0/G1 or no motion
mode). It ends before the first line that is not plain, and before one that the
interpreter would refuse or treat otherwise (a value out of range or too long, F below the
slowest feed, axis words without a motion mode, G1 at zero feed), so that line is read
the ordinary way, and every error and its message stay the interpreter's. The blocks of
a run equal, to the bit, those the interpreter gives line by line
(``tests/test_plain.py`` compares both on every corpus program); only sums taken over a
run (a path length) may differ in their last bits, being summed in another order.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Iterator, Optional

import numpy as np

from gcode.blocks import Line, Source
from gcode.lexer import MAX_DIGITS, MAX_WORD, PLAIN_NUMBER


def _line(group: str) -> str:
    """One plain line's pattern; ``group`` opens each number's group: "(" to capture it,
    "(?:" not (a run's pattern captures nothing: a repeated group's marks would be kept
    for every line)."""
    num = rf"{group}{PLAIN_NUMBER})"
    unsigned = PLAIN_NUMBER.removeprefix("[-+]?")  # (F: a sign is the lexer's to refuse)
    w = r"[ \t]*"
    return (rf"{w}(?:N\d{{1,9}}{w})?(?:G0{{0,8}}{group}[01])(?![\d.]){w})?(?:X{w}{num}{w})?"
            rf"(?:Y{w}{num}{w})?(?:Z{w}{num}{w})?(?:F{w}{group}{unsigned}){w})?\r?\n")


MAX_RUN = 256  # lines: memory stays bounded (a longer run is read as several; each costs
# about 60 µs more, so a longer one gains little)
_RUN = re.compile(rf"(?:{_line('(?:')}){{1,{MAX_RUN}}}+", re.IGNORECASE | re.ASCII)
# (possessive: a line once matched is never given back, so the engine keeps no
# backtracking state per line — memory and time a run's length would otherwise cost)
_ONE = re.compile(_line("("), re.IGNORECASE | re.ASCII)
MIN_RUN = 2  # lines: a single plain line is cheaper read the ordinary way


@dataclass(frozen=True)
class PlainStart:
    """What a run starts from: the interpreter's state that plain lines read."""
    pos: tuple[float, float, float]  # machine mm
    motion: Optional[int]  # 0, 1 or None
    feed: float  # mm/min (G94)
    f_word: float  # the last F as written
    unit: float  # mm per program unit
    absolute: bool  # G90
    zero: tuple[float, float, float]  # machine mm of the program zero (to_machine of 0)
    min_feed: float  # a smaller positive F is the interpreter's error


@dataclass
class LineRun:
    """A run of plain lines: its moves as arrays (machine mm, mm/s) and the state after
    it. ``moved`` lines only: a line that moves nowhere gives no block."""
    file: str
    lines_text: list[str]  # the run's lines as written (each ends in "\r" if its file's did)
    index: np.ndarray  # each move's line in the run (0-based)
    first_line: int  # the run's first line number
    line_of: Optional[int]  # every move's line number, if not its own (a subroutine file's)
    rapid: np.ndarray  # bool, per move
    start: np.ndarray  # (moves, 3)
    end: np.ndarray  # (moves, 3)
    feed: np.ndarray  # mm/s, nan for rapids
    lines: int  # lines read (moving or not)
    after: tuple[int, int]  # (offset, line number) of the line after the run
    last: tuple[int, int]  # the same, of the run's last line
    last_text: str  # the run's last line as written
    pos: tuple[float, float, float]  # after the run
    motion: Optional[int]
    feed_mm_min: float
    f_word: float
    words: bool  # some line had a word (the program has begun)
    motion_word: bool  # some line had G0/G1 (a canned cycle's words are reset)
    axes: bool  # some line had axis words (a move was programmed)

    def blocks(self) -> Iterator[Line]:
        """The run's Line blocks, as the interpreter makes them line by line."""
        file, texts, first, line_of = self.file, self.lines_text, self.first_line, self.line_of
        for r, s, e, f, i in zip(self.rapid.tolist(), self.start.tolist(), self.end.tolist(),
                                 self.feed.tolist(), self.index.tolist()):
            text = texts[i]
            yield Line("rapid" if r else "feed", tuple(s), tuple(e), None if r else f,
                       Source(file, first + i if line_of is None else line_of,
                              text[:-1] if text.endswith("\r") else text))

    @property
    def moves(self) -> int:
        return len(self.index)


RUN_AHEAD = 1 << 16  # characters a window holds past a run's start (gcode.text: a run
# that reaches the window's end ends there; the next one goes on)


def read_run(text: str, at: tuple[int, int], state: PlainStart, file: str,
             line_of: Optional[int] = None, base: int = 0) -> Optional[LineRun]:
    """The run of plain lines starting at ``at`` (offset, line number) in ``text``, or None
    where fewer than :data:`MIN_RUN` lines qualify. ``line_of``: the line every block is
    credited to (a subroutine file's blocks are its calling line's). ``text`` is a window
    of whole lines starting at offset ``base`` (gcode.text); offsets are the program's."""
    offset, number = at[0] - base, at[1]
    m = _RUN.match(text, offset)
    if m is None:
        return None
    rows = _ONE.findall(text, offset, m.end())
    n = len(rows)
    if n < MIN_RUN:
        return None
    columns = list(zip(*rows))  # G, X, Y, Z, F as written ("" where absent)
    cut = n
    for col in columns[1:]:  # a number too long: the lexer's error
        if max(map(len, col)) > MAX_DIGITS:
            cut = min(cut, next(i for i, t in enumerate(col) if len(t) > MAX_DIGITS))
    nan = math.nan
    words = np.array([[float(t) if t else nan for t in col] for col in columns])  # (5, n)
    given = ~np.isnan(words)
    has_axes = given[1:4].any(axis=0)
    f = words[4]
    with np.errstate(invalid="ignore"):
        bad = (np.abs(words[1:]) > MAX_WORD).any(axis=0) | (f < state.min_feed) & (f > 0)
    k = state.unit
    scale = np.array([1.0, k, k, k, k])[:, None]
    shift = np.array([0.0, *state.zero, 0.0] if state.absolute else [0.0] * 5)[:, None]
    before = [-1.0 if state.motion is None else float(state.motion), *state.pos, state.feed]
    modal = _filled(words * scale + shift, given, np.array(before))  # (as line by line:
    # value × unit + program zero; F × unit)
    motion, feed = modal[0], modal[4]
    bad |= has_axes & ((motion < 0) | (motion == 1) & (feed <= 0))
    if bad[:cut].any():
        cut = int(np.argmax(bad[:cut]))
    if cut < MIN_RUN:
        return None
    words, given, has_axes, modal = words[:, :cut], given[:, :cut], has_axes[:cut], modal[:, :cut]
    motion, feed = modal[0], modal[4]
    if state.absolute:
        ends = modal[1:4].T
    else:  # (G91: each added to where the axis is, in order, as line by line)
        steps = np.where(given[1:4], words[1:4] * k, 0.0)
        ends = np.cumsum(np.hstack((np.array(state.pos)[:, None], steps)), axis=1)[:, 1:].T
    starts = np.vstack((np.array(state.pos, dtype=float)[None, :], ends[:-1]))
    moved = has_axes & (starts != ends).any(axis=1)
    idx = np.flatnonzero(moved)
    lines_text = text[offset:m.end()].split("\n")[:cut]
    after_offset = offset + len("\n".join(lines_text)) + 1
    last_offset = after_offset - len(lines_text[-1]) - 1
    last_f = np.flatnonzero(given[4])
    return LineRun(
        file=file, lines_text=lines_text, index=idx, first_line=number, line_of=line_of,
        rapid=motion[idx] == 0,
        start=starts[idx], end=ends[idx],
        feed=np.where(motion[idx] == 0, nan, feed[idx] / 60.0),
        lines=cut, after=(base + after_offset, number + cut),
        last=(base + last_offset, number + cut - 1),
        last_text=lines_text[-1][:-1] if lines_text[-1].endswith("\r") else lines_text[-1],
        pos=tuple(ends[-1].tolist()), motion=None if motion[-1] < 0 else int(motion[-1]),
        feed_mm_min=float(feed[-1]),
        f_word=float(words[4, last_f[-1]]) if last_f.size else state.f_word,
        words=bool(given.any()), motion_word=bool(given[0].any()),
        axes=bool(has_axes.any()))


def _filled(values: np.ndarray, given: np.ndarray, before: np.ndarray) -> np.ndarray:
    """Each row's last given value at each column (``before`` until its first): modal
    words carried along the run."""
    last = np.maximum.accumulate(np.where(given, np.arange(given.shape[1]), -1), axis=1)
    return np.where(last >= 0, np.take_along_axis(values, np.maximum(last, 0), axis=1),
                    before[:, None])
