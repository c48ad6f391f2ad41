"""Recorder adapter: subscribes to everything of its machine (keys.everything) and
writes MCAP (``protocol.recording``: the bus on its own topics and the Foxglove view,
in machine time).

The zenoh callback only queues (key, payload, receive time); a writer thread writes and
flushes the chunk in progress every ``FLUSH_S``, so a recorder killed without warning
loses at most that much.  On SIGTERM/SIGINT the queue is drained and the file finished.
Programs the interpreter accepts (its ``program`` events) become metadata records.
"""
from __future__ import annotations

import argparse
import json
import queue
import time
from typing import Callable

import mcap

from protocol import VERSION, keys, messages
from protocol.bus import Node, software_version
from protocol.errors import ProtocolError
from protocol.recording import RecordingWriter

FLUSH_S = 0.25


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="the MCAP file to write")
    parser.add_argument("--exclude", action="append", default=[], metavar="TOPIC",
                        help="leave out keys ending in /TOPIC (e.g. trace, which the "
                        "report recomputes); repeatable")


def metadata(node: Node) -> dict[str, dict[str, str]]:
    cfg = node.cfg
    return {"snapcnc": {"version": software_version(), "protocol": f"v{VERSION}",
                        "machine": node.machine, "mcap": mcap.__version__},
            "machine_config": {"source": cfg.source, "data": json.dumps(cfg.public())}}


def start(node: Node) -> Callable[[], None]:
    writer = RecordingWriter(node.options.out, metadata(node), node.cfg)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    skip = tuple("/" + t.strip("/") for t in node.options.exclude)

    def on_sample(sample) -> None:
        key = str(sample.key_expr)
        if not (skip and key.endswith(skip)):
            inbox.put((key, sample.payload.to_bytes(), time.time_ns()))
    node.subscribe(keys.everything(node.machine), on_sample)

    def note_program(key: str, payload: bytes) -> None:
        if not key.endswith("/" + keys.EVENTS) or b'"kind":"program"' not in payload:
            return
        try:
            ev = messages.decode(payload, messages.Event)
        except ProtocolError:
            return
        if ev.kind == "program" and ev.job is not None:
            writer.metadata(f"program/{ev.job}", {k: str(v) for k, v in ev.data.items()})

    def loop() -> None:
        last = time.monotonic()
        while not (node.stopping.is_set() and inbox.empty()):
            try:
                key, payload, t = inbox.get(timeout=0.05)
                writer.add(key, payload, t)
                note_program(key, payload)
            except queue.Empty:
                pass
            if time.monotonic() - last > FLUSH_S:
                writer.flush()
                last = time.monotonic()
            node.stats.update(messages=writer.messages, bytes=writer.bytes)
        writer.finish()

    return loop
