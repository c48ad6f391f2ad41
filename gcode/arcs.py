"""G2/G3 geometry in the active plane (pure): centre from I/J/K or R, radius check, sweep.

Plane axes (first, second, normal): G17 (X, Y, Z), G18 (Z, X, Y), G19 (Y, Z, X); G3 is
counter-clockwise about +normal (first × second), G2 clockwise.  The radius check is the
one LinuxCNC applies to centre-format arcs (corpus ``interp-bad/README.arc-radius-
tolerance``): absolute thresholds 2·0.01·√2 mm (metric) or 2·0.001·√2 in (imperial),
relative 0.1 %.
"""
from __future__ import annotations

import math

from gcode.errors import GCodeCode, GCodeError

PLANES = {17: (0, 1, 2), 18: (2, 0, 1), 19: (1, 2, 0)}
AXIS = "XYZ"
REL_TOL = 0.001


def abs_tolerance(inches: bool) -> float:
    """In program units."""
    return 2 * (0.001 if inches else 0.01) * math.sqrt(2)


def radius_tolerance(inches: bool) -> float:
    """How far an R-format arc's radius may fall short of half its chord (program
    units): LinuxCNC's TOLERANCE_INCH / TOLERANCE_MM; within it the centre is the
    chord's midpoint (a semicircle)."""
    return 0.00005 if inches else 0.00127


def check_radius(start: tuple[float, float], center: tuple[float, float],
                 end: tuple[float, float], plane: int, inches: bool) -> None:
    """Raise LinuxCNC's error when the radii to start and end differ too much (program units)."""
    r1 = math.hypot(start[0] - center[0], start[1] - center[1])
    r2 = math.hypot(end[0] - center[0], end[1] - center[1])
    abs_err = abs(r1 - r2)
    rel_err = abs_err / max(r1, r2) if max(r1, r2) > 0 else 0.0
    t_abs = abs_tolerance(inches)
    if abs_err > 100 * t_abs or (abs_err > t_abs and rel_err > REL_TOL):
        a, b, _ = (AXIS[i] for i in PLANES[plane])
        raise GCodeError(
            GCodeCode.ARC, "Radius to end of arc differs from radius to start: "
            f"start=({a}{start[0]:.4f},{b}{start[1]:.4f}) "
            f"center=({a}{center[0]:.4f},{b}{center[1]:.4f}) "
            f"end=({a}{end[0]:.4f},{b}{end[1]:.4f}) r1={r1:.4f} r2={r2:.4f} "
            f"abs_err={abs_err:.4g} rel_err={rel_err * 100:.4f}%")
    if r1 == 0.0 or r2 == 0.0:
        raise GCodeError(GCodeCode.ARC, "Zero-radius arc")


def center_from_radius(start: tuple[float, float], end: tuple[float, float], radius: float,
                       clockwise: bool, tolerance: float) -> tuple[float, float]:
    """Centre of the R-format arc; R < 0 asks for the arc of more than half a turn."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    chord = math.hypot(dx, dy)
    if chord == 0.0:
        raise GCodeError(GCodeCode.ARC, "Current point same as end point of arc")
    r = abs(radius)
    half = chord / 2.0
    if r < half:
        if half - r > tolerance:
            raise GCodeError(GCodeCode.ARC, "Arc radius too small to reach end point")
        r = half
    h = math.sqrt(max(0.0, r * r - half * half))
    # left of the chord for a counter-clockwise minor arc; R < 0 or clockwise flips it
    side = 1.0 if (not clockwise) == (radius > 0) else -1.0
    mx, my = start[0] + dx / 2.0, start[1] + dy / 2.0
    return (mx - side * h * dy / chord, my + side * h * dx / chord)


def sweep_angle(start: tuple[float, float], center: tuple[float, float],
                end: tuple[float, float], clockwise: bool, turns: int) -> float:
    """The total angle travelled (> 0): start == end is a full circle; P adds turns."""
    a0 = math.atan2(start[1] - center[1], start[0] - center[0])
    a1 = math.atan2(end[1] - center[1], end[0] - center[0])
    delta = (a0 - a1) if clockwise else (a1 - a0)
    delta %= 2 * math.pi
    if delta <= 1e-12:
        delta = 2 * math.pi
    return delta + 2 * math.pi * (turns - 1)
