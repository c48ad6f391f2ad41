"""Replay: a recording republished on the bus, so that scripts (and the UI) see it as a
live machine.

Every recorded message goes out on its own key (its machine chunk renamed with
``machine``), reliably and in the recorded order, at ``speed`` × the recorded pace — the
wall time the recorder received each at, so a ``--speed max`` run replays as fast as it
ran (0: as fast as possible).  The replay listens on its endpoint as ``snapcnc up`` does, waits up
to ``wait`` seconds for a subscriber to the machine's keys, and ends with an event of kind
``replay_end`` on ``replay/events``; having no acknowledgement to wait for, it lingers
``linger`` seconds before closing so the last messages are out of its queues.
"""
from __future__ import annotations

import time
from pathlib import Path

from protocol import keys, messages
from protocol.bus import Node
from protocol.config import MachineConfig, parse_machine
from protocol.messages import Event
from protocol.recording import read


def replay(path: str | Path, endpoint: str, speed: float = 1.0, machine: str | None = None,
           wait: float = 10.0, linger: float = 1.0, cfg: MachineConfig | None = None) -> dict:
    meta, records = read(path)
    name = machine or meta.get("snapcnc", {}).get("machine", "sim")
    cfg = cfg or parse_machine(f'[machine]\nname = "{name}"\n', "<replay>")
    with Node(keys.REPLAY, cfg, endpoint, listen=True) as node:
        probe = node.declare_publisher(keys.replay_probe(name))
        deadline = time.monotonic() + wait
        while not probe.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)
        pubs: dict[str, object] = {}
        t0_rec = _received(records[0]) if records else 0
        t0 = time.monotonic()
        for r in records:
            if speed > 0:
                delay = t0 + (_received(r) - t0_rec) / 1e9 / speed - time.monotonic()
                if delay > 0:  # (one clock reading: two could make it negative)
                    time.sleep(delay)
            key = keys.with_machine(r.key, name)
            pub = pubs.get(key) or pubs.setdefault(key, node.declare_publisher(key))
            pub.put(r.payload)
        end = node.declare_publisher(keys.events(name, keys.REPLAY))
        end.put(messages.encode(Event(keys.REPLAY, "replay_end",
                                      f"replayed {len(records)} messages",
                                      data={"messages": len(records), "file": str(path)})))
        time.sleep(linger)
    return {"messages": len(records), "machine": name,
            "seconds": (_received(records[-1]) - t0_rec) / 1e9 if records else 0.0}


def _received(r) -> int:
    """When the recorder received it (ns): the pace the bus had (the log time is machine
    time; a recording of the earlier layout has only its log time, the wall time)."""
    return r.wall_time or r.log_time
