"""Core objects <-> protocol messages: interpreter blocks, planned moves (exact floats)."""
from __future__ import annotations

import numpy as np

from motion.arcs import ArcMove, HelixGeometry, arc_move
from motion.fir import FilteredMove, Kernel
from motion.lookahead import Unplanned
from motion.moves import LineMove
from motion.polyblend import PolyMove
from motion.families import from_rows, name_of, point_to_point
from motion.profiles import Limits, Profile
from protocol.messages import Block, PlannedMove
from gcode import blocks


KERNEL_KEYS = ("T1", "T2", "T3")


def move_to_message(move, job: int, line: int, kind: str, end=None) -> PlannedMove:
    """A planned move, a look-ahead part or a move left to the look-ahead, as the
    protocol's ``move``; ``end``: an arc's programmed end (the helix is rebuilt from it)."""
    if isinstance(move, FilteredMove):
        periods = dict(zip(KERNEL_KEYS, move.kernel.boxes))
        periods["deviation"] = move.deviation
        return PlannedMove(job, 0, line, "filtered", move.start.tolist(), move.end.tolist(),
                           move.length, move.duration, move.order, move.durations.tolist(),
                           move.velocities.tolist(), periods, "lookahead",
                           list(move.limits.as_tuple()), lines=move.lines.tolist())
    if isinstance(move, Unplanned):
        arc = {}
        if move.arc is not None:
            g = move.arc
            arc = {"center": g.center.tolist(), "normal": g.normal.tolist(), "sweep": g.sweep}
        return PlannedMove(job, 0, line, kind, move.start.tolist(), move.end.tolist(),
                           move.length, 0.0, move.order, [], [], {}, "lookahead",
                           [move.speed, 0.0, 0.0, 0.0], **arc)
    if isinstance(move, PolyMove):
        return PlannedMove(job, 0, line, "blend", move.start.tolist(), move.end.tolist(),
                           move.length, move.T, move.order, [move.T], move.poly.tolist(),
                           {"degree": float(move.poly.shape[1] - 1),
                            "deviation": move.deviation}, "blend",
                           list(move.limits.as_tuple()), center=move.corner.tolist())
    p = move.profile
    arc = {}
    if isinstance(move, ArcMove):
        arc = {"center": move.center.tolist(), "normal": move.normal.tolist(),
               "sweep": move.sweep, "cruise_cap": move.cruise_cap}
    stop = list(end) if end is not None else move.end.tolist()
    law = "" if isinstance(p, Profile) else name_of(p)
    return PlannedMove(job, 0, line, kind, move.start.tolist(), stop, move.length,
                       p.duration, p.order, p.durations.tolist(), p.coeffs.tolist(),
                       dict(p.periods), p.bound, list(move.limits.as_tuple()), **arc,
                       law=law)


def move_from_message(msg: PlannedMove):
    if msg.kind == "filtered":
        kernel = Kernel(tuple(float(msg.periods[k]) for k in KERNEL_KEYS[:msg.order - 1]))
        lines = msg.lines if msg.lines is not None else [msg.line] * len(msg.durations)
        return FilteredMove(np.asarray(msg.start, float), kernel,
                            np.asarray(msg.durations, float),
                            np.asarray(msg.coeffs, float).reshape(-1, 3),
                            np.asarray(lines, np.int64), Limits(*msg.limits),
                            float(msg.periods.get("deviation", 0.0)))
    if not msg.durations and msg.bound == "lookahead":
        start, end = np.asarray(msg.start, float), np.asarray(msg.end, float)
        geometry = (HelixGeometry.build(start, msg.center, msg.normal, msg.sweep, end)
                    if msg.kind == "arc" else None)
        return Unplanned(msg.kind, start, end, float(msg.limits[0]), msg.order, geometry)
    if msg.kind == "blend":
        return PolyMove(np.asarray(msg.start, float), np.asarray(msg.coeffs, float),
                        msg.durations[0], np.asarray(msg.center, float), msg.order,
                        Limits(*msg.limits), float(msg.periods.get("deviation", 0.0)),
                        msg.length)
    profile = from_rows(msg.law, msg.order, msg.durations, msg.coeffs, msg.periods,
                        msg.bound)
    if msg.kind == "arc":
        geometry = HelixGeometry.build(msg.start, msg.center, msg.normal, msg.sweep, msg.end)
        return arc_move(geometry, profile, Limits(*msg.limits), msg.cruise_cap or 0.0)
    start = np.asarray(msg.start, dtype=float)
    delta = np.asarray(msg.end, dtype=float) - start
    unit = delta / msg.length if msg.length > 0 else np.zeros(3)
    return LineMove(start, unit, msg.length, profile, Limits(*msg.limits))


def block_to_message(block, job: int) -> Block:
    """An interpreter block as the protocol's ``block`` message."""
    src = block.src
    base = {"job": job, "seq": 0, "line": src.line, "file": src.file, "source": src.text}
    if isinstance(block, blocks.Line):
        return Block(kind=block.kind, start=list(block.start), end=list(block.end),
                     feed=block.feed, **base)
    if isinstance(block, blocks.Arc):
        return Block(kind="arc", start=list(block.start), end=list(block.end),
                     center=list(block.center), normal=list(block.normal),
                     sweep=block.sweep, turns=block.turns, feed=block.feed, **base)
    if isinstance(block, blocks.Dwell):
        return Block(kind="dwell", seconds=block.seconds, **base)
    if isinstance(block, blocks.Spindle):
        return Block(kind="spindle", on=block.on, ccw=block.ccw, rpm=block.rpm, **base)
    if isinstance(block, blocks.SpindleOrient):
        return Block(kind="orient", angle=block.angle, mode=block.mode, **base)
    if isinstance(block, blocks.Coolant):
        return Block(kind="coolant", flood=block.flood, mist=block.mist, **base)
    if isinstance(block, blocks.ToolChange):
        return Block(kind="tool_change", tool=block.tool, **base)
    if isinstance(block, blocks.Pause):
        if block.retract is not None:
            r = block.retract
            return Block(kind="pause", optional=False, mode="manual_retract", top=list(r.top),
                         normal=list(r.out), end=list(r.clear), **base)
        return Block(kind="pause", optional=block.optional,
                     mode="single_block" if block.single_block else None, **base)
    if isinstance(block, blocks.Message):
        return Block(kind="message", text=block.text, mode=block.kind, **base)
    if isinstance(block, blocks.PathMode):
        return Block(kind="path_control", mode=block.mode, tolerance=block.tolerance,
                     merge=block.merge, **base)
    if isinstance(block, blocks.Overrides):
        return Block(kind="overrides", enabled=block.enabled, **base)
    if isinstance(block, blocks.ProfileChoice):
        return Block(kind="profile", mode=block.profile, **base)
    return Block(kind="end", **base)


def blendable(msg: PlannedMove) -> bool:
    """May this move be blended with its neighbours?  Point-to-point laws stop at rest."""
    return not (msg.law and point_to_point(msg.law))
