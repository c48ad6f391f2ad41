"""How far executed motion strays from the programmed path (pure): the check that the
tolerance holds on what the machine is sent, not on what a planner expects.

The programmed path — lines, arcs and helices exactly as the interpreter reads them —
is sampled every ``spacing`` mm; a point's distance to the path is its distance to the
nearest sample, which overstates the true distance by at most ``spacing``/2 (so a check
against ``tolerance + spacing/2`` never passes motion that strays further).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from motion.arcs import HelixGeometry
from gcode import blocks as b
from gcode.interpreter import Interpreter, Options

SPACING = 2e-4  # mm between the programmed path's samples


def programmed_points(text: str, origin=(0.0, 0.0, 0.0), spacing: float = SPACING
                      ) -> np.ndarray:
    """Points along every motion block of ``text`` at most ``spacing`` apart: (N, 3)."""
    parts = [np.asarray(origin, dtype=float)[None, :]]
    for block in Interpreter(text, Options(origin=tuple(origin))).blocks():
        if isinstance(block, b.Line):
            a, e = np.asarray(block.start, float), np.asarray(block.end, float)
            n = max(1, math.ceil(float(np.linalg.norm(e - a)) / spacing))
            s = np.linspace(0.0, 1.0, n + 1)[:, None]
            parts.append(a + s * (e - a))
        elif isinstance(block, b.Arc):
            g = HelixGeometry.build(block.start, block.center, block.normal, block.sweep,
                                    block.end)
            n = max(1, math.ceil(g.length / spacing))
            phi = np.linspace(0.0, g.sweep, n + 1)
            f = (phi / g.sweep)[:, None]
            parts.append(g.center + g.radius * (np.cos(phi)[:, None] * g.u
                                                + np.sin(phi)[:, None] * g.w)
                         + g.normal * g.rise * f + g.drift * f)
    return np.concatenate(parts)


def path_deviation(points: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Distance of each of ``samples`` (N, 3) to the sampled path ``points``."""
    return cKDTree(points).query(samples, k=1)[0]
