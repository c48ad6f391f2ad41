"""The interpreter's parameter file on disk (format and contents: :mod:`gcode.parameters`):
read once at start — a corrupt file stops the interpreter with the file and line named,
never a silent reset —, written again (atomically: a whole new file renamed over the
old, so a crash leaves one or the other) whenever a program or a touch-off changed it."""
from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path

from gcode.parameters import format_file, parse


class ParameterStore:
    """The kept parameters (``path`` None: kept in memory only, for this process's life)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = None if path is None else Path(path)
        self.lock = threading.Lock()
        self.values: dict[int, float] = {}
        if self.path is not None and self.path.exists():
            try:
                text = self.path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise OSError(f"{self.path}: cannot read the parameter file: {exc}") from None
            self.values = parse(text, str(self.path))  # (ParameterFileError: said, named)

    def snapshot(self) -> dict[int, float]:
        with self.lock:
            return dict(self.values)

    def save(self, values: dict[int, float]) -> bool:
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
                    f.write(format_file(self.values))
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, self.path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
            return True
