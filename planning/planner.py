"""Block -> planned move (pure): the machine's limits and the job's profile order."""
from __future__ import annotations

import functools
import math

import numpy as np

from motion.arcs import CAP_FRACTION, ArcMove, HelixGeometry, plan_arc
from motion.moves import LineMove, plan_line
from motion.families import point_to_point
from motion.profiles import DERIVATIVES, ORDERS, InfeasibleProfile, Limits
from protocol.config import MachineConfig
from motion.lookahead import Unplanned


_last: tuple = (None, None)  # the last machine asked about and its limits (one reference)


def machine_limits(cfg: MachineConfig) -> tuple[Limits, list[Limits]]:
    """The path's and the axes' limits (kept for the last machine: asked per block)."""
    global _last
    last = _last
    if last[0] is not cfg:
        last = (cfg, (Limits(*cfg.path_limits), tuple(Limits(*ax.limits) for ax in cfg.axes)))
        _last = last
    path, axes = last[1]
    return path, list(axes)


def plan_block(cfg: MachineConfig, profile: str, kind: str, start: np.ndarray,
               end: np.ndarray, feed: float | None, arc: dict | None = None
               ) -> LineMove | ArcMove:
    """A rest-to-rest line or arc at full limits; rapids run at the machine's rapid
    velocity. (The superposition blend plans the half version of a move it overlaps
    itself: planning.blend_floor.)

    ``profile``: any profile name (motion.families).  ``arc``: center, normal, sweep of an
    arc block."""
    path, axes = machine_limits(cfg)
    law: int | str = ORDERS[profile] if profile in ORDERS else profile
    if kind == "arc":
        return plan_arc(start, arc["center"], arc["normal"], arc["sweep"], end, law, path,
                        axes, feed)
    speed = cfg.section("machine")["rapid_velocity"] if kind == "rapid" else feed
    return plan_line(start, end, law, path, axes, speed)


def plan_move(cfg: MachineConfig, profile: str, kind: str, start: np.ndarray,
              end: np.ndarray, feed: float | None, arc: dict | None, control
              ) -> LineMove | ArcMove | Unplanned:
    """What the planner hands the blender for a motion block: in look-ahead mode the
    geometry and speed cap (:class:`Unplanned`: the look-ahead plans stretches, not
    moves) — except an arc without tolerance, which must follow its exact helix, and a
    point-to-point law — otherwise the rest-to-rest move (:func:`plan_block`).
    ``control``: the job's :class:`planning.blend.PathControl`."""
    if control.lookahead and not point_to_point(profile) and \
            (kind != "arc" or control.blending):
        path, _ = machine_limits(cfg)
        speed = cfg.section("machine")["rapid_velocity"] if kind == "rapid" else feed
        if not (speed is not None and speed > 0 and math.isfinite(speed)):
            raise InfeasibleProfile(f"feed must be positive and finite, got {speed!r}")
        geometry = (HelixGeometry.build(start, arc["center"], arc["normal"], arc["sweep"], end)
                    if kind == "arc" else None)
        _check_axes(np.asarray(end, float) - np.asarray(start, float), geometry,
                    ORDERS[profile], cfg)
        return Unplanned(kind, np.asarray(start, float), np.asarray(end, float),
                         min(float(speed), path.v), ORDERS[profile], geometry)
    return plan_block(cfg, profile, kind, start, end, feed, arc)


def _check_axes(delta: np.ndarray, geometry, order: int, cfg: MachineConfig) -> None:
    """Every moving axis has positive limits up to the profile's order (the look-ahead
    plans later, for many moves at once: the block is refused here, by its line)."""
    path, axes = machine_limits(cfg)
    moving = [abs(float(x)) > 0 for x in delta]
    if geometry is not None:  # an arc moves the axes of its plane too
        plane = np.abs(geometry.u) + np.abs(geometry.w)
        moving = [m or p > 1e-12 for m, p in zip(moving, plane)]
    why = _limits_problem(path, tuple(axes), tuple(moving), order)
    if why:
        raise InfeasibleProfile(why)


@functools.lru_cache(maxsize=256)
def _limits_problem(path: Limits, axes: tuple, moving: tuple, order: int) -> str | None:
    """Why the path's and the moving axes' limits up to ``order`` cannot plan (None: they
    can); kept per limits, as asked once a block."""
    names = DERIVATIVES[:order]
    for lim, on in [(path, True)] + list(zip(axes, moving)):
        if not on:
            continue
        for name in names:
            q = getattr(lim, name)
            if not (q > 0 and math.isfinite(q)):
                return f"limit {name} must be positive and finite, got {q!r}"
    return None


def profile_for(kind: str, profile: str, rapid_profile: str) -> str:
    """The profile a block's move follows: rapids may have their own."""
    return rapid_profile if kind == "rapid" and rapid_profile else profile


def bound_of(move, feed: float | None) -> str:
    """Which limit set the move's speed: feed, centripetal (arcs), or the profile's own
    (v, a, j, d: the 1-D limit reached; distance: too short to reach any)."""
    if isinstance(move, Unplanned):
        return "lookahead"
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
