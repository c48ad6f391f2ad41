"""Quadrature encoders: A/B lines generated from the carriage position, decoded ×4.

A line of the scale is four counts; the A/B pair walks the Gray sequence 00, 10, 11, 01
as the carriage moves one count forward, and back as it returns.  The decoder samples
A/B at ``decoder_rate`` and looks each (previous, new) pair up in the transition table:
one step forward, one back, nothing, or both lines changed at once, an illegal transition
that it cannot count (it keeps its count and the error counter goes up), as a real
decoder does when the motion is too fast for its sampling.

Within a control period the carriage is interpolated linearly between the plant's period
ends; that is monotonic, so a period whose ends lie at most one count apart shows the
decoder at most one transition however often it samples, and only periods spanning two or
more counts are expanded to the decoder's sub-samples: the result is the decoder sampling
at its rate throughout, at a fraction of the cost.
"""
from __future__ import annotations

import numpy as np

GRAY = np.array([0b00, 0b10, 0b11, 0b01], dtype=np.int8)  # AB code of phase 0..3
ILLEGAL = 2  # table value for a transition that changes both lines


def _table() -> np.ndarray:
    phase_of = np.zeros(4, dtype=np.int64)
    phase_of[GRAY] = np.arange(4)
    table = np.zeros(16, dtype=np.int64)
    for prev in range(4):
        for new in range(4):
            step = (phase_of[new] - phase_of[prev]) % 4
            table[prev * 4 + new] = {0: 0, 1: 1, 3: -1, 2: ILLEGAL}[step]
    return table


TRANSITIONS = _table()


class QuadratureEncoder:
    """One channel: carriage positions (mm) at the period ends in, decoded counts out."""

    def __init__(self, counts_per_mm: float, origin_mm: float, oversample: int) -> None:
        self.counts_per_mm = counts_per_mm
        self.oversample = max(1, int(oversample))  # decoder samples per control period
        self.x = origin_mm  # carriage at the last sample
        self.phase = self._phase(np.array([origin_mm]))[0]  # scale position, in counts
        self.count = int(self.phase)  # the decoder starts on the home count
        self.illegal = 0

    def _phase(self, x: np.ndarray) -> np.ndarray:
        """The count the carriage is on (a count is centred on its nominal position)."""
        return np.floor(x * self.counts_per_mm + 0.5).astype(np.int64)

    def run(self, x: np.ndarray) -> np.ndarray:
        """Decoded counts at the end of each period for carriage positions ``x`` there."""
        if not len(x):
            return np.zeros(0, dtype=np.int64)
        phase = self._phase(x)
        prev_x = np.concatenate(([self.x], x[:-1]))
        prev_phase = np.concatenate(([self.phase], phase[:-1]))
        wide = np.abs(phase - prev_phase) >= 2
        if wide.any() and self.oversample > 1:
            reps = np.where(wide, self.oversample, 1)
            ends = np.cumsum(reps) - 1
            start = np.repeat(prev_x, reps)
            span = np.repeat(x - prev_x, reps)
            sub = np.arange(int(ends[-1]) + 1) - np.repeat(ends - reps + 1, reps) + 1
            frac = sub / np.repeat(reps, reps)
            samples = self._phase(start + span * frac)
        else:
            ends = np.arange(len(x))
            samples = phase
        codes = GRAY[samples & 3].astype(np.int64)
        prev_codes = np.concatenate(([GRAY[self.phase & 3]], codes[:-1]))
        steps = TRANSITIONS[prev_codes * 4 + codes]
        bad = steps == ILLEGAL
        self.illegal += int(bad.sum())
        steps[bad] = 0
        counts = self.count + np.cumsum(steps)[ends]
        self.count = int(counts[-1])
        self.x, self.phase = float(x[-1]), int(phase[-1])
        return counts
