"""The tool table, in LinuxCNC's tool table format (``.tbl``) — pure: text in, tools out,
and back.

One tool a line: ``T<number> P<pocket>`` and the words it sets — the offsets ``X`` … ``W``,
the diameter ``D``, the lathe's front and back angles ``I`` ``J`` and orientation ``Q`` —,
then ``;`` and a comment.  Values are in the machine's units (mm).  Where LinuxCNC skips
a line it cannot read, this refuses the file, naming the line: a tool silently lost
would cut at the wrong length.  Lines in the old columns format are refused the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

OFFSET_AXES = "xyzabcuvw"  # the offsets a tool may have (only X, Y and Z move anything here)
_WORDS = set("tpdijq") | set(OFFSET_AXES)


class ToolTableError(ValueError):
    """A tool table that cannot be used; the message names the file and the line."""


@dataclass(frozen=True)
class Tool:
    number: int
    pocket: int
    offsets: dict[str, float] = field(default_factory=dict)  # axis letter -> mm (0 if absent)
    diameter: float = 0.0  # mm
    front_angle: float = 0.0  # degrees (lathe)
    back_angle: float = 0.0
    orientation: int = 0  # lathe tool orientation, 0-9
    comment: str = ""

    def offset(self, axis: str) -> float:
        return self.offsets.get(axis, 0.0)

    def with_offsets(self, **given: float) -> "Tool":
        return replace(self, offsets={**self.offsets, **given})


def parse(text: str, source: str) -> dict[int, Tool]:
    """The tools of a table, by number; a line that is not a tool is an error."""
    out: dict[int, Tool] = {}
    for n, line in enumerate(text.splitlines(), 1):
        body, _, comment = line.partition(";")
        words = body.split()
        if not words:
            continue
        where = f"{source}:{n}"
        values: dict[str, float] = {}
        for word in words:
            letter, number = word[0].lower(), word[1:]
            if letter not in _WORDS:
                raise ToolTableError(f"{where}: {word!r} is not a tool table word (T P X Y Z "
                                     "A B C U V W D I J Q, then ; and a comment)")
            if letter in values:
                raise ToolTableError(f"{where}: {letter.upper()} is given twice")
            try:
                value = float(number)
            except ValueError:
                raise ToolTableError(f"{where}: {word!r}: {letter.upper()} needs a number"
                                     ) from None
            if not math.isfinite(value):
                raise ToolTableError(f"{where}: {word!r} is not a number")
            if letter in "tpq" and value != int(value):
                raise ToolTableError(f"{where}: {word!r}: {letter.upper()} must be an integer")
            values[letter] = value
        if "t" not in values:
            raise ToolTableError(f"{where}: a tool line needs its number (T)")
        number = int(values["t"])
        if number < 0:
            raise ToolTableError(f"{where}: tool T{number}: tool numbers are 0 or more")
        if number in out:
            raise ToolTableError(f"{where}: tool T{number} is listed twice")
        out[number] = Tool(number, int(values.get("p", number)),
                           {a: values[a] for a in OFFSET_AXES if a in values},
                           values.get("d", 0.0), values.get("i", 0.0), values.get("j", 0.0),
                           int(values.get("q", 0)), comment.strip())
    return out


def format_file(tools: dict[int, Tool]) -> str:
    """The table's text, by tool number (the words that are not 0, as LinuxCNC writes)."""
    lines = []
    for number in sorted(tools):
        t = tools[number]
        words = [f"T{t.number}", f"P{t.pocket}"]
        words += [f"{a.upper()}{t.offsets[a]:+.6f}" for a in OFFSET_AXES if t.offsets.get(a)]
        words += [f"D{t.diameter:.6f}"] if t.diameter else []
        words += [f"I{t.front_angle:+.6f}"] if t.front_angle else []
        words += [f"J{t.back_angle:+.6f}"] if t.back_angle else []
        words += [f"Q{t.orientation}"] if t.orientation else []
        lines.append(" ".join(words) + f" ;{t.comment}\n")
    return "".join(lines)
