"""Acceleration spectra (thesis Fig. 6): the single-sided amplitude 2·|FFT|/N."""
from __future__ import annotations

import numpy as np


def amplitude_spectrum(signal: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies in Hz, amplitudes) of a signal sampled at ``rate`` Hz."""
    n = len(signal)
    return np.fft.rfftfreq(n, 1.0 / rate), 2.0 * np.abs(np.fft.rfft(signal)) / n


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
