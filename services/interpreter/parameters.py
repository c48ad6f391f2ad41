"""The files the interpreter keeps between programs, as LinuxCNC keeps them: the parameter
file (``.var``: :mod:`gcode.parameters`) and the tool table (``.tbl``: :mod:`gcode.tools`).
Each is read once at start — a corrupt file stops the interpreter with the file and line
named, never a silent reset — and written again (atomically: a whole new file renamed
over the old, so a crash leaves one or the other) whenever a program, a touch-off or a
G10 L1/L10/L11 changed it."""
from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable

from gcode import parameters, tools


class KeptFile:
    """Values kept in a file (``path`` None: kept in memory only, for this process's
    life), read with ``parse(text, source)`` and written with ``format_file(values)``."""

    def __init__(self, path: str | Path | None, parse: Callable[[str, str], dict],
                 format_file: Callable[[dict], str], what: str) -> None:
        self.path = None if path is None else Path(path)
        self.format_file, self.what = format_file, what
        self.lock = threading.Lock()
        self.values: dict[Any, Any] = {}
        if self.path is not None and self.path.exists():
            try:
                text = self.path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise OSError(f"{self.path}: cannot read the {what}: {exc}") from None
            self.values = parse(text, str(self.path))  # (its error: said, named)

    def snapshot(self) -> dict:
        with self.lock:
            return dict(self.values)

    def save(self, values: dict) -> bool:
        """Keep ``values``; the file written again if they changed (True then)."""
        with self.lock:
            if values == self.values:
                return False
            self.values = dict(values)
            if self.path is None:
                return True
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    f.write(self.format_file(self.values))
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, self.path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
            return True


def parameter_store(path: str | Path | None) -> KeptFile:
    """The work offsets, G92 and G28/G30 positions (LinuxCNC's parameter file)."""
    return KeptFile(path, parameters.parse, parameters.format_file, "parameter file")


def tool_table_store(path: str | Path | None) -> KeptFile:
    """The tool table (LinuxCNC's ``.tbl``)."""
    return KeptFile(path, tools.parse, tools.format_file, "tool table")
