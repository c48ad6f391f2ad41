"""Machine adapter: the coprocessor's loop around ``hardware_sim.machine`` on the bus.

Frames arrive over the link into a FIFO (the stream's receive queue, bounded by the credit
window); the coprocessor moves their entries into free ring slots in order, so a frame
need not fit the ring, and a frame's credit goes back once all its entries have run.  The
clock runs at ``speed`` × wall time (1 = real time) or, with speed 0, as fast as entries
arrive; both take the same path: periods become due by the clock and run from the ring.

- **Underrun**: the clock needs a period and no entry is ready while the program runs
  (no end received): step output stops where it is (no jump later), the machine latches
  FAULT and the rest of the job's frames are dropped, their credits returned.  If frames
  are waiting in this process's own FIFO, the simulator itself fell behind wall time (a
  pause of this process, which a real coprocessor cannot have): a clock slip, counted and
  caught up, not a fault.
- **E-stop** (``cmd/estop``) and **hard limits**: step output stops within the period,
  the machine latches ESTOP; ``cmd/reset`` clears ESTOP or FAULT.  A job started while
  latched is refused (its frames dropped, its end acknowledged with the reason).
- **Its executor lost** (its liveliness token gone, or no frame for ``LINK_QUIET_S`` though
  the credits allow more, with less than ``LOW_HELD_S`` of motion held) while a job runs: the machine stops by
  itself, slowing what it holds to rest along the same path (``hardware_sim.selfstop``),
  then latches FAULT; the job's later frames are dropped.
- After the last entry (or a stop) the plant runs on for ``plant.settle_time`` so the
  final encoder counts show where the carriage came to rest.

Encoder counts go out in batches of 32 ms of machine time, reliably (the executor
measures contour error from them); the end of each job is acknowledged with a summary.
"""
from __future__ import annotations

import collections
import dataclasses
import threading
import time
from typing import Callable

import numpy as np

from hardware_sim.guard import frame_violation
from hardware_sim.selfstop import motion_held, ramp_to_rest
from hardware_sim.machine import AXES, ESTOP, FAULT, OK, HomeSwitch, Machine, MachineSpec, \
    Ran
from hardware_sim.ring import Overrun
from protocol import frames, keys, messages
from protocol.bus import Node, StreamBroken, StreamReceiver, no_payload
from protocol.config import MachineConfig, home_switch_position
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import JobStart, Reply, StreamEnd

TICK_S = 0.008  # the loop's pace in real time: the ring is topped up and the clock run
# every tick (64 periods), well inside the ring's 64 ms (at 1 and 4 ms the loop cost 1.06
# and 0.29 CPU seconds per second of motion; the work per call is mostly fixed)
PRIME_WAIT_S = 0.25  # ... or no frame came for this long: the job sent what it has for
# now (longer than the longest stall of a process on a busy computer, 80 ms: a CI run beside
# a second test suite started a 2x job after a 50 ms gap with a ring and 3 frames, and ran
# dry 80 ms later; a short job does not wait for it: its end in the link starts it)
PRIME_LINK_FRAMES = 8  # frames waiting beyond a full ring before the clock starts (192 ms
# primed with the ring; a jog, with fewer frames in flight, primes what it can send)
LINK_QUIET_S = 0.4  # no frame for this long though the link has room, and less than
LOW_HELD_S = 0.25  # LOW_HELD_S of motion held: the executor is lost (hung), whatever its
# token says (its longest stall on a busy computer was 80 ms; the link holds 576 ms; a
# long dwell fills the window, so its quiet is not counted): the machine stops by itself


def machine_spec(cfg: MachineConfig) -> MachineSpec:
    """The simulated machine the TOML describes."""
    period = cfg.control_period
    enc = cfg.section("encoders")
    enc_axes = tuple(AXES.index(a) for a in cfg.encoder_axes)
    return MachineSpec(
        buffer_entries=cfg.section("machine")["buffer_entries"], period_s=period,
        steps_per_mm=tuple(a.steps_per_mm for a in cfg.axes),
        travel=tuple((a.travel_min, a.travel_max) for a in cfg.axes),
        switch_overtravel=cfg.section("plant")["switch_overtravel"],
        modes=tuple(cfg.plant_modes(a) for a in AXES), encoder_axes=enc_axes,
        counts_per_mm=tuple(cfg.counts_per_mm(AXES[i]) for i in enc_axes),
        sample_every=max(1, round(1.0 / (enc["rate"] * period))),
        decoder_oversample=max(1, round(enc["decoder_rate"] * period)),
        home_switches=tuple(HomeSwitch(home_switch_position(cfg.data, a),
                                       1 if cfg.section("plant")[a]["home_switch_side"] == "max"
                                       else -1, cfg.section("plant")[a]["home_hysteresis"])
                            for a in AXES),
        power_on=tuple(cfg.section("plant")[a]["power_on"] for a in AXES),
        places=not cfg.homing_required)


def _decode(payload: bytes):
    if frames.is_frame(payload):
        return frames.decode(payload)
    return messages.decode(payload, (JobStart, StreamEnd))


class Coprocessor:
    """The loop's state for the job it runs; methods are called with ``lock`` held."""

    def __init__(self, node: Node) -> None:
        self.node = node
        cfg = node.cfg
        self.period_s = cfg.control_period
        self.machine = Machine(machine_spec(cfg))
        self.velocity = np.array([a.velocity for a in cfg.axes])
        self.acceleration = np.array([a.acceleration for a in cfg.axes])
        self.settle = int(round(cfg.section("plant")["settle_time"] / self.period_s))
        self.rx = StreamReceiver(node, "frames", cfg.frame_window(1.0), _decode)
        self.rx.credit_every = 1  # each frame once run: a jog keeps only a few in flight
        self.enc_pub = node.declare_publisher(keys.encoders(node.machine))
        self.publish_every = max(1, round(0.032 / self.period_s))
        self.lock = threading.RLock()
        self.writing: collections.deque = collections.deque()  # [frame, entries written]
        self.running: collections.deque = collections.deque()  # [frame, entries not yet run]
        self.new_job(None, 1.0)

    # ---- job bookkeeping ------------------------------------------------------------
    def new_job(self, job: int | None, speed: float) -> None:
        self.job, self.speed, self.t0 = job, speed, time.monotonic()
        self.frame_entries = self.node.cfg.frame_entries(speed)
        self.frames = self.enc_seq = self.slips = self.dropped = 0
        self.end: StreamEnd | None = None
        self.samples: list[np.ndarray] = []
        self.io: list[dict] = []
        self.min_fill: int | None = None
        self.margins: dict[int, int] = {}  # fewest entries in the ring and link FIFO, per
        # ring's worth of periods (min_margin: up to the last frames, which drain it)
        self.program_periods = 0  # periods up to the last entry (before settling)
        self.refused: str | None = None
        self.started = False  # the clock starts once the ring is primed
        self.last_run = 0.0  # wall time the last period ran
        self.last_frame = time.monotonic()  # wall time the last frame arrived
        self.freed_seen = self.machine.ring.freed  # ring entries freed and credited
        self.cut_through = -1  # frames up to this seq were cut: dropped when they arrive
        self.alone: np.ndarray | None = None  # stopping by itself: the entries still to
        # write (selfstop); the reason it stops
        self.alone_reason = ""

    def start(self, item: JobStart) -> None:
        m = self.machine
        self.new_job(item.job, item.speed)
        if m.state != OK:
            self.refused = f"machine in {m.state.upper()} ({m.reason}): reset it first"
        else:
            m.reset_job(np.rint(np.asarray(item.origin) * m.spm).astype(np.int64))
        self.rx.window = self.node.cfg.frame_window(item.speed)
        self.rx.done(item)

    def handle(self, item: JobStart | frames.Frame | StreamEnd) -> None:
        if isinstance(item, JobStart):
            self.start(item)
        elif isinstance(item, frames.Frame):
            self.receive(item)
        else:
            self.end = item

    def receive(self, frame: frames.Frame) -> None:
        if frame.kind != frames.KIND_STEPS:
            raise ProtocolError(ErrorCode.MALFORMED, "the frames stream carries step frames only")
        self.frames += 1
        if (self.machine.state != OK or self.refused or frame.seq <= self.cut_through
                or frame.job != self.job):
            self.dropped += len(frame.data)
            self.rx.done(frame)  # nothing runs after a stop: the credit goes straight back
            return
        self.last_frame = time.monotonic()
        bad = frame_violation(frame.data, self.machine.spm, self.velocity, self.acceleration,
                              self.period_s)
        if bad is not None:  # refused before any of it runs
            self.dropped += len(frame.data)
            self.rx.done(frame)
            self.stop(FAULT, f"frame {frame.seq} of job {frame.job} refused: {bad}",
                      "fault")
            return
        self.writing.append([frame, 0])
        self.running.append([frame, len(frame.data)])

    # ---- the clock --------------------------------------------------------------------
    def due(self) -> int:
        """Periods the clock has reached and the machine has not run (fast mode: every
        period the ring holds)."""
        if self.speed <= 0:
            return 2**62 if self.machine.ring.ready else 0
        elapsed = (time.monotonic() - self.t0) * self.speed
        return max(0, int(elapsed / self.period_s) - self.machine.period)

    def min_margin(self) -> int | None:
        """The fewest entries held ahead of the clock while the executor could still send
        more: the last in-flight window's worth of periods, where the final frames drain
        the link, left out."""
        last = (self.program_periods - self.rx.window * self.frame_entries) \
            // len(self.machine.ring.slots)
        kept = [v for b, v in self.margins.items() if b < last]
        return min(kept) if kept else None

    def unwritten(self) -> int:
        """Entries in the link FIFO (or of the machine's own stop) not yet written into
        the ring."""
        return sum(len(f.data) - done for f, done in self.writing) + \
            (len(self.alone) if self.alone is not None else 0)

    def queued(self) -> int:
        """Entries the machine holds ahead of its clock: the ring's and the link FIFO's
        (frames not yet taken off the stream counted at the job's frame size)."""
        return (self.machine.ring.ready + self.unwritten()
                + self.rx.waiting() * self.frame_entries)

    def fill_ring(self) -> None:
        """Write entries from the link FIFO into free ring slots, in order."""
        m = self.machine
        if self.alone is not None:
            n = min(m.ring.free, len(self.alone))
            if n and m.state == OK:
                m.write(self.alone[:n])
                self.alone = self.alone[n:]
            return
        while self.writing and m.ring.free and m.state == OK:
            frame, done = self.writing[0]
            n = min(m.ring.free, len(frame.data) - done)
            m.write(frame.data[done:done + n])
            self.writing[0][1] += n
            if self.writing[0][1] == len(frame.data):
                self.writing.popleft()

    def run_clock(self) -> None:
        m = self.machine
        if m.state != OK:
            return
        if not self.started:  # primed: the ring full and frames behind it, or
            # the whole program in (a cushion for the first frames, which the chain
            # produces while it starts up: a ring alone ran dry at 2x on a busy machine)
            ring_frames = -(-len(m.ring.slots) // self.frame_entries)
            prime = min(PRIME_LINK_FRAMES, self.rx.window - ring_frames)
            link = (len(self.writing) + self.rx.waiting() >= prime or self.speed <= 0
                    or self.rx.ended == self.job  # (a short job: all of it in the link)
                    or time.monotonic() - self.last_frame > PRIME_WAIT_S)
            if not (m.ring.ready and ((m.ring.free == 0 and link) or self.end is not None)):
                return
            self.started, self.t0 = True, time.monotonic()
        n = self.due()
        if n == 0:
            return
        if self.end is None and self.speed > 0:
            self.min_fill = m.ring.ready if self.min_fill is None else min(self.min_fill,
                                                                           m.ring.ready)
            margin, bucket = self.queued(), m.period // len(m.ring.slots)
            self.margins[bucket] = min(self.margins.get(bucket, margin), margin)
        ran = m.run(n)
        if ran.ticks:
            self.last_run = time.monotonic()
        self.account(ran)
        if self.alone is not None:
            if not len(self.alone) and m.ring.ready == 0 and m.state == OK:
                self.stop(FAULT, f"{self.alone_reason}: stopped on the path by the "
                          f"machine at period {m.period}", "link_lost")
            return
        if (ran.ticks < n and m.state == OK and self.end is None and not self.writing
                and self.speed > 0):
            if self.rx.q.qsize():  # the entries are here: this simulator fell behind
                self.slips += 1
                self.t0 += (n - ran.ticks) * self.period_s / self.speed
            else:
                since = (time.monotonic() - self.last_frame) * 1e3
                self.stop(FAULT, f"underrun: no entry ready at period {m.period + 1} (ring "
                          f"empty of {len(m.ring.slots)}, link FIFO empty; the last frame "
                          f"arrived {since:.0f} ms before)", "underrun")

    def executor_lost(self) -> str | None:
        """Why the running job's executor is taken for lost (None: it is not)."""
        m = self.machine
        if (self.alone is not None or not self.started or self.end is not None
                or self.speed <= 0 or m.state != OK or self.refused):
            return None
        if not self.node.alive("executor"):
            return "the executor was lost (its liveliness token went)"
        quiet = self.rx.idle_for()
        if quiet < LINK_QUIET_S:
            return None
        held = (m.ring_end_period() - m.period + self.unwritten()) * self.period_s / self.speed
        if held < LOW_HELD_S:
            return (f"the executor was lost (no frame for {quiet * 1e3:.0f} ms, "
                    f"{held * 1e3:.0f} ms of motion left)")
        return None

    def stop_alone(self, reason: str) -> None:
        """Slow the motion held to rest along its path (hardware_sim.selfstop); every
        frame of the job still to come is dropped."""
        m = self.machine
        item = self.rx.next(timeout=0.0)  # first, every frame the link holds
        while item is not None and self.end is None:
            self.handle(item)
            item = self.rx.next(timeout=0.0)
        if self.end is not None or m.state != OK:
            return  # the job's end came with them: it runs out as sent
        idx = (m.ring.head + np.arange(m.ring.ready)) % len(m.ring.slots)
        held = np.concatenate([m.ring.slots[idx]] + [f.data[done:] for f, done in
                                                      self.writing])
        motion, at_rest = motion_held(held)
        if m.dwell_left:  # a dwell runs at the head: the path is at rest
            motion, at_rest = motion[:0], True
        steps = motion["steps"].astype(np.int64)
        self.cut(2**62, 0)  # drops the ring (but a dwell running) and the link FIFO
        self.alone = frames.motion_entries((steps if at_rest else ramp_to_rest(steps)).T)
        self.alone_reason = reason
        self.node.emit("stopping", f"{reason}: the machine stops on the path by itself "
                       f"over {len(self.alone) * self.period_s * 1e3:.0f} ms", job=self.job,
                       data={"period": m.period, "entries": len(self.alone)})

    def account(self, ran: Ran) -> None:
        """Credits for the entries run, encoder samples, relay and limit events."""
        self.credit_freed()
        self.samples.extend(ran.samples)
        for change in ran.io:
            self.io.append(change)
            held = f" oriented at {change['orient_angle']:g}°" if change["oriented"] else ""
            self.node.emit("io", f"spindle {'on' if change['spindle'] else 'off'}"
                           f"{' ccw' if change['ccw'] else ''} {change['rpm']:g} rpm{held}, "
                           f"flood {change['flood']}, mist {change['mist']} at period "
                           f"{change['period']}", job=self.job, data=change)
        for edge in ran.edges:
            self.node.emit("home_switch", f"home switch {edge['axis']} "
                           f"{'closed' if edge['closed'] else 'opened'} at {edge['at']:.4f} mm "
                           f"(period {edge['period']})", job=self.job, data=edge)
        if ran.tripped:  # the machine stopped itself: drop what it will not run
            self.drop_queued()
            self.announce(ESTOP, "hard_limit")
        self.flush_encoders(force=False)

    def credit_freed(self) -> None:
        """Ring entries freed since the last call (run or dropped): return the credits of
        the frames now fully out of the machine."""
        ring = self.machine.ring
        n, self.freed_seen = ring.freed - self.freed_seen, ring.freed
        while self.running and n > 0:
            take = min(n, self.running[0][1])
            self.running[0][1] -= take
            n -= take
            if self.running[0][1] == 0:
                self.rx.done(self.running.popleft()[0])

    def drop_queued(self) -> None:
        """After a stop: the entries still in the link FIFO are dropped, credits returned."""
        for frame, left in self.running:
            self.dropped += left
            self.rx.done(frame)
        self.running.clear()
        self.writing.clear()

    def stop(self, state: str, reason: str, kind: str) -> None:
        """Latch ``state``: no step after this period; the job's queued entries dropped."""
        self.machine.stop(state, reason)
        self.credit_freed()
        self.drop_queued()
        self.flush_encoders(force=True)  # (the last samples: where it stopped)
        self.announce(state, kind)

    def announce(self, state: str, kind: str) -> None:
        m = self.machine
        self.node.emit(kind, f"machine {state.upper()}: {m.reason}", job=self.job,
                       data={"state": m.state, "period": m.period})

    def abandon(self) -> None:
        """A reset while a job's stream never ended (its executor died): that job is over,
        nothing of it runs after the reset, and the clock stops with it."""
        if self.job is not None and self.end is None and (self.started or self.running):
            self.machine.ring.flush()
            self.credit_freed()
            self.drop_queued()
            self.node.emit("abandoned", f"job {self.job} abandoned at the reset: its "
                           "stream never ended", job=self.job)
            self.new_job(None, 1.0)

    def estop(self, reason: str) -> dict:
        """The e-stop input: run what the clock has reached, then stop step output, so
        the last period with steps is the one the command arrived in."""
        m = self.machine
        due = self.due() if self.started and self.speed > 0 and m.state == OK else 0
        clock = m.period + due
        if due:
            self.account(m.run(due))
        if m.state == OK:
            self.stop(ESTOP, f"{reason} at period {m.period}", "estop")
        return {"state": m.state, "reason": m.reason, "period": m.period,
                "clock_period": clock if self.started and self.speed > 0 else m.period}

    def cut(self, through_seq: int, keep: int) -> dict:
        """Drop what the executor replaces: every entry beyond the ``keep`` oldest the
        machine holds (the ring's, then the link FIFO's: the margin the executor needs to
        send the new ones), and every frame up to ``through_seq`` still to arrive.
        Returns the period the next entry written will run in."""
        ring = self.machine.ring
        link_keep = max(0, keep - ring.ready)  # the link FIFO's oldest kept beyond the ring
        link_periods = 0
        for item in self.writing:
            frame, done = item
            kept = min(len(frame.data) - done, link_keep)
            link_keep -= kept
            link_periods += int(frames.ticks(frame.data[done:done + kept]).sum())
            drop = len(frame.data) - done - kept
            if drop:
                self.dropped += drop
                item[0] = dataclasses.replace(frame, data=frame.data[:done + kept])
                for run in self.running:
                    if run[0] is frame:
                        run[0] = item[0]
                        run[1] -= drop
        self.writing = collections.deque(w for w in self.writing if w[1] < len(w[0].data))
        cut = ring.truncate(keep)  # the newest: the last frames' entries (none is in the
        # link FIFO then: it keeps entries only once the ring's are all kept)
        self.dropped += cut
        for run in reversed(self.running):
            take = min(cut, run[1])
            run[1] -= take
            cut -= take
            if cut == 0:
                break
        kept = collections.deque()
        for run in self.running:
            if run[1] > 0:
                kept.append(run)
            else:
                self.rx.done(run[0])
        self.running = kept
        self.cut_through = max(self.cut_through, through_seq)
        return {"period": self.machine.ring_end_period() + link_periods, "machine_period":
                self.machine.period, "ring_ready": ring.ready,
                "link_kept": sum(len(f.data) - d for f, d in self.writing)}

    # ---- encoders and the end of a job ------------------------------------------------
    def flush_encoders(self, force: bool) -> None:
        pending = self.samples
        if not pending or (not force and pending[-1]["period"][-1] - pending[0]["period"][0]
                           < self.publish_every):
            return
        batch = np.concatenate(pending)
        pending.clear()
        self.enc_pub.put(frames.encode(frames.KIND_ENCODERS, self.job or 0, self.enc_seq,
                                       int(batch["period"][0]), batch))
        self.enc_seq += 1

    def finish(self) -> None:
        """The program's last entry ran (or the machine stopped): settle, report."""
        m = self.machine
        self.program_periods = m.period
        if not self.refused and self.settle:
            self.account(m.idle(self.settle))
        self.flush_encoders(force=True)
        self.rx.ack_end(self.end, self.summary())
        self.end = None
        self.started = False  # the clock stops with the job: idle is not an underrun
        self.node.stats["jobs"] = self.node.stats.get("jobs", 0) + 1

    def summary(self) -> dict:
        m = self.machine
        names = [AXES[i] for i in m.spec.encoder_axes]
        return {"frames": self.frames, "entries": m.entries, "periods": m.period,
                "steps": m.steps.tolist(), "underruns": int(m.state == FAULT and
                                                            "underrun" in m.reason),
                "clock_slips": self.slips, "duplicates": self.rx.duplicates,
                "state": m.state, "reason": self.refused or m.reason,
                "refused": self.refused is not None,
                "dropped": self.dropped + m.dropped, "stop_period": m.stop_period,
                "min_fill": self.min_fill, "min_margin": self.min_margin(), "io": self.io,
                "relays": dict(m.relays),
                "encoder_batches": self.enc_seq, "illegal_transitions": m.illegal,
                "carriage": m.carriage.tolist(),
                "clock_wall": self.last_run - self.t0 if self.started else 0.0,
                "program_periods": self.program_periods,
                "encoder_counts": {n: int(c) for n, c in zip(names, m.counts)},
                "encoder_position": {n: float(c) / cpm for n, c, cpm in
                                     zip(names, m.counts, m.spec.counts_per_mm)}}

    def state_reply(self) -> dict:
        m = self.machine
        names = [AXES[i] for i in m.spec.encoder_axes]
        return {"state": m.state, "reason": m.reason, "period": m.period,
                "latch": m.latches, "steps": (m.origin_steps + m.steps[:3]).tolist(),  # absolute
                "encoder_counts": {n: int(c) for n, c in zip(names, m.counts)},
                "relays": dict(m.relays), "carriage": m.carriage.tolist(),
                "carriage_machine": m.machine_position(),  # (the simulation's truth)
                "home_switches": {AXES[i]: s.public() for i, s in enumerate(m.switches)},
                "job": self.job, "ring_ready": m.ring.ready, "queued": self.queued(),
                "illegal_transitions": m.illegal}


def start(node: Node) -> Callable[[], None]:
    cp = Coprocessor(node)

    def on_estop(payload: bytes) -> Reply:
        no_payload("estop", payload)
        with cp.lock:
            return Reply(True, cp.estop("e-stop input"))

    def on_reset(payload: bytes) -> Reply:
        no_payload("reset", payload)
        with cp.lock:
            was = cp.machine.state
            cp.abandon()
            cp.machine.reset()
            if was != OK:
                node.emit("reset", f"machine {was.upper()} cleared", data={"state": OK})
            return Reply(True, cp.state_reply())

    def on_state(payload: bytes) -> Reply:
        no_payload("state", payload)
        with cp.lock:
            return Reply(True, cp.state_reply())

    def on_cut(payload: bytes) -> Reply:
        msg = messages.decode(payload, messages.Cut)
        with cp.lock:
            if cp.job != msg.job:
                raise ProtocolError(ErrorCode.REFUSED, f"cut: job {msg.job} is not the running job")
            return Reply(True, cp.cut(msg.through_seq, msg.keep))

    node.on_command("cut", on_cut)
    node.on_command("estop", on_estop)
    node.on_command("reset", on_reset)
    node.on_command("state", on_state)


    def receive_timeout() -> float:
        m = cp.machine
        if m.ring.ready:
            return 0.0 if cp.speed <= 0 else TICK_S
        return 0.001 if cp.end is None and cp.started else 0.05

    def step() -> None:
        m = cp.machine
        if cp.end is None and cp.unwritten() < m.ring.free:  # room: take what has come
            item = cp.rx.next(timeout=receive_timeout())
            while item is not None:
                with cp.lock:
                    cp.handle(item)
                if isinstance(item, StreamEnd) or cp.unwritten() >= m.ring.free:
                    break
                item = cp.rx.next(timeout=0.0)
        elif cp.speed > 0:
            time.sleep(TICK_S)  # frames wait in the link: let the clock run a tick, then
            # top the ring up (without this the loop spun a whole core)
        with cp.lock:
            lost = cp.executor_lost()
            if lost is not None:
                cp.stop_alone(lost)
            cp.fill_ring()
            cp.run_clock()
            if cp.end is not None and not cp.unwritten() and (m.ring.ready == 0
                                                          or m.state != OK):
                cp.finish()

    def loop() -> None:
        while not node.stopping.is_set():
            try:
                step()
            except (Overrun, ProtocolError, StreamBroken) as exc:
                node.report(f"job {cp.job}: {exc}", job=cp.job)
                with cp.lock:
                    if cp.machine.state == OK:
                        cp.stop(FAULT, str(exc), "fault")

    return loop
