"""Block -> planned move (pure): the machine's limits and the job's profile order."""
from __future__ import annotations

import numpy as np

import math

from motion.arcs import CAP_FRACTION, ArcMove, plan_arc
from motion.moves import LineMove, plan_line
from motion.families import point_to_point
from motion.profiles import ORDERS, Limits
from protocol.config import MachineConfig
from services.blender.core import top_share


def machine_limits(cfg: MachineConfig) -> tuple[Limits, list[Limits]]:
    return Limits(*cfg.path_limits), [Limits(*ax.limits) for ax in cfg.axes]


def plan_block(cfg: MachineConfig, profile: str, kind: str, start: np.ndarray,
               end: np.ndarray, feed: float | None, arc: dict | None = None,
               blending: bool = False) -> LineMove | ArcMove:
    """A rest-to-rest line or arc; rapids run at the machine's rapid velocity.

    ``profile``: any profile name (motion.families).  ``arc``: center, normal, sweep of an
    arc block.  ``blending``: the move may overlap its neighbours, so its top derivative
    gets half the limit (see services.blender.core) — never for a point-to-point law,
    which is not blended."""
    path, axes = machine_limits(cfg)
    law: int | str = ORDERS[profile] if profile in ORDERS else profile
    if blending and not point_to_point(profile):
        path = top_share(path, law, 0.5)
        axes = [top_share(ax, law, 0.5) for ax in axes]
    if kind == "arc":
        return plan_arc(start, arc["center"], arc["normal"], arc["sweep"], end, law, path,
                        axes, feed)
    speed = cfg.section("machine")["rapid_velocity"] if kind == "rapid" else feed
    return plan_line(start, end, law, path, axes, speed)


def profile_for(kind: str, profile: str, rapid_profile: str) -> str:
    """The profile a block's move follows: rapids may have their own."""
    return rapid_profile if kind == "rapid" and rapid_profile else profile


def bound_of(move: LineMove | ArcMove, feed: float | None) -> str:
    """Which limit set the move's speed: feed, centripetal (arcs), or the profile's own
    (v, a, j, d: the 1-D limit reached; distance: too short to reach any)."""
    p = move.profile
    if p.bound != "v":
        return p.bound
    cruise = move.limits.v
    if feed is not None and cruise == feed:
        return "feed"
    if isinstance(move, ArcMove) and math.isclose(cruise, CAP_FRACTION * move.cruise_cap,
                                                  rel_tol=1e-12):
        return "centripetal"
    return "v"
