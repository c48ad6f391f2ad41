"""Production of frames: the producer thread evaluates the job's trajectory period after
period up to what is committed, queues the entries (motion, and the non-motion blocks
as command entries at their path time), and sends full frames as the machine's credits
allow — never blocking, so an operator's command reaches production within a couple of
milliseconds.  It is the only sender: the jogs' re-plans and the path clock's ramps and
cuts are applied here, between two frames."""
from __future__ import annotations

import threading
import traceback
from typing import Protocol

import numpy as np

from motion.steps import StepOverflow
from protocol import frames, messages
from protocol.bus import Node, StreamBroken, StreamSender
from protocol.messages import Action
from execution.states import HOLD
from services.executor.job import Job
from services.executor.jogging import Jogger
from services.executor.retime import Retimer


class ProducerHost(Protocol):
    """What production needs of the executor: the job under ``cv``, the link, and the
    job's end (the report, the state after it)."""
    node: Node
    cv: threading.Condition
    job: Job | None
    tx: StreamSender
    optional_stop: bool
    spindle_override: float

    def set_state(self, state: str, reason: str = "") -> None: ...

    def finish(self, job: Job, summary: dict) -> None: ...

    def machine_done(self, summary: dict) -> str | None: ...


class Producer:
    """The producer thread's work for one executor."""

    def __init__(self, ex: ProducerHost, retimer: Retimer, jogger: Jogger) -> None:
        self.ex, self.retimer, self.jogger = ex, retimer, jogger
        self.node, self.cv, self.tx = ex.node, ex.cv, ex.tx

    def produce_forever(self) -> None:
        while not self.node.stopping.is_set():
            with self.cv:
                job = self.ex.job
                if job is None or job.finished.is_set() or not (job.started and job.linked) \
                        or not self.retimer.may_start(job):
                    self.cv.wait(0.02 if job is not None and job.waiting_since else 0.05)
                    continue
            try:
                self.produce_step(job)
            except (StreamBroken, StepOverflow) as exc:
                self.node.report(f"job {job.start.job}: {exc}", job=job.start.job)
                job.error = job.error or str(exc)
                if not self.node.alive("hardware_sim"):
                    job.lost = job.lost or "hardware_sim lost during the job"
                    job.error = job.lost
                self.ex.finish(job, {})
            except Exception as exc:  # a bug fails the job, never the process
                self.node.report(f"job {job.start.job}: internal error {exc!r}\n"
                                 + traceback.format_exc(), job=job.start.job)
                job.error = job.error or f"executor: internal error: {exc!r}"
                self.ex.finish(job, {})

    def produce_step(self, job: Job) -> None:
        """One frame's worth of entries (or less, up to the committed horizon), an action
        whose time has come, or the job's end.  Frames go out as credits allow, never
        blocking: so a command reaches production within a couple of milliseconds."""
        self.send_frames(job, final=False)
        with self.cv:
            st = job.stepper
            self.jogger.refilled(job)
            if job.jog and job.jog.replan is not None:
                self.jogger.apply(job)
            if job.jog and job.jog.swaps:
                self.jogger.swap(job)
            self.retimer.apply_rate(job)
            if len(job.pending) >= job.frame_entries and job.stopping is None:
                self.cv.wait(0.002)  # a frame waits for its credit
                return
            if job.actions and st.count_until(job.actions[0].t, 1) == 0:
                self.act(job, job.actions.pop(0))  # the path has reached it
                return
            limit = job.actions[0].t if job.actions else job.known_until()
            ended = job.end is not None and not job.actions
            if job.jog and job.jog.swaps:  # a jog's re-plan: up to its time, then it is
                limit, ended = job.jog.swaps[0][0], False  # swapped in
            if job.stopping is not None and not job.actions:
                # stopping and no ramp fits the path known: run the known moves out (each
                # ends at rest by itself), never past them
                limit, ended = st.trajectory.end_time, True
            held = st.clock.steady(st.next_period * st.period_s) == 0.0
            done = (job.stopping is not None and held) or \
                (ended and st.tau >= st.trajectory.end_time)
            job.closing = done
            if not done:
                n = st.count_until(limit, job.frame_entries, crossing=ended)
                if n == 0:
                    self.cv.wait(0.01)
                    return
                job.produce(n)
        if not done:
            self.send_frames(job, final=False)
            return
        if job.stopping is not None and job.error is None:
            job.error = job.stopping
        self.send_frames(job, final=True)
        self.ex.finish(job, self.tx.finish(job.error, verify=self.ex.machine_done))

    def act(self, job: Job, item: Action) -> None:
        """Non-motion blocks, at rest at ``item.t``: spindle, orientation, coolant and
        dwell become command entries, the others events."""
        b = item.block
        st = job.stepper
        job.done_actions.append((st.next_period, item))  # (redone if production rewinds)
        if b.kind == "dwell":
            st.trajectory.hold_until(item.t + b.seconds)
            n = st.periods_until(item.t + b.seconds, limit=job.frame_entries * 64)
            if n and st.clock.steady(st.next_period * st.period_s) == 1.0:
                job.pending = np.concatenate((job.pending, frames.command_entry(
                    frames.CMD_DWELL, periods=n)))
                st.skip(n)
            return  # otherwise in path time: the held trajectory makes still entries
        data = {k: v for k, v in messages.to_obj(b).items()
                if v is not None and k not in ("type", "v", "job", "seq")}
        if b.kind == "pause":
            data["paused"] = self.pause(job, b)
        if b.kind == "spindle":  # (at the operator's spindle override)
            job.spindle = b
            rpm = float(b.rpm) * self.ex.spindle_override if b.on else 0.0
            data["rpm_commanded"] = rpm
            job.pending = np.concatenate((job.pending, frames.command_entry(
                frames.CMD_SPINDLE, on=int(b.on), ccw=int(b.ccw), rpm=rpm)))
        elif b.kind == "orient":  # (the spindle stopped: no override brings it back)
            job.spindle = None
            job.pending = np.concatenate((job.pending, frames.command_entry(
                frames.CMD_ORIENT, mode=frames.ORIENT_MODES.index(b.mode), angle=b.angle)))
        elif b.kind == "coolant":
            job.pending = np.concatenate((job.pending, frames.command_entry(
                frames.CMD_COOLANT, flood=int(b.flood), mist=int(b.mist))))
        if b.kind == "message":
            text = b.text
        elif b.mode == "manual_retract":
            text = f"G88: the program stops for a manual retract at t={item.t:.3f} s"
        else:
            text = f"{b.kind.replace('_', ' ')} at t={item.t:.3f} s"
        self.node.emit(b.kind, text, job=item.job, line=b.line, data=data)

    def pause(self, job: Job, b) -> bool:
        """M0, or M1 with the switch on (else False: passed): the path is at rest here
        (the blender ends what comes before a non-motion block at rest, every derivative
        zero), so its clock stops at once — not after a ramp, which would start past it —
        in HOLD until the operator's resume."""
        if b.optional and not self.ex.optional_stop or b.mode == "manual_retract":
            return False  # (G88's stop: the job ends here; the interpreter's ``continue``
            # runs the rest as a new job, from where the operator's jogs leave the tool)
        st = job.stepper
        st.clock.freeze(st.next_period * st.period_s)
        job.rate.target, job.rate_changed = 0.0, True
        what = "single block" if b.mode == "single_block" else f"M{1 if b.optional else 0}"
        self.retimer.announce(job, st.clock.last, f"{what} pause")
        self.ex.set_state(HOLD, f"single block: line {b.line} done (resume runs the next)"
                          if b.mode == "single_block" else
                          f"{what} at line {b.line}: the program pauses (resume goes on)")
        return True

    def send_frames(self, job: Job, final: bool) -> None:
        """Send every full frame of pending entries (and the rest when ``final``)."""
        fe = job.frame_entries
        tx = self.tx
        while True:
            with self.cv:
                if len(job.pending) < (1 if final else fe):
                    return
                if not final and tx.sent >= tx.consumed + tx.window:
                    return  # no credit yet: the producer comes back
                chunk = job.pending[:fe]
                job.pending = job.pending[len(chunk):]
                first = job.pending_first
                job.pending_first += int(frames.ticks(chunk).sum())
                job.frame_ends.append(job.pending_first)
                job.frames += 1
            self.tx.send(lambda seq: frames.encode(frames.KIND_STEPS, job.start.job, seq,
                                                   first, chunk))
