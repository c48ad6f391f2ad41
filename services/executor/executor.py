"""The executor's shared state: the machine state and the job, under one condition
variable (``cv``), and the parts that work on them — the receiver side here (the
trajectory stream's items into the job), production (:mod:`.production`), the path
clock's ramps and cuts (:mod:`.retime`), jogging (:mod:`.jogging`), the operator's
commands (:mod:`.commands`), the watch (:mod:`.supervision`) and the job report
(:mod:`.report`).

Four threads share a job: the receiver appends pieces and non-motion blocks, staying at
most ``LOOKAHEAD`` s of path time ahead of production so a hold always has the path it
ramps along; the producer evaluates frame after frame up to what is committed and sends
them (blocking on the machine's credits: that paces it in real time); the status thread
publishes at 50 Hz; the watch follows the processes on the motion path.  The commands
come on zenoh's threads."""
from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable

import numpy as np

from execution.states import AUTO, ESTOP, FAULT, HOMING, IDLE, MANUAL
from motion.trajectory import TimedMove
from protocol import keys, messages
from protocol.bus import JobFailed, Node, RequestFailed, StreamBroken, StreamReceiver, \
    StreamSender
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import Action, JobStart, Status, StreamEnd, TrajectoryPiece
from services.codec import move_from_message
from services.executor.commands import OperatorCommands
from services.executor.homing import Homing
from services.executor.job import Job, Stopped
from services.executor.jogging import Jogger
from services.executor.production import Producer
from services.executor.report import job_report
from services.executor.retime import LOOKAHEAD, Retimer
from services.executor.supervision import Supervision

log = logging.getLogger("snapcnc")

STATUS_HZ = 50.0


class Executor:
    """The machine state and the job, shared by the receiver, the producer, the commands
    and the status thread (all under ``cv``)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        cfg = node.cfg
        self.cfg = cfg
        self.cv = threading.Condition()
        self.state = IDLE
        self.reason = ""
        # how often ESTOP or FAULT was entered here, and the machine's latch number the
        # last reset cleared: what tells a stale machine event (on_machine_event)
        self.latch_entries = self.cleared_latch = 0
        self.feed = 1.0
        self.spindle_override = 1.0  # times the programmed spindle speed
        self.optional_stop = True  # the M1 switch (LinuxCNC's "stop at M1"): on until the
        # operator turns it off — a program's M1 is there to stop for
        self.job: Job | None = None
        self.here = np.zeros(3)  # where the machine stands after the last job (mm)
        # homed axes: a machine that must home starts with none (until then its
        # coordinates are the step counter's since switch-on); one that need not (the
        # simulation places its carriage) starts homed
        self.homed = [not cfg.homing_required] * 3
        self.axis_limits = np.array([a.limits for a in cfg.axes]).T  # (4, 3)
        self.steps_per_mm = np.array([a.steps_per_mm for a in cfg.axes])
        self.path_limits = np.array(cfg.path_limits)
        self.tx = StreamSender(node, "frames", cfg.frame_window(1.0))
        self.trace_pub = node.declare_publisher(keys.trace(node.machine))
        self.status_pub = node.declare_publisher(keys.status(node.machine, "executor"),
                                                 reliable=False)
        self.rx: StreamReceiver | None = None  # the trajectory stream (start() sets it)
        self.retimer = Retimer(node, self.tx, self.axis_limits, self.path_limits)
        self.jogger = Jogger(self, self.retimer)
        self.jogger.set_homed(self.homed)
        self.homing = Homing(self)
        self.producer = Producer(self, self.retimer, self.jogger)
        self.commands = OperatorCommands(self)
        self.supervision = Supervision(self)

    # ---- state ----------------------------------------------------------------------
    def set_state(self, state: str, reason: str = "") -> None:
        if state in (IDLE, MANUAL) and self.homing.active:
            state = HOMING  # (its moves are jogs: between and during them, still homing)
        if state != self.state:
            old, self.state, self.reason = self.state, state, reason
            self.latch_entries += state in (ESTOP, FAULT)
            job = self.job.start.job if self.job else None
            text = f"{old.upper()} -> {state.upper()}" + (f": {reason}" if reason else "")
            # (in the process log too: a latch must say why where the operator looks)
            log.log(logging.WARNING if state in (ESTOP, FAULT) else logging.INFO,
                    "executor: %s", text)
            self.node.emit("state", text, job=job,
                           data={"from": old, "to": state, "reason": reason})
            # and a status sample at once (cv held): a viewer, and a recording that stops
            # right after the job, see the new state without waiting for the 50 Hz grid
            self.status_pub.put(messages.encode(self.status()))

    def cleared(self, latch: int, reason: str) -> None:
        """The machine was reset through its latch number ``latch``: IDLE (cv held)."""
        self.cleared_latch = max(self.cleared_latch, latch)
        self.set_state(IDLE, reason)

    # ---- receiver side --------------------------------------------------------------
    def begin(self, item: JobStart) -> None:
        with self.cv:
            if self.job is not None and self.job.jog and not self.job.finished.is_set():
                raise JobFailed(f"refused: the machine is jogging (job {self.job.start.job},"
                                " state MANUAL): stop the jog, then load the program")
            why = self.not_ready()
            if why:
                raise JobFailed(f"refused: {why}")
            job = Job(item, self.node, item.autostart, self.feed)
            self.job = job
            if self.state in (ESTOP, FAULT):  # latched: the job ends at once, its report
                # saying why (let run, it would take its whole path time for a machine that
                # drops every frame, and hold off the reset meanwhile)
                job.end_at_once(f"refused: machine in {self.state.upper()} ({self.reason}): "
                                "reset it first")
            else:
                self.set_state(AUTO if job.started else IDLE, "" if job.started else
                               f"job {item.job} loaded, waiting for start")
        self.tx.window = self.cfg.frame_window(item.speed)
        try:
            self.tx.begin(item)
        finally:  # (failed: the producer's first send says why and ends the job)
            with self.cv:
                job.linked = True
                self.cv.notify_all()

    def not_ready(self) -> str | None:
        """Why no program may start now (cv held; None: it may)."""
        if self.state == HOMING:
            return "the machine is homing"
        return messages.not_homed(self.homed)

    def begin_jog(self, item: JobStart, prepare: Callable[[Job], None]) -> None:
        """Start a jog job (``prepare`` gives it its motion before the producer sees it)."""
        with self.cv:
            if self.job is not None and not self.job.finished.is_set():
                raise ProtocolError(ErrorCode.REFUSED, f"jog: job {self.job.start.job} is running",
                                    state=self.state)
            job = Job(item, self.node, True)
            prepare(job)
        self.tx.window = self.cfg.frame_window(item.speed)  # (a re-plan cuts through it)
        self.tx.begin(item)
        with self.cv:
            job.linked = True
            self.job = job
            self.set_state(MANUAL, f"jog {item.job}")
            self.cv.notify_all()

    def add_piece(self, item: TrajectoryPiece) -> None:
        job = self._job_of(item.job)
        move = move_from_message(item.move)
        with self.cv:
            if job.stopping is not None:
                return  # stopping: the path ends with what is known
            job.min_order = min(job.min_order, item.move.order)
            piece = TimedMove(item.t0, move, item.move.line)
            job.stepper.add(piece)
            job.pieces.append(piece)
            job.t0s.append(item.t0)
            job.lines.append(item.move.line)
            job.rapid_lines.update(item.rapid_lines)
            job.horizon = max(job.horizon, item.committed)
            self.cv.notify_all()
            while (job.horizon - job.stepper.tau > LOOKAHEAD and not job.finished.is_set()
                   and not self.node.stopping.is_set()):
                self.cv.wait(0.1)
        self._job_of(item.job)

    def add_action(self, item: Action) -> None:
        job = self._job_of(item.job)
        with self.cv:
            job.actions.append(item)
            job.horizon = max(job.horizon, item.t)
            self.cv.notify_all()

    def end(self, item: StreamEnd) -> dict:
        job = self._job_of(item.job)
        with self.cv:
            job.end = item
            # an upstream error (a bad line, a failed stage): the moves before it run out
            # (they end at rest), then the job ends with it; a lost process is watch()'s
            job.error = job.error or item.error
            self.cv.notify_all()
        while not job.finished.wait(0.1):
            if self.node.stopping.is_set():
                raise StreamBroken("executor: stopping")
        return {}

    def _job_of(self, job_id: int) -> Job:
        job = self.job
        if job is None or job.start.job != job_id:
            raise JobFailed(f"job {job_id} is not the running job")
        if job.finished.is_set():
            raise Stopped(job.error or "stopped")
        return job

    def failed(self, item: Any, exc: Exception) -> None:
        """A stream error fails the job: the producer ends it (if it is the one running)."""
        job = self.job
        if job is not None and job.start.job == item.job and not job.finished.is_set() \
                and not isinstance(exc, Stopped):
            with self.cv:
                job.error = job.error or str(exc)
                job.stopping = job.error
                job.rate.target = 0.0
                self.cv.notify_all()

    # ---- the machine's account and the job's end -------------------------------------
    def machine_state(self) -> dict | None:
        """The machine's own account (``cmd/state``): what the executor checks anything
        said on the bus about the machine against; None if it does not answer."""
        try:
            return self.node.request("hardware_sim", "state", timeout=2.0).data
        except (RequestFailed, TimeoutError):
            return None

    def machine_done(self, summary: dict) -> str | None:
        """An end acknowledgement holds only if the machine itself says it ran this job
        out: nothing left in its ring or link (else it was not the machine's)."""
        data = self.machine_state()
        if data is None:
            return None  # it cannot contradict: its liveliness decides (a refusal here
            # would wait for an acknowledgement that never comes)
        if data.get("job") != self.tx.job or data.get("ring_ready") or data.get("queued"):
            return (f"the machine is on job {data.get('job')} with {data.get('ring_ready')} "
                    f"entries in its ring and {data.get('queued')} queued")
        return None

    def finish(self, job: Job, summary: dict) -> None:
        """The job's end: its report on the bus, where the machine stands, the state after
        it (the machine's latch, a lost process, or IDLE)."""
        self.node.emit_message(job_report(job, summary, self.cfg, self.axis_limits,
                                          self.path_limits, self.trace_pub.put))
        self.node.stats["jobs"] = self.node.stats.get("jobs", 0) + 1
        with self.cv:
            st = job.stepper
            steps = summary.get("steps") if summary else None
            self.here = (np.asarray(st.origin_steps) + np.asarray(steps[:3])) \
                / st.steps_per_mm if steps else st.last_abs / st.steps_per_mm
            if job.jog:
                self.jogger.flags = {}
            job.finished.set()
            if job.jog and job.jog.replan is not None:  # (not applied: the jog ended first)
                job.jog.replan.done.set()
            self.jogger.refilled(job)
            state = summary.get("state", "ok") if summary else "ok"
            if state == "estop":
                self.set_state(ESTOP, summary.get("reason", ""))
            elif state == "fault":
                self.set_state(FAULT, summary.get("reason", ""))
            elif job.lost:
                self.set_state(FAULT, job.lost)
            elif self.state not in (ESTOP, FAULT):
                self.set_state(IDLE, job.error or f"job {job.start.job} done")
            self.cv.notify_all()

    # ---- status ---------------------------------------------------------------------
    def snapshot(self) -> dict:
        """State, feed, and the motion the machine is running now (called with cv held)."""
        job = self.job
        out: dict[str, Any] = {"state": self.state, "reason": self.reason,
                               "feed": self.feed, "optional_stop": self.optional_stop,
                               "spindle_override": self.spindle_override,
                               "rapid_override": self.retimer.rapid_override,
                               "job": job.start.job if job else None,
                               "here": self.here.tolist(), "jog": dict(self.jogger.flags),
                               "homed": list(self.homed)}
        if job is not None:
            done = min(self.tx.consumed, len(job.frame_ends)) - 1
            # a finished job: where it ended (every frame ran), not the last credit's
            period = job.frame_ends[-1] if job.finished.is_set() else job.frame_ends[max(done, 0)]
            row = job.stepper.state_at(period)
            if job.finished.is_set():  # at rest where the machine's steps ended
                row = np.concatenate(([period, job.stepper.tau], self.here, np.zeros(12)))
            out.update(period=int(period), t=period * job.period_s, path_time=float(row[1]),
                       rate=float(job.stepper.clock.at(np.array([period * job.period_s]))[1, 0]),
                       **{n: row[2 + 3 * i:5 + 3 * i].tolist() for i, n in
                          enumerate(("position", "velocity", "acceleration", "jerk", "snap"))})
        return out

    def publish_status(self) -> None:
        next_at = time.monotonic()
        while True:  # on a fixed grid: the rate does not sag with the work per sample
            next_at = max(next_at + 1.0 / STATUS_HZ, time.monotonic() - 1.0 / STATUS_HZ)
            if self.node.stopping.wait(max(0.0, next_at - time.monotonic())):
                return
            with self.cv:
                status = self.status()
            self.status_pub.put(messages.encode(status))

    def status(self) -> Status:
        """The telemetry sample (cv held); before any job: at rest where it stands."""
        job = self.job
        health = {p: self.node.alive(p) for p in keys.PROCESSES if p != "executor"}
        if job is None:
            zero = [0.0, 0.0, 0.0]
            return Status(self.node.machine, None, self.state, 0, 0.0, 0.0,
                          self.here.tolist(), zero, 0, feed=self.feed, health=health,
                          optional_stop=self.optional_stop, homed=list(self.homed),
                          spindle_override=self.spindle_override,
                          rapid_override=self.retimer.rapid_override)
        snap = self.snapshot()
        in_flight = 0 if job.finished.is_set() else max(0, self.tx.sent - self.tx.consumed)
        return Status(
            self.node.machine, job.start.job, self.state, job.line_at(snap["path_time"]),
            snap["path_time"], job.stepper.trajectory.end_time, snap["position"],
            snap["velocity"], job.frames, acceleration=snap["acceleration"],
            jerk=snap["jerk"], snap=snap["snap"], feed=self.feed, rate=snap["rate"],
            frames_in_flight=in_flight, health=health, machine_time=snap["t"],
            duration_final=job.end is not None, optional_stop=self.optional_stop,
            homed=list(self.homed), spindle_override=self.spindle_override,
            rapid_override=self.retimer.rapid_override)
