"""Machine adapter: consumes step frames on the machine clock and publishes encoder counts.

Frames arrive over the link into a FIFO (the stream's receive queue, bounded by the credit
window); the coprocessor moves their entries into free ring slots one by one, so a frame
need not fit the ring.  The clock runs at ``speed`` × wall time (1 = real time) or, with
speed 0, as fast as entries arrive; both take the same path: entries become due by the
clock and run from the ring.  A frame's credit goes back once all its entries have run.
An underrun is counted when entries arrive after the clock found the ring dry while the
program went on (not when the ring empties at the end of a program, where the machine is
at rest); ``late`` is the worst such wait, in seconds of machine time.  When the clock
finds the ring dry while frames wait in this process's own queue, the simulator itself
fell behind wall time (a pause of this process): that is a clock slip, not an underrun.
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
    rx = StreamReceiver(node, "frames", cfg.frame_window(1.0), _decode)
    enc_pub = node.declare_publisher(keys.encoders(node.machine))
    publish_every = max(1, round(0.032 / period))  # encoder batches of 32 ms machine time
    st: dict = {"job": None, "speed": 1.0, "t0": 0.0, "frames": 0, "underruns": 0,
                "dry_since": None, "late": 0.0, "slips": 0,
                "enc_seq": 0, "end": None, "samples": []}
    writing: collections.deque = collections.deque()  # [frame, entries written]
    running: collections.deque = collections.deque()  # [frame, entries not yet run]

    def due() -> int:
        if st["speed"] <= 0:
            return machine.ready
        elapsed = (time.monotonic() - st["t0"]) * st["speed"]
        return max(0, int(elapsed / period) - machine.period)

    def run_clock() -> None:
        n = due()
        if n > machine.ready and st["end"] is None and machine.entries and not writing \
                and st["dry_since"] is None:
            if rx.q.qsize():  # the entries are here: this simulator fell behind its clock
                st["slips"] += 1
            else:
                st["dry_since"] = machine.period + machine.ready  # the first period missing
        n = min(n, machine.ready)
        if n == 0:
            return
        samples = machine.execute(n)
        while running and n > 0:
            take = min(n, running[0][1])
            running[0][1] -= take
            n -= take
            if running[0][1] == 0:
                rx.done(running.popleft()[0])
        if len(samples):
            st["samples"].append(samples)
        flush_encoders(force=False)

    def flush_encoders(force: bool) -> None:
        pending = st["samples"]
        if not pending or (not force and
                           pending[-1]["period"][-1] - pending[0]["period"][0] < publish_every):
            return
        batch = np.concatenate(pending)
        pending.clear()
        enc_pub.put(frames.encode(frames.KIND_ENCODERS, st["job"], st["enc_seq"],
                                  int(batch["period"][0]), batch))
        st["enc_seq"] += 1

    def summary() -> dict:
        counts = machine.encoder_counts()
        names = [AXES[i] for i in enc_axes]
        return {"frames": st["frames"], "entries": machine.entries,
                "steps": machine.steps.tolist(), "underruns": st["underruns"],
                "late": st["late"], "clock_slips": st["slips"],
                "duplicates": rx.duplicates,
                "encoder_counts": {n: int(c) for n, c in zip(names, counts)},
                "encoder_position": {n: float(c) / cfg.counts_per_mm(n)
                                     for n, c in zip(names, counts)}}

    def handle(item) -> None:
        if isinstance(item, JobStart):
            origin = np.rint(np.asarray(item.origin) * machine.steps_per_mm).astype(np.int64)
            machine.reset_job(origin)
            st.update(job=item.job, speed=item.speed, t0=time.monotonic(), frames=0,
                      underruns=0, enc_seq=0, end=None, samples=[], dry_since=None,
                      late=0.0, slips=0)
            rx.window = cfg.frame_window(item.speed)  # credit cadence follows the frame size
            rx.done(item)
        elif isinstance(item, frames.Frame):
            if item.kind != frames.KIND_STEPS:
                raise ProtocolError("malformed", "the frames stream carries step frames only")
            if machine.entries == 0 and machine.ready == 0:
                st["t0"] = time.monotonic()  # the clock starts with the first entry
            st["frames"] += 1
            if st["dry_since"] is not None:  # the program went on: the ring ran dry on it
                st["underruns"] += 1
                late = due() + machine.period - st["dry_since"]
                st["late"] = max(st["late"], late * period)
                st["dry_since"] = None
            writing.append([item, 0])
            running.append([item, len(item.data)])
        elif isinstance(item, StreamEnd):
            st["end"] = item
            st["dry_since"] = None  # at rest after the last entry: not an underrun

    def fill_ring() -> None:
        """Write entries from the link FIFO into free ring slots, in order."""
        while writing and machine.free:
            frame, done = writing[0]
            n = min(machine.free, len(frame.data) - done)
            machine.write(frame.data[done:done + n])
            writing[0][1] += n
            if writing[0][1] == len(frame.data):
                writing.popleft()

    def receive_timeout() -> float:
        if machine.ready:
            return 0.0 if st["speed"] <= 0 else 0.001
        return 0.001 if st["end"] is None and machine.entries else 0.05

    def loop() -> None:
        while not node.stopping.is_set():
            try:
                if not writing and st["end"] is None:
                    item = rx.next(timeout=receive_timeout())
                    while item is not None:
                        handle(item)
                        if isinstance(item, (frames.Frame, StreamEnd)):
                            break
                        item = rx.next(timeout=0.0)
                elif st["speed"] > 0 and not machine.free:
                    time.sleep(0.001)  # ring full: let the clock run
                fill_ring()
                run_clock()
                if st["end"] is not None and not writing and machine.ready == 0:
                    flush_encoders(force=True)
                    rx.ack_end(st["end"], summary())
                    st["end"] = None
                    node.stats["jobs"] = node.stats.get("jobs", 0) + 1
            except (Overrun, ProtocolError, StreamBroken) as exc:
                node.report(f"job {st['job']}: {exc}", job=st["job"])

    return loop
