"""The interpreter's one error type: where (file, line, column), a stable code, a message."""
from __future__ import annotations

from enum import StrEnum


class GCodeCode(StrEnum):
    """The interpreter's stable error codes (said with every error, also on the bus)."""
    SYNTAX = "syntax"  # the line cannot be read
    EXPRESSION = "expression"  # an expression cannot be evaluated
    PARAMETER = "parameter"  # a parameter's name or number
    RANGE = "range"  # a number out of the range the machine can hold
    MODAL = "modal"  # modal groups: two codes of one group, axes without a motion mode
    WORD = "word"  # a word missing, repeated or out of place
    ARC = "arc"  # an arc that cannot be made
    FEED = "feed"  # no feed, or a feed out of range
    FLOW = "flow"  # O-word control flow
    UNSUPPORTED = "unsupported"  # a feature refused by name
    LIMIT = "limit"  # loop and recursion guards
    ABORT = "abort"  # the program's own (ABORT,…): it ends there, with its text


class GCodeError(ValueError):
    def __init__(self, code: GCodeCode | str, message: str, line: int = 0, column: int = 0,
                 file: str = "", fatal: bool = False) -> None:
        super().__init__(message)
        self.code, self.message = GCodeCode(code).value, message
        self.line, self.column, self.file = line, column, file
        self.fatal = fatal  # the program's structure is broken: nothing after can be trusted

    def located(self, file: str, line: int, column: int | None = None) -> "GCodeError":
        self.file = self.file or file
        self.line = self.line or line
        if column is not None and not self.column:
            self.column = column
        return self

    def __str__(self) -> str:
        return f"{self.file or '<program>'}:{self.line}:{self.column}: {self.message}"


def unsupported(feature: str, column: int = 0) -> GCodeError:
    return GCodeError(GCodeCode.UNSUPPORTED,
                      f"{feature} is not supported by snapcnc", column=column)
