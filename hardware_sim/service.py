"""Machine adapter: consumes step frames on the machine clock and publishes encoder counts.

The clock runs at ``speed`` × wall time (1 = real time) or, with speed 0, as fast as the
frames arrive; both use the same path: entries become due by the clock and are executed
from the ring.  A frame's credit goes back once all of its entries have been executed.
"""
from __future__ import annotations

import collections
import time
from typing import Callable

import numpy as np

from hardware_sim.machine import Machine, Overrun
from protocol import frames, keys, messages
from protocol.bus import Node, StreamBroken, StreamReceiver
from protocol.errors import ProtocolError
from protocol.messages import JobStart, StreamEnd

AXES = ("x", "y", "z")


def _decode(payload: bytes):
    if frames.is_frame(payload):
        return frames.decode(payload)
    return messages.decode(payload, (JobStart, StreamEnd))


def start(node: Node) -> Callable[[], None]:
    cfg = node.cfg
    m = cfg.section("machine")
    period = cfg.control_period
    enc_axes = [AXES.index(a) for a in cfg.encoder_axes]
    machine = Machine(m["buffer_entries"], np.array([a.steps_per_mm for a in cfg.axes]),
                      enc_axes, np.array([cfg.counts_per_mm(a) for a in AXES]),
                      max(1, round(1.0 / (cfg.section("encoders")["rate"] * period))))
    rx = StreamReceiver(node, "frames", m["buffer_entries"] // m["frame_entries"], _decode)
    enc_pub = node.declare_publisher(keys.encoders(node.machine))
    st: dict = {"job": None, "speed": 1.0, "t0": 0.0, "frames": 0, "underruns": 0,
                "enc_seq": 0, "end": None}
    inflight: collections.deque = collections.deque()  # [item, entries not yet executed]

    def due() -> int:
        if st["speed"] <= 0:
            return machine.ready
        elapsed = (time.monotonic() - st["t0"]) * st["speed"]
        return max(0, int(elapsed / period) - machine.period)

    def run_clock() -> None:
        n = due()
        if n > machine.ready and st["end"] is None and st["job"] is not None \
                and machine.entries > 0:
            st["underruns"] += 1
        done = min(n, machine.ready)
        if done == 0:
            return
        samples = machine.execute(done)
        while inflight and done > 0:
            take = min(done, inflight[0][1])
            inflight[0][1] -= take
            done -= take
            if inflight[0][1] == 0:
                rx.done(inflight.popleft()[0])
        if len(samples):
            enc_pub.put(frames.encode(frames.KIND_ENCODERS, st["job"], st["enc_seq"],
                                      int(samples["period"][0]), samples))
            st["enc_seq"] += 1

    def summary() -> dict:
        counts = machine.encoder_counts()
        names = [AXES[i] for i in enc_axes]
        return {"frames": st["frames"], "entries": machine.entries,
                "steps": machine.steps.tolist(), "underruns": st["underruns"],
                "encoder_counts": {n: int(c) for n, c in zip(names, counts)},
                "encoder_position": {n: float(c) / cfg.counts_per_mm(n)
                                     for n, c in zip(names, counts)}}

    def handle(item) -> None:
        if isinstance(item, JobStart):
            origin = np.rint(np.asarray(item.origin) * machine.steps_per_mm).astype(np.int64)
            machine.reset_job(origin)
            st.update(job=item.job, speed=item.speed, t0=time.monotonic(), frames=0,
                      underruns=0, enc_seq=0, end=None)
            rx.done(item)
        elif isinstance(item, frames.Frame):
            if item.kind != frames.KIND_STEPS:
                raise ProtocolError("malformed", "the frames stream carries step frames only")
            if machine.entries == 0 and machine.ready == 0:
                st["t0"] = time.monotonic()  # the clock starts with the first entry
            machine.write(item.data)
            st["frames"] += 1
            inflight.append([item, len(item.data)])
        elif isinstance(item, StreamEnd):
            st["end"] = item

    def loop() -> None:
        while not node.stopping.is_set():
            if not machine.ready:
                wait = 0.001 if st["end"] is None and machine.entries else 0.05
            else:
                wait = 0.0 if st["speed"] <= 0 else 0.001
            item = rx.next(timeout=wait) if machine.free else None
            if item is None and machine.ready and st["speed"] > 0 and not machine.free:
                time.sleep(0.001)  # ring full: let the clock run
            try:
                if item is not None:
                    handle(item)
                run_clock()
                if st["end"] is not None and machine.ready == 0 and not inflight:
                    rx.ack_end(st["end"], summary())
                    st["end"] = None
                    node.stats["jobs"] = node.stats.get("jobs", 0) + 1
            except (Overrun, ProtocolError, StreamBroken) as exc:
                node.report(f"job {st['job']}: {exc}", job=st["job"])

    return loop
