"""Interpreter adapter: ``cmd/load`` parses a whole program before anything moves, then
streams its blocks to the planner (a program with an error is refused, nothing is sent)."""
from __future__ import annotations

import threading
from typing import Callable

from protocol import messages
from protocol.bus import Node, StreamBroken, StreamSender
from protocol.errors import ProtocolError
from protocol.messages import Block, JobStart, LoadProgram, Reply
from services.interpreter.gcode import GCodeError, parse

WINDOW = 64


def start(node: Node) -> Callable[[], None]:
    sender = StreamSender(node, "blocks", WINDOW)
    busy = threading.Lock()
    jobs: list[tuple[JobStart, list[Block]]] = []
    wake = threading.Event()

    def load(payload: bytes) -> Reply:
        msg = messages.decode(payload, LoadProgram)
        if not 0 <= msg.job < 2**32:
            raise ProtocolError("invalid_field", "load_program.job must be in [0, 2^32)",
                                field="job")
        if msg.speed < 0:
            raise ProtocolError("invalid_field", "load_program.speed must be >= 0 "
                                "(0 = as fast as possible)", field="speed")
        try:
            program = parse(msg.text, tuple(msg.origin))
        except GCodeError as exc:
            raise ProtocolError("bad_program", f"{msg.name}: {exc}", line=exc.line,
                                column=exc.column) from None
        if not busy.acquire(blocking=False):
            raise ProtocolError("refused", "a program is still streaming")
        profile = msg.profile or node.cfg.section("machine")["profile"]
        first = JobStart(msg.job, 0, msg.name, profile, msg.speed, msg.origin, program.lines)
        blocks = [Block(msg.job, 0, b.kind, b.line, list(b.end), b.feed)
                  for b in program.blocks]
        jobs.append((first, blocks))
        wake.set()
        node.stats["programs"] = node.stats.get("programs", 0) + 1
        return Reply(True, {"job": msg.job, "blocks": len(blocks), "lines": program.lines})

    node.on_command("load", load)

    def loop() -> None:
        while not node.stopping.is_set():
            if not wake.wait(0.1):
                continue
            wake.clear()
            while jobs:
                first, blocks = jobs.pop(0)
                try:
                    sender.begin(first)
                    for block in blocks:
                        sender.send_message(block)
                    sender.finish()
                except StreamBroken as exc:
                    node.report(f"job {first.job}: {exc}", job=first.job)
                finally:
                    busy.release()

    return loop
