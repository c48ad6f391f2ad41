"""Planner adapter: plans each block as it arrives and streams the moves to the blender."""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from motion.profiles import InfeasibleProfile
from protocol.bus import Node, StreamBroken, StreamReceiver, StreamSender, decode_json_stream
from protocol.messages import Block, JobStart, StreamEnd
from services.codec import move_to_message
from services.planner.planning import plan_block

WINDOW = 64


def start(node: Node) -> Callable[[], None]:
    rx = StreamReceiver(node, "blocks", WINDOW, decode_json_stream(JobStart, Block, StreamEnd))
    tx = StreamSender(node, "moves", WINDOW)
    state: dict = {}

    def handle(item) -> None:
        if isinstance(item, JobStart):
            state.update(job=item, pos=np.asarray(item.origin, dtype=float), busy=0.0,
                         failed=False)
            tx.begin(item)
        elif isinstance(item, Block):
            if state["failed"]:
                return
            t0 = time.perf_counter()
            end = np.asarray(item.end, dtype=float)
            try:
                move = plan_block(node.cfg, state["job"].profile, item.kind, state["pos"],
                                  end, item.feed)
            except InfeasibleProfile as exc:
                state["failed"] = True
                node.report(f"job {item.job} line {item.line}: {exc}", job=item.job,
                            line=item.line)
                return
            state["busy"] += time.perf_counter() - t0
            state["pos"] = end
            if move.length > 0:
                tx.send_message(move_to_message(move, item.job, item.line, item.kind))
        elif isinstance(item, StreamEnd):
            node.emit("job_planned", f"job {item.job}: {item.seq - 1} blocks planned",
                      job=item.job, data={"planning_time": state["busy"]})
            tx.finish()
            rx.ack_end(item, {"planning_time": state["busy"]})
            node.stats["jobs"] = node.stats.get("jobs", 0) + 1

    def loop() -> None:
        while not node.stopping.is_set():
            item = rx.next(timeout=0.1)
            if item is None:
                continue
            try:
                handle(item)
            except StreamBroken as exc:
                node.report(str(exc), job=item.job)
            if not isinstance(item, StreamEnd):
                rx.done(item)

    return loop
