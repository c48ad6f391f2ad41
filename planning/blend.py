"""The blender's core (pure): path control, and the blend kind it asks for, for the process
and ``snapcnc plan`` — the default look-ahead over many moves
(:mod:`planning.blend_lookahead`), the superposition blend (one move ahead,
:mod:`planning.blend_superposition`) or the polynomial one (:mod:`planning.blend_polynomial`);
each places the moves on the clock as :class:`planning.placed.Placed`.

Path control, as the program and the run set it: the machine's ``tolerance`` and
``blend`` mode, overridden by the run, then G64 [P] [Q] (blend; P the tolerance in mm,
Q the naive-CAM merge) and G61 (exact path: stop where the path turns) / G61.1 (exact
stop: stop after every move) in the program.  A corner blends when both of its moves were
programmed in blend mode with a tolerance > 0, within the smaller of their tolerances.
Under the superposition blend, moves that may be blended are planned with half the top
derivative's limit (snap for 15 segments, jerk for 7, acceleration for trapezoids), path
and axes: that derivative is piecewise constant, so two overlapping moves could otherwise
add up to 2·sin(θ/2) of it; halved, any two sum within the limit, and the search bounds
the rest. The planner hands every blend moves at full limits; the superposition blend
halves them itself and keeps, chunk by chunk, whichever of blending and exact stops ends
sooner (:mod:`planning.blend_floor`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from motion.profiles import Limits
from planning.blend_floor import floored, floored_superposition
from planning.blend_lookahead import floored_lookahead
from planning.blend_polynomial import PolyBlender
from planning.placed import Placed

MERGE_SHARE = 0.05  # of the tolerance the naive-CAM merge takes when G64 names no Q: half
# left the filter too little at the merged lines' corners (a turn of 0.05 mm chords of a
# 20 mm circle at F6000, G64 P0.02 / 0.05 / 0.2 under jerk: 10.3 / 7.0 / 4.0 s, 3.6 / 3.3 /
# 3.3 s merging nothing; a tenth still 8.7 s at P0.02 under snap); a twentieth is within
# 1.1 % of merging nothing on these, and contour.ngc keeps what the merge gains it (its
# jerk and snap times 1.3 and 1.7 times sooner than without)


@dataclass
class PathControl:
    """What the program and the run say about blending, as the blocks go by."""

    tolerance: float  # mm
    mode: str  # lookahead | superposition | polynomial | none
    exact_stop: bool = False  # G61 / G61.1 in effect
    stop_each: bool = False  # G61.1: a stop after every move, even in line
    merge: float = 0.0  # mm, G64 Q: the naive-CAM merge (look-ahead only)

    def update(self, mode: str, tolerance: Optional[float], default: float,
               merge: Optional[float] = None) -> None:
        """A path_control block: exact_path / exact_stop (G61, G61.1) or blend
        (G64 [P] [Q])."""
        self.exact_stop = mode != "blend"
        self.stop_each = mode == "exact_stop"
        if mode == "blend":
            self.tolerance = default if tolerance is None else tolerance
            # G64 without Q merges within a twentieth of the tolerance (LinuxCNC: all of P,
            # and its path may stray by P + Q; here the merge and the blend share P)
            self.merge = MERGE_SHARE * self.tolerance if merge is None else merge

    @property
    def blending(self) -> bool:
        return self.mode != "none" and not self.exact_stop and self.tolerance > 0

    @property
    def lookahead(self) -> bool:
        return self.mode == "lookahead"


def make_blender(mode: str, path: Limits, axes: list[Limits]):
    """The blender a path-control mode asks for (the same for the process and offline)."""
    if mode == "lookahead":
        return floored_lookahead(path, axes)
    if mode == "polynomial":
        return floored(PolyBlender(path, axes))
    return floored_superposition(path, axes)


def add_move(blender, control: PathControl, move, order: int, tolerance: float, line: int,
             payload: Any) -> list[Placed]:
    """One move into ``blender`` as path control says: the naive-CAM merge for the
    look-ahead, and a stop after it under G61.1."""
    if control.lookahead:
        out = blender.add(move, order, tolerance, line, payload, merge=control.merge)
    else:
        out = blender.add(move, order, tolerance, line, payload)
    if control.stop_each:
        out += blender.flush()
    return out
