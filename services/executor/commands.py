"""The operator's commands (``cmd/<name>``): each checked against the state table
(``execution.states``: a command in a state that does not allow it is refused, naming the
state, and nothing changes), its effect on the job and the state, and every call kept in
the command log.  ``hold``, ``stop``, ``resume`` and ``feed`` only set the job's target
rate and flags; the producer ramps the path clock to it (``services.executor.retime``)."""
from __future__ import annotations

import collections
import threading
import time
from typing import Callable, Protocol

import numpy as np

from execution import states
from execution.states import AUTO, ESTOP, HOLD, HOMING, MANUAL
from protocol import keys, messages
from protocol.bus import Node, RequestFailed, StreamSender, no_payload
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import (Action, FeedOverride, OptionalStop, RapidOverride, Reply,
                               SpindleOverride)
from services.executor.job import Job
from services.executor.homing import Homing
from services.executor.jogging import Jogger

MAX_OVERRIDE = 2.0
RESET_WAIT = 3.0  # s a reset waits for the stopped job to end before it is refused
HISTORY_ROWS = 2000  # position_log: 2 s of the status history (a row per ms)


class CommandHost(Protocol):
    """What the commands need of the executor: its state, feed and job under ``cv``."""
    node: Node
    cv: threading.Condition
    state: str
    feed: float
    optional_stop: bool
    spindle_override: float
    job: Job | None
    tx: StreamSender
    jogger: Jogger
    homing: Homing

    def set_state(self, state: str, reason: str = "") -> None: ...

    def snapshot(self) -> dict: ...


class OperatorCommands:
    """The operator's commands of one executor, and their log."""

    def __init__(self, ex: CommandHost) -> None:
        self.ex = ex
        self.log: collections.deque = collections.deque(maxlen=256)

    def logged(self, name: str, handler: Callable[[bytes], Reply]) -> Callable[[bytes], Reply]:
        """``handler`` with every call kept in the command log: when, what, the state
        before and after, and the outcome."""
        def run(payload: bytes) -> Reply:
            entry = {"wall": time.time(), "command": name, "state_before": self.ex.state}
            try:
                reply = handler(payload)
                entry["outcome"] = "ok"
                return reply
            except ProtocolError as exc:
                entry["outcome"] = f"{exc.code}: {exc.message}"
                raise
            finally:
                entry["state_after"] = self.ex.state
                self.log.append(entry)
        return run

    def command(self, name: str, payload: bytes) -> Reply:
        if name == "optional_stop":
            msg = messages.decode(payload, OptionalStop)
        elif name in ("feed", "spindle_override", "rapid_override"):
            msg = messages.decode(payload, {"feed": FeedOverride, "rapid_override":
                                            RapidOverride}.get(name, SpindleOverride))
            top = 1.0 if name == "rapid_override" else MAX_OVERRIDE
            if not 0.0 <= msg.override <= top:
                raise ProtocolError(ErrorCode.INVALID_FIELD, f"{msg.TYPE}."
                                    f"override must lie in [0, {top:g}], got "
                                    f"{msg.override!r}", field="override")
        else:
            no_payload(name, payload)
            msg = None
        with self.ex.cv:
            states.check(name, self.ex.state)
            homing = name == "stop" and self.ex.state == HOMING
            if not (name == "stop" and self.ex.state in (MANUAL, HOMING)):
                self._apply(name, msg)
                self.ex.cv.notify_all()
                return Reply(True, self.ex.snapshot())
        if homing:
            return self.ex.homing.stop()
        return self.ex.jogger.stop()  # (it plans outside the lock)

    def _apply(self, name: str, msg: FeedOverride | None) -> None:
        """An allowed operator command's effect on the job and the state (cv held)."""
        job = self.ex.job
        if name == "start":
            if job is None or job.finished.is_set() or job.started:
                raise ProtocolError(ErrorCode.REFUSED, "start: no program is loaded and waiting "
                                    "(load one with start: false)", state=self.ex.state)
            job.started = True
            self.ex.set_state(AUTO, f"job {job.start.job} started")
        elif name == "hold":
            job.rate.target, job.rate.urgent = 0.0, True
            self.ex.set_state(HOLD, "operator hold")
        elif name == "resume":
            job.rate.target, job.rate.cut_next = self.ex.feed, True
            self.ex.set_state(AUTO, "operator resume")
        elif name == "stop":
            if job is None or job.finished.is_set():
                raise ProtocolError(ErrorCode.REFUSED,
                                    "stop: no program to stop", state=self.ex.state)
            job.rate.target, job.rate.urgent = 0.0, True
            job.stopping = "stopped by the operator"
            if not job.started:  # never moved: end it where it stands
                job.stepper.clock.freeze(job.stepper.next_period * job.period_s)
                job.started = True
        elif name == "optional_stop":
            self.ex.optional_stop = msg.on  # (read when a program's M1 is reached)
        elif name == "feed":
            self.ex.feed = msg.override
            if job is not None and self.ex.state == AUTO:
                job.rate.target, job.rate.cut_next = self.ex.feed, True
        elif name == "rapid_override":
            self.ex.retimer.rapid_override = msg.override  # (the producer's next frame)
        elif name == "spindle_override":
            self.ex.spindle_override = msg.override
            if job is not None and not job.finished.is_set() and job.spindle is not None \
                    and job.spindle.on:  # the spindle turning: its speed again, from the
                # point production is at (an action: made again if production rewinds)
                job.actions.insert(0, Action(job.start.job, -1, job.stepper.tau, job.spindle))

    def estop(self, payload: bytes) -> Reply:
        no_payload("estop", payload)
        try:
            reply = self.ex.node.request("hardware_sim", "estop", timeout=2.0)
        except (RequestFailed, TimeoutError) as exc:
            raise ProtocolError(ErrorCode.REFUSED, f"the machine did not take the e-stop: {exc}",
                                state=self.ex.state) from None
        with self.ex.cv:
            job = self.ex.job
            if job is not None and not job.finished.is_set():
                job.end_at_once("e-stop")
            self.ex.set_state(ESTOP, "e-stop")
            self.ex.cv.notify_all()
            return Reply(True, {**self.ex.snapshot(), "machine": reply.data})

    def reset(self, payload: bytes) -> Reply:
        no_payload("reset", payload)
        with self.ex.cv:
            states.check("reset", self.ex.state)
            job = self.ex.job
        if job is not None and not job.finished.wait(RESET_WAIT):  # (an e-stop's job ends
            # once the machine has said where it stopped: a moment)
            raise ProtocolError(ErrorCode.REFUSED, "reset: the job is still ending",
                                state=self.ex.state)
        down = [p for p in keys.PROCESSES if p != "executor" and not self.ex.node.alive(p)]
        if down:
            raise ProtocolError(ErrorCode.REFUSED, f"reset: {', '.join(down)} not running (the "
                                "launcher restarts a lost process: reset again once it "
                                "is back)", state=self.ex.state)
        reply = self.ex.node.request("hardware_sim", "reset", timeout=2.0)
        with self.ex.cv:
            self.ex.cleared(reply.data.get("latch", 0), "reset")
            return Reply(True, {**self.ex.snapshot(), "machine": reply.data})

    def position_log(self) -> dict:
        """The motion the machine ran, every ms for the last 2 s of the current or last
        job: period, path time, position."""
        with self.ex.cv:
            job = self.ex.job
            if job is None:
                return {"job": None, "rows": []}
            st = job.stepper
            n = min(st.history_n, HISTORY_ROWS)
            rows = st.history[(st.history_n - n + np.arange(n)) % len(st.history)]
            done = job.frame_ends[max(min(self.ex.tx.consumed, len(job.frame_ends)) - 1, 0)]
            rows = rows[rows[:, 0] <= done]
            return {"job": job.start.job, "columns": ["period", "path_time", "x", "y", "z"],
                    "rows": rows[:, :5].tolist()}
