"""Axis dynamics: steps -> motor angle -> screw -> carriage, one linear model per axis.

The commanded position is the summed steps times the step length.  The coprocessor spreads
a period's steps evenly over it, so within a period the command ramps linearly: the
continuous plant is discretised with a first-order hold (exact for a piecewise-linear
input), not a zero-order hold that would add half a period of lag.  Each mode is
``ω² / (s² + 2ζωs + ω²)``: the first is the motor following its commanded angle against
its magnetic stiffness under the axis's inertia (the lag and the ringing a stepper axis
shows), the optional second a structural mode in series.  A unit DC gain per mode puts
the carriage exactly on the command at rest.  Positions are relative to the job's origin,
so the filter state starts at zero (at rest) and rounding does not grow with the offset.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import signal

try:  # the C kernel behind signal.sosfilt, in place: ~10x less overhead on short blocks
    from scipy.signal._sosfilt import _sosfilt as _kernel
except ImportError:  # pragma: no cover - a scipy that moved it: the public call
    _kernel = None


def mode_sections(modes: list[tuple[float, float]], period_s: float) -> np.ndarray:
    """Second-order sections (scipy ``sos``) of the modes in series, the whole chain
    discretised with one first-order hold at ``period_s`` (discretising each mode apart
    would not be exact: the signal between two modes is not piecewise linear)."""
    poles, gain = [], 1.0
    for freq, damping in modes:
        w = 2 * math.pi * freq
        poles += list(np.roots([1.0, 2 * damping * w, w * w]))
        gain *= w * w
    a, b, c, d = signal.zpk2ss([], poles, gain)
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), period_s, method="foh")
    z, p, k = signal.ss2zpk(ad, bd, cd, dd)
    sos = signal.zpk2sos(z, p, k)
    dc = np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1))
    sos[0, :3] /= dc  # unit DC gain to the last bit: at rest the carriage is on the steps
    return sos


class AxisPlant:
    """One axis: commanded positions at the period ends in, carriage positions out."""

    def __init__(self, modes: list[tuple[float, float]], period_s: float) -> None:
        self.sos = np.ascontiguousarray(mode_sections(modes, period_s))
        self.state = np.zeros((1, len(self.sos), 2))  # at rest at the origin
        self.last = 0.0  # carriage at the end of the last period (relative to the origin)

    def run(self, command: np.ndarray) -> np.ndarray:
        """Carriage positions at the end of each period for the commanded positions there."""
        if not len(command):
            return np.zeros(0)
        if _kernel is None:
            out, zi = signal.sosfilt(self.sos, command, zi=self.state[0])
            self.state = zi[None]
        else:
            out = np.array(command, dtype=float, order="C")[None, :]
            _kernel(self.sos, out, self.state)
            out = out[0]
        self.last = float(out[-1])
        return out


def lag(modes: list[tuple[float, float]]) -> float:
    """Steady-state lag (s) behind a constant-velocity command: Σ 2ζ/ω over the modes."""
    return sum(2 * d / (2 * math.pi * f) for f, d in modes)
