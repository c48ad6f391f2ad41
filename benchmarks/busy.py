"""CPU-bound busy processes beside a run: the load a user's other work puts on the host.

Each is ``python -c "while True: pass"`` under a hard time bound (it ends by itself even
if the caller dies), stopped on exit.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from typing import Iterator

BUSY = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end: pass\n"


@contextlib.contextmanager
def busy(per_core: float, seconds: float = 600.0) -> Iterator[int]:
    """``per_core`` busy processes per CPU core (rounded) for at most ``seconds``; yields
    how many run."""
    count = round(per_core * (os.cpu_count() or 1))
    procs = [subprocess.Popen([sys.executable, "-c", BUSY.format(s=seconds)],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
             for _ in range(count)]
    try:
        yield count
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()
