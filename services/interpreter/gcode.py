"""The G-code slice: G0/G1 straight moves in absolute millimetres (pure, no I/O).

Accepted: G0, G1, G21 and G90 (the modes this slice assumes), X/Y/Z, F (mm/min), N
words, comments ``( )`` and ``;``, M2/M30, blank lines.  Anything else is rejected with
its line and column: a misread program breaks a tool, so nothing is guessed.  The full
RS-274/NGC language replaces this module in its own issue.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)")


class GCodeError(ValueError):
    def __init__(self, line: int, column: int, message: str) -> None:
        super().__init__(f"line {line}, column {column}: {message}")
        self.line, self.column, self.message = line, column, message


@dataclass(frozen=True)
class MotionBlock:
    """A canonical straight move to ``end`` (machine mm); ``feed`` mm/s, None for rapids."""

    kind: str  # "rapid" | "feed"
    line: int
    end: tuple[float, float, float]
    feed: float | None


@dataclass(frozen=True)
class Program:
    blocks: list[MotionBlock]
    lines: int
    ended: bool  # M2/M30 seen


def _words(text: str, line: int) -> list[tuple[str, float, str, int]]:
    """(letter, value, spelling, column) per word, comments removed."""
    words, i, n = [], 0, len(text)
    while i < n:
        ch = text[i]
        if ch in " \t\r":
            i += 1
        elif ch == ";":
            break
        elif ch == "(":
            close = text.find(")", i)
            if close < 0:
                raise GCodeError(line, i + 1, "comment '(' is not closed on this line")
            i = close + 1
        elif ch.isalpha():
            m = _NUMBER.match(text, i + 1)
            if not m:
                raise GCodeError(line, i + 1, f"word {ch.upper()} has no number")
            spelling = ch.upper() + m.group(0)
            words.append((ch.upper(), float(m.group(0)), spelling, i + 1))
            i = m.end()
        else:
            raise GCodeError(line, i + 1, f"unexpected character {ch!r}")
    return words


def parse(text: str, origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Program:
    """Interpret a program; raise GCodeError at the first word it does not support."""
    pos = list(origin)
    motion: str | None = None
    feed: float | None = None
    blocks: list[MotionBlock] = []
    lines = text.splitlines()
    ended = False
    for number, raw in enumerate(lines, start=1):
        if ended:
            break
        target: dict[str, float] = {}
        line_motion = None
        for letter, value, spelling, col in _words(raw, number):
            if letter == "N":
                continue
            if letter == "G":
                if value in (0.0, 1.0):
                    if line_motion is not None:
                        raise GCodeError(number, col, "two motion words on one line")
                    line_motion = "rapid" if value == 0.0 else "feed"
                elif value not in (21.0, 90.0):
                    raise GCodeError(number, col, f"{spelling} is not supported "
                                     "(this slice knows G0, G1, G21, G90)")
            elif letter in "XYZ":
                if letter in target:
                    raise GCodeError(number, col, f"{letter} given twice on one line")
                target[letter] = value
            elif letter == "F":
                if value <= 0:
                    raise GCodeError(number, col, f"feed {spelling} must be positive")
                feed = value / 60.0
            elif letter == "M":
                if value in (2.0, 30.0):
                    ended = True
                else:
                    raise GCodeError(number, col, f"{spelling} is not supported "
                                     "(this slice knows M2, M30)")
            else:
                raise GCodeError(number, col, f"word {spelling} is not supported")
        motion = line_motion or motion
        if target:
            if motion is None:
                raise GCodeError(number, 1, "axis words without a motion mode (G0 or G1)")
            if motion == "feed" and feed is None:
                raise GCodeError(number, 1, "G1 without a feed rate (F)")
            for i, axis in enumerate("XYZ"):
                pos[i] = target.get(axis, pos[i])
            blocks.append(MotionBlock(motion, number, (pos[0], pos[1], pos[2]),
                                      feed if motion == "feed" else None))
    return Program(blocks, len(lines), ended)
