"""What every benchmark command shares: the machine it ran on, JSON or text output."""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Callable

import numpy as np


def machine() -> dict:
    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "system": platform.platform()}


def _plain(value):
    """numpy scalars and arrays as JSON numbers and lists."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def report(result: dict, as_json: bool, render: Callable[[dict], list[str]]) -> None:
    """Print ``result`` (with the machine) as JSON, or as the lines ``render`` makes."""
    result = {"machine": machine(), **result}
    if as_json:
        print(json.dumps(result, indent=1, default=_plain))
        return
    m = result["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}")
    for line in render(result):
        print(line)
