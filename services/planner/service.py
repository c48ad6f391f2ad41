"""Planner adapter: plans each block as it arrives and streams the moves to the blender
(in look-ahead mode most moves go on unplanned: the blender plans whole stretches)."""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from motion.profiles import InfeasibleProfile
from motion.travel import move_outside
from protocol.bus import (JobFailed, Node, StreamBroken, StreamReceiver, StreamSender,
                          decode_json_stream, run_stage)
from protocol.messages import Block, JobStart, StreamEnd
from planning.blend import PathControl
from services.codec import move_to_message
from planning.planner import plan_move, profile_for

WINDOW = 64
MOTION_KINDS = ("rapid", "feed", "arc")


def start(node: Node) -> Callable[[], None]:
    rx = StreamReceiver(node, "blocks", WINDOW, decode_json_stream(JobStart, Block, StreamEnd))
    tx = StreamSender(node, "moves", WINDOW)
    state: dict = {}

    def plan(item: Block) -> None:
        t0 = time.perf_counter()
        end = np.asarray(item.end, dtype=float)
        arc = ({"center": item.center, "normal": item.normal, "sweep": item.sweep}
               if item.kind == "arc" else None)
        travel = state["travel"]
        problem = move_outside(state["pos"], end, arc, travel) if travel else None
        if problem:
            raise JobFailed(f"{item.file}:{item.line}: the move leaves the travel: {problem}")
        try:
            profile = profile_for(item.kind, state["profile"], state["rapid"])
            move = plan_move(node.cfg, profile, item.kind, state["pos"], end, item.feed,
                             arc, state["path"])
        except InfeasibleProfile as exc:
            raise JobFailed(f"{item.file}:{item.line}: {exc}") from None
        state["busy"] += time.perf_counter() - t0
        state["pos"] = end
        if move.length > 0:
            tx.send_message(move_to_message(move, item.job, item.line, item.kind, item.end))

    def handle(item) -> dict | None:
        if isinstance(item, JobStart):
            state.update(job=item, pos=np.asarray(item.origin, dtype=float), busy=0.0,
                         travel=node.cfg.soft_travel(),
                         profile=item.profile, rapid=item.rapid_profile,
                         path=PathControl(item.tolerance, item.blend))
            tx.begin(item)
        elif isinstance(item, Block):
            if item.kind in MOTION_KINDS:
                plan(item)
            elif item.kind == "profile":
                state["profile"] = item.mode  # the program's choice from here on
            elif item.kind != "end":
                if item.kind == "path_control":
                    state["path"].update(item.mode, item.tolerance, state["job"].tolerance,
                                         item.merge)
                tx.send_message(item)  # non-motion blocks travel on with the moves
        elif isinstance(item, StreamEnd):
            node.emit("job_planned", f"job {item.job}: {item.seq - 1} blocks planned",
                      job=item.job, data={"planning_time": state["busy"]})
            tx.finish(item.error)
            node.stats["jobs"] = node.stats.get("jobs", 0) + 1
            return {"planning_time": state["busy"]}
        return None

    return lambda: run_stage(node, rx, handle, (StreamBroken, JobFailed), downstream=tx)
