"""Where ``snapcnc plan`` sends exact samples as they are made (:class:`Sampling`
chunks): the limit check of ``--verify`` and the ``--out`` file (CSV or NPZ), each in
bounded memory; a file is written under a temporary name and appears whole, or not at
all when planning fails."""
from __future__ import annotations

import contextlib
import csv
import os
import zipfile
from pathlib import Path

import numpy as np

from motion.profiles import DERIVATIVES
from protocol.config import MachineConfig

AXES = ("x", "y", "z")
NAMES = ("position", "v", "a", "j", "snap")


class LimitCheck:
    """The largest |v| |a| |j| |snap| of the sampled motion, per axis and of the path,
    against the machine's limits; only the derivatives every move's profile limits are
    judged (a trapezoid limits v and a; jerk adds j; snap all four)."""

    def __init__(self, cfg: MachineConfig, rate: float) -> None:
        self.rate = rate
        self.axis_limits = np.array([a.limits for a in cfg.axes]).T  # (4, 3)
        self.path_limits = np.array(cfg.path_limits)
        self.axis_peak = np.zeros((4, 3))
        self.path_peak = np.zeros(4)
        self.count = 0
        self.order = 4

    def move(self, move) -> None:
        order = move.profile.order if hasattr(move, "profile") else move.order
        self.order = min(self.order, order)

    def chunk(self, t: np.ndarray, state: np.ndarray) -> None:
        self.count += t.size
        if not t.size:
            return
        self.axis_peak = np.maximum(self.axis_peak, np.abs(state[1:5]).max(axis=2))
        self.path_peak = np.maximum(self.path_peak,
                                    np.linalg.norm(state[1:5], axis=1).max(axis=1))

    def result(self) -> dict:
        names = DERIVATIVES[:self.order]
        out = []
        for r, name in enumerate(names):
            for i, ax in enumerate(AXES):
                peak, lim = self.axis_peak[r, i], self.axis_limits[r, i]
                if peak > lim * (1 + 1e-6):
                    out.append(f"{ax} |{name}| {peak:.6g} > {lim:g}")
            if self.path_peak[r] > self.path_limits[r] * (1 + 1e-6):
                out.append(f"path |{name}| {self.path_peak[r]:.6g} > "
                           f"{self.path_limits[r]:g}")
        return {"rate": self.rate, "samples": self.count, "limited": list(names),
                "violations": out}


class SampleFile:
    """t, position, v, a, j, snap per axis: CSV rows as they come, or NPZ arrays (each
    kept in a temporary file until the end, then zipped as ``numpy.savez_compressed``
    would: compressed ``.npy`` members)."""

    def __init__(self, path: str, rate: float) -> None:
        self.path, self.partial, self.rate = path, path + ".partial", rate
        self.count = 0
        self.npz = path.endswith(".npz")
        if self.npz:
            self.parts = {n: open(f"{self.partial}.{n}", "wb") for n in ("t",) + NAMES}
        else:
            self.file = open(self.partial, "w", newline="")
            self.csv = csv.writer(self.file)
            self.csv.writerow(["t"] + [f"{n}_{a}" if n != "position" else a
                                       for n in NAMES for a in AXES])

    def chunk(self, t: np.ndarray, state: np.ndarray) -> None:
        self.count += t.size
        if self.npz:
            self.parts["t"].write(np.ascontiguousarray(t, dtype=np.float64).tobytes())
            for i, n in enumerate(NAMES):
                self.parts[n].write(np.ascontiguousarray(state[i].T).tobytes())
        else:
            self.csv.writerows(np.column_stack([t] + [state[i, j] for i in range(5)
                                                      for j in range(3)]).tolist())

    def close(self) -> dict:
        """Finish the file under its name: {"count", "file"}."""
        if self.npz:
            with zipfile.ZipFile(self.partial, "w", zipfile.ZIP_DEFLATED,
                                 allowZip64=True) as zf:
                for n, f in self.parts.items():
                    f.close()
                    shape = (self.count,) if n == "t" else (self.count, 3)
                    with zf.open(n + ".npy", "w", force_zip64=True) as member, \
                            open(f.name, "rb") as raw:
                        np.lib.format.write_array_header_1_0(
                            member, {"descr": "<f8", "fortran_order": False, "shape": shape})
                        while block := raw.read(1 << 20):
                            member.write(block)
                    os.unlink(f.name)
        else:
            self.file.close()
        os.replace(self.partial, self.path)
        return {"count": self.count, "file": self.path}

    def abort(self) -> None:
        """Planning failed: leave nothing behind."""
        for f in (list(self.parts.values()) if self.npz else [self.file]):
            with contextlib.suppress(OSError):  # (a flush that fails: the file goes anyway)
                f.close()
            Path(f.name).unlink(missing_ok=True)
        Path(self.partial).unlink(missing_ok=True)
