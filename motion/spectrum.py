"""Acceleration spectra (thesis Fig. 6): the single-sided amplitude 2·|FFT|/N.

A long program's signal does not fit in memory (a day at 1 kHz is 10⁸ samples), so the
same spectrum is also computed *by parts*: Bluestein's chirp turns the length-N DFT into
a cyclic convolution of a power-of-two length M ≥ 2N−1, and each length-M FFT is done in
four steps over an R × C matrix (columns, twiddles, rows), a block of columns or rows at
a time. The storage is the caller's: any (R, C) complex ``matrix`` read and written by
slices, ``m[i0:i1]`` and ``m[:, j0:j1]`` (an array, or a file that reads and writes just
those elements), which keeps this module free of I/O. The result is the same DFT, to
rounding (the tests compare it with ``numpy.fft.rfft``: within 1e-12 of the largest
amplitude).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

Matrix = np.ndarray  # or anything read and written by row and column slices like one
Reader = Callable[[int, int], np.ndarray]  # samples [i0, i1) of a signal


def amplitude_spectrum(signal: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies in Hz, amplitudes) of a signal sampled at ``rate`` Hz."""
    n = len(signal)
    return np.fft.rfftfreq(n, 1.0 / rate), 2.0 * np.abs(np.fft.rfft(signal)) / n


def bin_frequencies(k: np.ndarray, n: int, rate: float) -> np.ndarray:
    """The frequencies of bins ``k`` of an n-sample DFT at ``rate`` Hz, as
    ``numpy.fft.rfftfreq`` computes them."""
    return k * (1.0 / (n * (1.0 / rate)))


def threshold_frequency(freqs: np.ndarray, amps: np.ndarray, threshold: float
                        ) -> dict[str, float]:
    """Where the spectrum drops under ``threshold`` for good: the last bin at or above
    it, the first bin of the tail under it, and the crossing interpolated between them."""
    above = np.flatnonzero(amps >= threshold)
    if above.size == 0:
        return {"last_above": 0.0, "first_below": 0.0, "crossing": 0.0}
    i = int(above[-1])
    if i + 1 >= len(freqs):
        f = float(freqs[i])
        return {"last_above": f, "first_below": float("inf"), "crossing": float("inf")}
    f1, f2, a1, a2 = freqs[i], freqs[i + 1], amps[i], amps[i + 1]
    crossing = f1 + (a1 - threshold) / (a1 - a2) * (f2 - f1) if a1 != a2 else f1
    return {"last_above": float(f1), "first_below": float(f2), "crossing": float(crossing)}


def threshold_frequency_by_parts(amps: Reader, bins: int, n: int, rate: float,
                                 threshold: float, block: int) -> dict[str, float]:
    """``threshold_frequency`` of ``bins`` amplitudes read ``block`` at a time from the
    end: the last bin at or above the threshold and the one after it are all it needs."""
    for i1 in range(bins, 0, -block):
        i0 = max(0, i1 - block)
        above = np.flatnonzero(amps(i0, i1) >= threshold)
        if above.size:
            i = i0 + int(above[-1])
            k = np.arange(i, min(i + 2, bins))
            return threshold_frequency(bin_frequencies(k, n, rate), amps(i, k[-1] + 1),
                                       threshold)
    return threshold_frequency(np.zeros(0), np.zeros(0), threshold)


ROWS_MAX = 4096  # a column block is a read per row


def convolution_shape(n: int) -> tuple[int, int]:
    """(R, C): the matrix of the power-of-two length R·C ≥ 2n − 1 a length-n DFT is
    convolved in: square (or twice as wide as tall) up to ``ROWS_MAX`` rows, wider after."""
    p = max(1, int(2 * n - 2).bit_length())
    rows = min(1 << (p // 2), ROWS_MAX)
    return rows, (1 << p) // rows


def chirp(m: np.ndarray, n: int) -> np.ndarray:
    """exp(−iπ m²/n), exact for any m < 2³¹: m² is reduced modulo 2n in integers first."""
    m = np.asarray(m, dtype=np.int64)
    return np.exp((-1j * np.pi / n) * ((m * m) % (2 * n)))


def _twiddles(rows: np.ndarray, cols: np.ndarray, length: int, sign: float) -> np.ndarray:
    """exp(sign·2πi·r·c/length) on the grid rows × cols, the product reduced in integers."""
    rc = (rows.astype(np.int64)[:, None] * cols.astype(np.int64)[None, :]) % length
    return np.exp((sign * 2j * np.pi / length) * rc)


def _steps(count: int, size: int) -> Iterator[tuple[int, int]]:
    for i0 in range(0, count, size):
        yield i0, min(i0 + size, count)


def fft_four_step(matrix: Matrix, shape: tuple[int, int], block: int) -> None:
    """In place: the FFT of x[n1 + C·n2] = matrix[n2, n1] (natural order) leaves
    X[R·k1 + k2] at matrix[k2, k1] (transposed order). ``block`` elements at a time."""
    r, c = shape
    for j0, j1 in _steps(c, max(1, block // r)):
        y = np.fft.fft(matrix[:, j0:j1], axis=0)
        y *= _twiddles(np.arange(r), np.arange(j0, j1), r * c, -1.0)
        matrix[:, j0:j1] = y
    for i0, i1 in _steps(r, max(1, block // c)):
        matrix[i0:i1] = np.fft.fft(matrix[i0:i1], axis=1)


def ifft_four_step(matrix: Matrix, shape: tuple[int, int], block: int) -> None:
    """In place, the inverse of ``fft_four_step``: transposed order in, natural order
    out, scaled by 1/(R·C) as ``numpy.fft.ifft``."""
    r, c = shape
    for i0, i1 in _steps(r, max(1, block // c)):
        y = np.fft.ifft(matrix[i0:i1], axis=1)
        y *= _twiddles(np.arange(i0, i1), np.arange(c), r * c, 1.0)
        matrix[i0:i1] = y
    for j0, j1 in _steps(c, max(1, block // r)):
        matrix[:, j0:j1] = np.fft.ifft(matrix[:, j0:j1], axis=0)


def chirp_transform(n: int, kernel: Matrix, block: int) -> None:
    """Fill ``kernel`` with the FFT of Bluestein's kernel conj(chirp) wrapped around the
    convolution's length; it depends on n alone, so one serves every signal."""
    r, c = convolution_shape(n)
    length = r * c
    for i0, i1 in _steps(r, max(1, block // c)):
        idx = np.arange(i0 * c, i1 * c, dtype=np.int64)
        lag = np.where(idx < n, idx, length - idx)
        kernel[i0:i1] = np.where(lag < n, np.conj(chirp(np.minimum(lag, n - 1), n)), 0.0
                                 ).reshape(i1 - i0, c)
    fft_four_step(kernel, (r, c), block)


def amplitudes_by_parts(signal: Reader, n: int, work: Matrix, kernel: Matrix,
                        block: int) -> Iterator[np.ndarray]:
    """The n // 2 + 1 amplitudes 2·|X_k|/n of an n-sample real signal, in order, in
    chunks; ``kernel`` holds ``chirp_transform(n, …)``, ``work`` is overwritten."""
    r, c = convolution_shape(n)
    rows = max(1, block // c)
    for i0, i1 in _steps(r, rows):
        idx = np.arange(i0 * c, i1 * c, dtype=np.int64)
        a = np.zeros(idx.size, dtype=complex)
        inside = idx < n
        if inside.any():
            a[inside] = signal(int(idx[inside][0]), int(idx[inside][-1]) + 1) \
                * chirp(idx[inside], n)
        work[i0:i1] = a.reshape(i1 - i0, c)
    fft_four_step(work, (r, c), block)
    for i0, i1 in _steps(r, rows):
        work[i0:i1] = work[i0:i1] * kernel[i0:i1]
    ifft_four_step(work, (r, c), block)
    bins = n // 2 + 1
    for i0, i1 in _steps(r, rows):
        k0, k1 = i0 * c, min(i1 * c, bins)
        if k0 >= bins:
            break
        conv = work[i0:i1].reshape(-1)[:k1 - k0]
        yield 2.0 * np.abs(conv * chirp(np.arange(k0, k1), n)) / n
