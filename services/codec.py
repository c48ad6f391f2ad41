"""Core objects <-> protocol messages: interpreter blocks, planned moves (exact floats)."""
from __future__ import annotations

import numpy as np

from motion.moves import LineMove
from motion.profiles import Limits, profile_from_pieces
from protocol.messages import Block, PlannedMove
from services.interpreter import blocks


def move_to_message(move: LineMove, job: int, line: int, kind: str) -> PlannedMove:
    p = move.profile
    return PlannedMove(job, 0, line, kind, move.start.tolist(), move.end.tolist(),
                       move.length, p.duration, p.order, p.durations.tolist(), p.coeffs.tolist(),
                       dict(p.periods), p.bound, list(move.limits.as_tuple()))


def move_from_message(msg: PlannedMove) -> LineMove:
    start = np.asarray(msg.start, dtype=float)
    delta = np.asarray(msg.end, dtype=float) - start
    unit = delta / msg.length if msg.length > 0 else np.zeros(3)
    profile = profile_from_pieces(msg.order, msg.durations, msg.coeffs, msg.periods,
                                  msg.bound)
    return LineMove(start, unit, msg.length, profile, Limits(*msg.limits))


def block_to_message(block, job: int) -> Block:
    """An interpreter block as the protocol's ``block`` message."""
    src = block.src
    base = {"job": job, "seq": 0, "line": src.line, "file": src.file, "source": src.text}
    if isinstance(block, blocks.LineMove):
        return Block(kind=block.kind, start=list(block.start), end=list(block.end),
                     feed=block.feed, **base)
    if isinstance(block, blocks.ArcMove):
        return Block(kind="arc", start=list(block.start), end=list(block.end),
                     center=list(block.center), normal=list(block.normal),
                     sweep=block.sweep, turns=block.turns, feed=block.feed, **base)
    if isinstance(block, blocks.Dwell):
        return Block(kind="dwell", seconds=block.seconds, **base)
    if isinstance(block, blocks.Spindle):
        return Block(kind="spindle", on=block.on, ccw=block.ccw, rpm=block.rpm, **base)
    if isinstance(block, blocks.Coolant):
        return Block(kind="coolant", flood=block.flood, mist=block.mist, **base)
    if isinstance(block, blocks.ToolChange):
        return Block(kind="tool_change", tool=block.tool, **base)
    if isinstance(block, blocks.Pause):
        return Block(kind="pause", optional=block.optional, **base)
    if isinstance(block, blocks.Message):
        return Block(kind="message", text=block.text, mode=block.kind, **base)
    if isinstance(block, blocks.PathControl):
        return Block(kind="path_control", mode=block.mode, tolerance=block.tolerance, **base)
    if isinstance(block, blocks.Overrides):
        return Block(kind="overrides", enabled=block.enabled, **base)
    return Block(kind="end", **base)
