"""A program's text as the interpreter reads it: in windows of whole lines (pure).

The interpreter never needs a program whole: it reads line after line, matches runs of
plain lines a few hundred lines long (``gcode.plain``), and searches forward for a line
(a subroutine's ``sub``, a loop's ``endwhile``). It reads through a :class:`ProgramText`,
so a program of any length can be read from a file a window at a time (the shell's
``snapcnc.program_file.FileText``, as LinuxCNC reads with ``fseek``) while a program that
came as a string (over the bus, typed in) is one window (:class:`StringText`).

Offsets are the text's own (a string's characters, a file's bytes); they only ever come
from the text itself (a cursor, a match), and within a window one offset is one
character. Lines end in "\\n" ("\\r\\n" too: the interpreter drops the "\\r").
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional, Protocol


class ProgramText(Protocol):
    """What the interpreter reads a program through."""
    size: int  # offsets run from 0 to size
    ends_with_newline: bool  # (then no empty line follows the last "\n")

    def window(self, offset: int, ahead: int = 0) -> tuple[int, str]:
        """``(base, s)``, ``base <= offset``: the text from ``base`` on, in whole lines —
        at least the whole line at ``offset`` and ``ahead`` more offsets (fewer at the
        end); ``s[offset - base]`` is the character at ``offset``."""
        ...

    def line_text(self, raw: str) -> str:
        """A line (or part of one) of a window, as the characters it stands for."""
        ...


class StringText:
    """A program held as a string: one window, the string itself (no copy)."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.size = len(text)
        self.ends_with_newline = text.endswith("\n")

    def window(self, offset: int, ahead: int = 0) -> tuple[int, str]:
        return 0, self.text

    def line_text(self, raw: str) -> str:
        return raw


def as_text(text: str | ProgramText) -> ProgramText:
    """``text`` as a :class:`ProgramText` (a string becomes a :class:`StringText`)."""
    return StringText(text) if isinstance(text, str) else text


def line_at(text: ProgramText, offset: int) -> tuple[str, int]:
    """The line starting at ``offset`` (without its "\\n") and the offset after it."""
    base, s = text.window(offset)
    i = offset - base
    end = s.find("\n", i)
    if end < 0:
        end = len(s)
    return text.line_text(s[i:end]), base + end + 1


@dataclass(frozen=True)
class Found:
    """Where a forward search matched: the match's offset, the cursor (offset, line
    number) of the line after the one it is on, and the match itself (on its window)."""
    offset: int
    after: tuple[int, int]
    match: re.Match


def search(text: ProgramText, pattern: re.Pattern, start: tuple[int, int],
           end: Optional[int] = None) -> Optional[Found]:
    """The first match of ``pattern`` at or after the line start ``start`` (offset, line
    number), ending by ``end`` (default: the text's end). The pattern must stay within a
    line (a window holds whole lines, so a line's match is never cut; ``^`` with
    ``re.M`` matches at each line's start)."""
    at, number = start
    stop = text.size if end is None else min(end, text.size)
    while at < stop:
        base, s = text.window(at)
        i, j = at - base, min(len(s), stop - base)
        m = pattern.search(s, i, j)
        if m is not None:
            line_end = s.find("\n", m.start())
            after = base + (len(s) if line_end < 0 else line_end) + 1
            return Found(base + m.start(), (after, number + s.count("\n", i, m.start()) + 1),
                         m)
        if j <= i:
            break
        number += s.count("\n", i, j)
        at = base + j
    return None


def whole_lines(data: bytes, at_end: bool) -> int:
    """How many bytes of ``data`` (a file's bytes from a line's start) are whole lines: up
    to its last line end ("\\n", or a lone "\\r"; never between the two of "\\r\\n"), all of
    it where it reaches the file's end, 0 where no line ends in it. ``data``'s last byte
    only says whether a "\\r" before it is lone."""
    if at_end:
        return len(data)
    last = len(data) - 1  # (the lookahead byte: never part of the cut)
    lf = data.rfind(b"\n", 0, last)
    cr = data.rfind(b"\r", lf + 1, last)  # a lone CR after the last LF
    while cr >= 0 and data[cr + 1:cr + 2] == b"\n":  # (a CRLF split by the lookahead)
        cr = data.rfind(b"\r", lf + 1, cr)
    return max(lf, cr) + 1


LONE_CR = re.compile("\r(?!\n)")


def window_text(data: bytes) -> str:
    """A window's bytes as the interpreter's characters: one per byte (so offsets stay
    bytes; ``line_text`` decodes a line's UTF-8), a lone "\\r" a line end as a text file
    reads it."""
    s = data.decode("latin-1")
    return LONE_CR.sub("\n", s) if "\r" in s else s


def line_of_bytes(raw: str) -> str:
    """A line of a :func:`window_text` as its UTF-8 characters."""
    return raw if raw.isascii() else raw.encode("latin-1").decode("utf-8")
