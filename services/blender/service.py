"""Blender adapter: a separate process in the chain so that blending slots in later."""
from __future__ import annotations

from typing import Callable

from protocol.bus import Node, StreamReceiver, StreamSender, decode_json_stream, run_stage
from protocol.messages import Action, Block, JobStart, PlannedMove, StreamEnd, TrajectoryPiece
from services.blender.schedule import exact_stop

WINDOW = 64


def start(node: Node) -> Callable[[], None]:
    rx = StreamReceiver(node, "moves", WINDOW,
                        decode_json_stream(JobStart, PlannedMove, Block, StreamEnd))
    tx = StreamSender(node, "trajectory", WINDOW)
    state = {"clock": 0.0}

    def handle(item) -> dict | None:
        if isinstance(item, JobStart):
            state["clock"] = 0.0
            tx.begin(item)
        elif isinstance(item, PlannedMove):
            t0, committed, state["clock"] = exact_stop(state["clock"], item.duration)
            tx.send_message(TrajectoryPiece(item.job, 0, t0, committed, item))
        elif isinstance(item, Block):  # not a motion: it happens at the current time
            tx.send_message(Action(item.job, 0, state["clock"], item))
            if item.kind == "dwell":
                state["clock"] += item.seconds
        elif isinstance(item, StreamEnd):
            return {"cycle_time": state["clock"], **tx.finish(item.error)}
        return None

    return lambda: run_stage(node, rx, handle)
