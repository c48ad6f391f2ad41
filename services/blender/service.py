"""Blender adapter: places each planned move on the clock with look-ahead of one move,
overlapping corners within the path tolerance (core: ``services.blender.core``)."""
from __future__ import annotations

from typing import Callable

from protocol.bus import Node, StreamReceiver, StreamSender, decode_json_stream, run_stage
from protocol.messages import Action, Block, JobStart, PlannedMove, StreamEnd, TrajectoryPiece
from services.blender.core import Blender, PathControl
from services.codec import move_from_message
from services.planner.planning import machine_limits

WINDOW = 64
DIRECTIVES = ("path_control", "profile")  # planning directives: no stop, no action


def start(node: Node) -> Callable[[], None]:
    rx = StreamReceiver(node, "moves", WINDOW,
                        decode_json_stream(JobStart, PlannedMove, Block, StreamEnd))
    tx = StreamSender(node, "trajectory", WINDOW)
    path, axes = machine_limits(node.cfg)
    state: dict = {}

    def emit(placed) -> None:
        for p in placed:
            tx.send_message(TrajectoryPiece(p.payload.job, 0, p.t0, p.committed, p.payload))

    def handle(item) -> dict | None:
        if isinstance(item, JobStart):
            state.update(job=item, blender=Blender(path, axes),
                         path=PathControl(item.tolerance, item.blend))
            tx.begin(item)
        elif isinstance(item, PlannedMove):
            tol = state["path"].tolerance if state["path"].blending else 0.0
            emit(state["blender"].add(move_from_message(item), item.order, tol, item.line,
                                      item))
        elif isinstance(item, Block):
            if item.kind == "path_control":
                state["path"].update(item.mode, item.tolerance, state["job"].tolerance)
            if item.kind in DIRECTIVES:
                return None
            emit(state["blender"].flush())  # anything else happens at rest
            tx.send_message(Action(item.job, 0, state["blender"].clock, item))
            if item.kind == "dwell":
                state["blender"].wait(item.seconds)
        elif isinstance(item, StreamEnd):
            emit(state["blender"].flush())
            return {"cycle_time": state["blender"].clock, **tx.finish(item.error)}
        return None

    return lambda: run_stage(node, rx, handle)
