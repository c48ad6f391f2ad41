"""Writes examples/butterfly.ngc and examples/pocket.ngc (the programs of the thesis's
Tables 3 and 4, which it does not publish): ``python examples/generate.py``.

butterfly: Fay's butterfly curve r = e^cos t − 2 cos 4t − sin⁵(t/12), scaled to about
40 mm across (1073 mm of path, 29 s at the feed of 40 mm/s, as the thesis's took 30 s
with the trapezoid), as 120 arcs through consecutive triples of points: many radii.
pocket: a 60 mm square pocket cleared by concentric squares 10 mm apart, right-angle
corners; G0 at the start (to the first corner) and at the end (out and home), feed
40 mm/s (F2400): 13-18 s with the three profiles, near the thesis's 10-15 s.
"""
from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).resolve().parent


def butterfly(points: int = 241, scale: float = 5.0) -> str:
    def p(t: float) -> tuple[float, float]:
        r = math.exp(math.cos(t)) - 2 * math.cos(4 * t) - math.sin(t / 12) ** 5
        return scale * r * math.sin(t), scale * r * math.cos(t)
    pts = [p(24 * math.pi * i / (points - 1) / 2) for i in range(points)]  # t in [0, 12π]
    lines = ["(butterfly.ngc: Fay's butterfly as arcs through point triples; generate.py)",
             "G21 G90 G17 G94", f"G0 X{pts[0][0]:.4f} Y{pts[0][1]:.4f}", "G1 F2400"]
    for k in range(0, points - 2, 2):
        (x0, y0), (x1, y1), (x2, y2) = pts[k], pts[k + 1], pts[k + 2]
        d = 2 * (x0 * (y1 - y2) + x1 * (y2 - y0) + x2 * (y0 - y1))
        if abs(d) < 1e-9:
            lines.append(f"G1 X{x2:.4f} Y{y2:.4f}")
            continue
        s0, s1, s2 = x0 * x0 + y0 * y0, x1 * x1 + y1 * y1, x2 * x2 + y2 * y2
        cx = (s0 * (y1 - y2) + s1 * (y2 - y0) + s2 * (y0 - y1)) / d
        cy = (s0 * (x2 - x1) + s1 * (x0 - x2) + s2 * (x1 - x0)) / d
        ccw = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) > 0
        lines.append(f"{'G3' if ccw else 'G2'} X{x2:.4f} Y{y2:.4f} I{cx - x0:.4f} "
                     f"J{cy - y0:.4f}")
    lines += ["G0 X0 Y0", "M30"]
    return "\n".join(lines) + "\n"


def pocket(size: float = 60.0, step: float = 10.0) -> str:
    h = size / 2
    lines = ["(pocket.ngc: a square pocket of concentric squares; generate.py)",
             "G21 G90 G17 G94", f"G0 X{-h:.3f} Y{-h:.3f} Z2", "G1 Z0 F600", "F2400"]
    while h > 0:
        lines += [f"G1 X{-h:.3f} Y{-h:.3f}", f"X{h:.3f}", f"Y{h:.3f}", f"X{-h:.3f}",
                  f"Y{-h:.3f}"]
        h -= step
    lines += ["G1 X0 Y0", "G0 Z2", "G0 X0 Y0", "M30"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    (HERE / "butterfly.ngc").write_text(butterfly())
    (HERE / "pocket.ngc").write_text(pocket())
