"""A move placed on the clock, as every blend kind hands it on (pure)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

CORNERS_KEPT = 256  # the latest corners a blender keeps for inspection (a long job's
# memory stays bounded; ``snapcnc plan`` takes each as it is placed)


@dataclass
class Placed:
    """A move on the clock: it starts at ``t0``; the motion is final up to ``committed``."""

    t0: float
    committed: float
    move: Any
    order: int
    line: int
    payload: Any = None  # what the caller wants back (the process: the move message)
    corner: Optional[Any] = None  # the blend with the previous move (superposition's BlendResult)


@dataclass(frozen=True)
class Replanned:
    """The payload of a move a blender made anew: a line the polynomial blender re-planned
    between speeds, a move the superposition blend halved (``original``: the payload of
    the move it was given), or a polynomial blend (``original`` None). It goes out as the
    move placed, not as the one given."""
    original: Any
