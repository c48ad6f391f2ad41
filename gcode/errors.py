"""The interpreter's one error type: where (file, line, column), a stable code, a message."""
from __future__ import annotations

# stable codes: syntax, expression, parameter, modal, word, arc, feed, flow, unsupported,
# limit (loop/recursion guards), value
class GCodeError(ValueError):
    def __init__(self, code: str, message: str, line: int = 0, column: int = 0,
                 file: str = "", fatal: bool = False) -> None:
        super().__init__(message)
        self.code, self.message = code, message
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
    return GCodeError("unsupported", f"{feature} is not supported by snapcnc", column=column)
