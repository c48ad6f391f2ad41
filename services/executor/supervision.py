"""The machine's safety as the executor sees it: every process on the motion path watched
while a job runs (one that dies or hangs stops the job on the path and latches FAULT),
the machine's own latches followed at once (e-stop input, hard limit, underrun, a fault:
only when the machine, asked, confirms them — anyone on the bus can publish an event),
the launcher's word of a lost process, and at start the machine's latch adopted."""
from __future__ import annotations

import threading
from typing import Protocol

import numpy as np

from execution.states import ESTOP, FAULT
from protocol import keys
from protocol.bus import Node, StreamReceiver, StreamSender
from protocol.messages import Event
from services.executor.job import Job


class WatchHost(Protocol):
    """What the watch needs of the executor: its state and job under ``cv``, the links,
    and the machine's own account."""
    node: Node
    cv: threading.Condition
    state: str
    reason: str
    latch_entries: int
    cleared_latch: int
    job: Job | None
    here: np.ndarray
    steps_per_mm: np.ndarray
    tx: StreamSender
    rx: StreamReceiver | None

    def set_state(self, state: str, reason: str = "") -> None: ...

    def cleared(self, latch: int, reason: str) -> None: ...

    def machine_state(self) -> dict | None: ...


class Supervision:
    """The watch over one executor's job, and its answers to the machine's and the
    launcher's events."""

    def __init__(self, ex: WatchHost) -> None:
        self.ex = ex
        self.node = ex.node

    def process_lost(self, process: str, text: str) -> None:
        """The launcher says a process on the motion path died (or hung and was killed):
        FAULT with its reason, whatever the state (a job running is stopped on the path
        by :meth:`watch`, which saw its token go); a restarted executor hears of itself."""
        with self.ex.cv:
            if self.ex.state == FAULT and text not in self.ex.reason:
                self.ex.reason = f"{self.ex.reason}; {text}"
                self.node.emit("state", f"FAULT: {self.ex.reason}", data={
                    "from": FAULT, "to": FAULT, "reason": self.ex.reason})
            elif self.ex.state not in (ESTOP, FAULT):
                self.ex.set_state(FAULT, text)
            if process == "hardware_sim" and self.ex.cfg.homing_required:
                # a restarted coprocessor counts from 0 again: where the axes are is lost
                self.ex.homed = [False] * 3
                self.ex.jogger.set_homed(self.ex.homed)
            self.ex.cv.notify_all()

    def adopt_machine_state(self) -> None:
        """At start (perhaps restarted after a crash): the machine's own latch, if any,
        is the executor's state, so nothing runs before a reset, and where it stands is
        where the next program starts."""
        data = self.ex.machine_state()
        if data is None:
            return  # not up yet: a job's start asks it anyway
        with self.ex.cv:
            self.ex.here = np.asarray(data["steps"], float) / self.ex.steps_per_mm
            if data.get("state") in (ESTOP, FAULT):
                self.ex.set_state(data["state"], f"the machine is latched: {data['reason']}")

    def watch(self) -> None:
        """Liveliness of every process on the motion path while a job runs: one that dies
        (its token goes at once) or hangs (at the lease) stops the job — on the path
        within the limits if the machine is there, else at once — and latches FAULT."""
        path = [p for p in keys.PROCESSES if p != "executor"]
        while not self.node.stopping.wait(0.02):
            with self.ex.cv:
                job = self.ex.job
                if job is None or job.finished.is_set() or not job.started:
                    continue
            lost = [p for p in (["hardware_sim"] if job.jog else path)
                    if not self.node.alive(p)]
            if not lost:
                continue
            reason = f"{', '.join(lost)} lost during the job"
            with self.ex.cv:
                if job.finished.is_set() or job.lost:
                    continue
                job.lost = reason
                if job.stopping is None:
                    job.error = job.stopping = reason
                    job.rate.target = 0.0
                if "hardware_sim" in lost:  # nothing to stop on: end now
                    job.stepper.clock.freeze(job.stepper.next_period * job.period_s)
                self.ex.set_state(FAULT, reason)
                self.ex.cv.notify_all()

    def machine_event(self, kind: str, text: str) -> None:
        """The machine latched a stop by itself (e-stop input, hard limit, underrun, a
        fault): the state follows at once and the job ends where it stands."""
        state = FAULT if kind in ("fault", "underrun", "link_lost") else ESTOP
        with self.ex.cv:
            job = self.ex.job
            if kind in ("underrun", "link_lost") and job is not None:
                text = f"{text}; {self.why_underrun(job)}"
            if job is not None and not job.finished.is_set():
                job.end_at_once(text)
            self.ex.set_state(state, text)
            self.ex.cv.notify_all()

    def why_underrun(self, job: Job) -> str:
        """Which stage fell behind when the machine ran dry, and what to do (cv held)."""
        st = job.stepper
        ahead = job.known_until() - st.tau  # s of path the producer could still evaluate
        stall = self.node.probe.longest_since(2.0) if self.node.probe else 0.0
        waiting = self.ex.rx.waiting() if self.ex.rx is not None else 0
        if ahead > job.frame_entries * job.period_s:
            where = (f"the executor fell behind: it had {ahead:.2f} s of trajectory ready "
                     f"and {self.ex.tx.sent - self.ex.tx.consumed} frames in flight"
                     + (f"; it did not run for {stall:.0f} ms just before" if stall else ""))
        else:
            where = (f"the trajectory ran out: the executor had {max(ahead, 0.0):.3f} s of "
                     f"path ahead and {waiting} trajectory items waiting (the blender or a "
                     "stage before it fell behind)")
        return (f"{where}. On a busy computer: close other work, use --speed max for a dry "
                "run, or set machine.priority = \"realtime\" (docs/realtime.md)")

    # ---- events ---------------------------------------------------------------------
    def on_machine_event(self, ev: Event) -> None:
        """Follow a latch or a reset the machine itself confirms, asked (anyone on the bus
        can publish on its events key, so an event alone changes nothing).  Asking takes
        a moment in which a reset may come and go: a latch the machine answered with is
        followed only if no reset has cleared it since (its number, ``latch``), and a
        reset only if nothing latched here meanwhile (a machine just reset is not latched
        again by a stale answer, nor one just latched cleared)."""
        kind = ev.kind
        if kind not in ("estop", "hard_limit", "fault", "underrun", "link_lost", "reset"):
            return
        with self.ex.cv:
            entries = self.ex.latch_entries
        data = self.ex.machine_state()
        if data is not None and (kind == "reset") != (data["state"] == "ok"):
            self.node.report(f"a machine event {kind!r} that the machine does not confirm "
                             f"(it is {data['state']}): ignored", level="warning")
            return
        latch = data.get("latch", 0) if data is not None else None  # (None: no answer:
        # a latch is followed, the safe side; a reset is not)
        with self.ex.cv:
            if kind != "reset":
                if latch is None or latch > self.ex.cleared_latch:
                    self.machine_event(kind, ev.message)
            elif latch is not None and self.ex.latch_entries == entries \
                    and self.ex.state in (ESTOP, FAULT):
                self.ex.cleared(latch, "the machine was reset")

    def on_launcher_event(self, ev: Event) -> None:
        data = ev.data or {}
        if data.get("process") not in keys.PROCESSES:
            return  # the recorder: never the machine's business
        if ev.kind == "process_lost" or (ev.kind == "process_restarted"
                                         and data["process"] == "executor"):
            self.process_lost(data["process"], ev.message)
