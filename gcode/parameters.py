"""The parameters that outlive a program, in LinuxCNC's parameter file format (``.var``:
one ``NUMBER<TAB>VALUE`` line each, ascending) — pure: text in, values out, and back.

Kept, as LinuxCNC keeps them: the G28 and G30 positions (#5161–5169, #5181–5189), the
G92 offsets and whether they apply (#5210–5219), and the work offsets of G54 … G59.3
(#5221–5230, every 20 up to #5381–5390: the axes and the rotation).  Programs still start
in G54 (the system in effect is not kept: docs/manual.md "Work offsets").  The values are
in millimetres, as the interpreter keeps them.
"""
from __future__ import annotations

import math

from gcode.codes import P_G28, P_G30, P_G54, P_G92_ON, P_SYSTEM_STRIDE

PERSISTENT: tuple[int, ...] = (
    tuple(range(P_G28, P_G28 + 9)) + tuple(range(P_G30, P_G30 + 9))
    + tuple(range(P_G92_ON, P_G92_ON + 10))
    + tuple(n for s in range(9) for n in range(P_G54 + P_SYSTEM_STRIDE * s,
                                               P_G54 + P_SYSTEM_STRIDE * s + 10)))
PERSISTENT_SET = frozenset(PERSISTENT)


class ParameterFileError(ValueError):
    """A parameter file that cannot be used; the message names the file and the line."""


def parse(text: str, source: str) -> dict[int, float]:
    """The values of a parameter file; a line that is not ``NUMBER VALUE`` with a
    parameter kept here and a finite value is an error (never a silent reset)."""
    out: dict[int, float] = {}
    for n, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words:
            continue
        try:
            if len(words) != 2:
                raise ValueError
            number, value = int(words[0]), float(words[1])
        except ValueError:
            raise ParameterFileError(f"{source}:{n}: expected 'NUMBER VALUE', got "
                                     f"{line.strip()[:60]!r}") from None
        if number not in PERSISTENT_SET:
            raise ParameterFileError(f"{source}:{n}: parameter #{number} is not one that is "
                                     "kept (G28/G30 positions, G92, work offsets)")
        if not math.isfinite(value):
            raise ParameterFileError(f"{source}:{n}: #{number} = {words[1]} is not a number")
        if number in out:
            raise ParameterFileError(f"{source}:{n}: #{number} is given twice")
        out[number] = value
    return out


def format_file(values: dict[int, float]) -> str:
    """The file's text: every kept parameter, ascending (missing ones 0)."""
    return "".join(f"{n}\t{values.get(n, 0.0):.6f}\n" for n in PERSISTENT)


def kept(params: list[float]) -> dict[int, float]:
    """The kept parameters of an interpreter's parameter table."""
    return {n: params[n] for n in PERSISTENT}
