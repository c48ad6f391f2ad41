"""A G-code file read a window at a time (``gcode.text.ProgramText``): the offline
commands' memory is the window, not the program (a 10⁶-line program's text is 30 MB).

The file is checked to be UTF-8 as a whole when it is opened (one pass, a chunk at a
time), so a bad byte is said before anything runs, as reading it whole did. Offsets are
bytes; a window is ``CHUNK`` bytes or more of whole lines, read with ``os.pread`` (the
file stays open; no shared position), one character per byte (``gcode.text``).
"""
from __future__ import annotations

import codecs
import os

from gcode.text import line_of_bytes, whole_lines, window_text

CHUNK = 1 << 20  # bytes a window reads (a longer line makes its window longer)


class FileText:
    """A program file as the interpreter reads it (:meth:`close` it, or drop it)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.file = open(path, "rb", buffering=0)  # (closed when dropped, too)
        self.fd = self.file.fileno()
        try:
            self.size = os.fstat(self.fd).st_size
            self._check_utf8()
            self.ends_with_newline = self.size > 0 and os.pread(
                self.fd, 1, self.size - 1) in (b"\n", b"\r")
        except BaseException:
            self.file.close()
            raise
        self.base, self.text = 0, ""  # the window last read

    def _check_utf8(self) -> None:
        """Raise ValueError, naming the byte and its line, at the first byte that is not
        UTF-8."""
        decoder = codecs.getincrementaldecoder("utf-8")()
        at, lines = 0, 1
        while at < self.size:
            data = os.pread(self.fd, CHUNK, at)
            if not data:
                break
            held = len(decoder.getstate()[0])  # (a character begun in the last chunk)
            try:
                decoder.decode(data, final=at + len(data) >= self.size)
            except UnicodeDecodeError as exc:
                bad = at - held + exc.start
                line = lines + data.count(b"\n", 0, max(0, bad - at))
                raise ValueError(
                    f"not UTF-8 text: byte 0x{exc.object[exc.start]:02x} at offset {bad} "
                    f"(line {line}): {exc.reason}") from None
            lines += data.count(b"\n")
            at += len(data)

    def window(self, offset: int, ahead: int = 0) -> tuple[int, str]:
        end = self.base + len(self.text)
        if self.base <= offset and (offset < end or end >= self.size) and \
                (offset + ahead <= end or end >= self.size):
            return self.base, self.text
        want = max(CHUNK, ahead + 1)
        data = b""
        while True:  # a window of whole lines (a line longer than a chunk: more of it)
            more = os.pread(self.fd, want + 1, offset + len(data))
            data += more
            at_end = offset + len(data) >= self.size
            cut = whole_lines(data, at_end)
            if cut or at_end or not more:
                break
            want *= 2
        self.base, self.text = offset, window_text(data[:cut])
        return self.base, self.text

    def line_text(self, raw: str) -> str:
        return line_of_bytes(raw)

    def close(self) -> None:
        self.file.close()
