"""``spectrum``'s storage: the acceleration samples and the by-parts FFT's matrices in
temporary files, so memory is a block whatever the program's duration (the disk holds
8 bytes a sample per axis, 4 more per axis for its amplitudes, and 32 bytes per point of
the convolution's length, 2–4 times the samples: 11.6 GB for 84 million samples, 23.4
hours at 1 kHz)."""
from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from motion.spectrum import (Reader, amplitude_spectrum, amplitudes_by_parts,
                             chirp_transform, convolution_shape)

IN_CORE = 1 << 18  # samples: up to this many (4.4 min at 1 kHz) one FFT in memory does it
# (numpy's FFT of an awkward length holds about 100 bytes a sample: 200 MB at 2²¹)
BLOCK = 1 << 19  # complex elements (8 MB) a block of the by-parts FFT holds at a time


def _reader(path: Path) -> Reader:
    return lambda i0, i1: np.fromfile(path, dtype=np.float64, count=i1 - i0, offset=8 * i0)


class FileMatrix:
    """An (R, C) complex128 matrix in a file, read and written by row and column slices
    with one system call a row: nothing of it is mapped into memory (a mapped file's
    column reads would fault in 64 kB around every row)."""

    def __init__(self, path: Path, shape: tuple[int, int],
                 moved: Callable[[int], None]) -> None:
        self.shape, self.moved = shape, moved  # ``moved(n)``: n more elements read or written
        self.fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
        os.ftruncate(self.fd, shape[0] * shape[1] * 16)

    def _rows_cols(self, key) -> tuple[range, slice]:
        rows, cols = key if isinstance(key, tuple) else (key, slice(None))
        return range(*rows.indices(self.shape[0])), slice(*cols.indices(self.shape[1]))

    def __getitem__(self, key) -> np.ndarray:
        rows, cols = self._rows_cols(key)
        out = np.empty((len(rows), cols.stop - cols.start), dtype=np.complex128)
        self.moved(out.size)
        if cols.stop - cols.start == self.shape[1]:
            os.preadv(self.fd, [out], rows.start * self.shape[1] * 16)
            return out
        for i, r in enumerate(rows):
            os.preadv(self.fd, [out[i]], (r * self.shape[1] + cols.start) * 16)
        return out

    def __setitem__(self, key, values: np.ndarray) -> None:
        rows, cols = self._rows_cols(key)
        values = np.ascontiguousarray(values, dtype=np.complex128)
        self.moved(values.size)
        if cols.stop - cols.start == self.shape[1]:
            os.pwritev(self.fd, [values], rows.start * self.shape[1] * 16)
            return
        for i, r in enumerate(rows):
            os.pwritev(self.fd, [values[i]], (r * self.shape[1] + cols.start) * 16)

    def close(self) -> None:
        os.close(self.fd)


class AccelerationFiles:
    """Each axis's acceleration samples appended to its own file as they come."""

    def __init__(self, rate: float, axes: tuple[str, ...], folder: Path) -> None:
        self.rate, self.axes, self.folder, self.count = rate, axes, folder, 0
        self.paths = [folder / f"a_{ax}.f64" for ax in axes]
        self.files = [open(p, "wb") for p in self.paths]

    def chunk(self, t, state) -> None:
        """A ``Sampling`` chunk: ``state[2]`` is the acceleration, an axis a row."""
        for f, a in zip(self.files, state[2]):
            f.write(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        self.count += len(t)

    def spectra(self, progress: Callable[[float], None] = lambda share: None
                ) -> dict[str, Reader]:
        """Each axis's n // 2 + 1 amplitudes, readable by range: from one FFT in memory
        up to ``IN_CORE`` samples, else by parts (``motion.spectrum``) into a file, its
        ``progress`` the share of the matrices' reads and writes done."""
        for f in self.files:
            f.close()
        n, block = self.count, BLOCK
        if n <= IN_CORE:
            amps = {ax: amplitude_spectrum(np.fromfile(p, dtype=np.float64), self.rate)[1]
                    for ax, p in zip(self.axes, self.paths)}
            return {ax: (lambda i0, i1, a=a: a[i0:i1]) for ax, a in amps.items()}
        shape = convolution_shape(n)
        # elements moved: the kernel's fill and FFT (1 + 4 matrices), then each axis's
        # fill, FFT, product (3), inverse FFT and read-out (1 + 4 + 3 + 4 + 1/2)
        total, done = shape[0] * shape[1] * (5 + 12.5 * len(self.axes)), [0]

        def moved(count: int) -> None:
            done[0] += count
            progress(min(done[0] / total, 1.0))
        kernel = FileMatrix(self.folder / "kernel.c128", shape, moved)
        work = FileMatrix(self.folder / "work.c128", shape, moved)
        chirp_transform(n, kernel, block)
        readers = {}
        for ax, p in zip(self.axes, self.paths):
            out = self.folder / f"amps_{ax}.f64"
            with open(out, "wb") as f:
                for amps in amplitudes_by_parts(_reader(p), n, work, kernel, block):
                    f.write(amps.tobytes())
            p.unlink()
            readers[ax] = _reader(out)
        kernel.close()
        work.close()
        return readers
