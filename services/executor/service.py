"""Executor adapter: owns the machine state, evaluates the trajectory every T_s on the
path clock, streams step frames to the machine, publishes status, and reports each job
once the machine acknowledges its end.

Two threads share a job under one condition variable: the receiver (the trajectory
stream) appends pieces and non-motion blocks, staying at most ``LOOKAHEAD`` s of path
time ahead of production so a hold always has the path it ramps along; the producer
evaluates frame after frame up to what is committed, sends them (blocking on the
machine's credits: that paces it in real time), and applies the operator's rate changes
as ramps of the path clock (``motion.timescale``) fitted to the limits.

Operator commands (``cmd/<name>``; ``execution.states`` says which state allows
which): ``start`` (a program loaded with ``start: false``), ``hold`` (decelerate along the
path and stop), ``resume``, ``stop`` (hold, then end the job: the rest of the program is
dropped), ``estop`` (the machine's e-stop: step output stops in the period it arrives),
``reset``, ``feed`` {"override": 0…2}, ``motion`` (position, v, a, j, snap per axis),
``position``, ``time``, ``version``, ``config``, ``states``, ``command_log``,
``position_log``.

Spindle, coolant and dwell blocks (which the blender places at rest) become the
coprocessor's own command entries, in order with the motion: a switch takes no period,
a dwell one entry for all its periods (at feed 100 %; under an override or a hold a
dwell runs in path time, as still entries).  The job report carries the machine's
account and the contour error measured from the encoder batches; the time-aligned trace
goes out on ``executor/trace``."""
from __future__ import annotations

import bisect
import collections
import logging
import threading
import time
from typing import Any, Callable

import numpy as np

from motion.steps import StepOverflow
from motion.timescale import RAMP_LADDER, PathClock, allowed_rate, compose, fit_ramp
from motion.trajectory import TimedMove, Trajectory
from protocol import frames, keys, messages
from protocol.bus import (JobFailed, Node, RequestFailed, StreamBroken, StreamReceiver,
                          StreamSender, decode_json_stream, no_payload, run_stage,
                          software_version)
from protocol.errors import ProtocolError
from protocol.messages import (Action, Cut, Event, FeedOverride, JobReport, JobStart,
                               Reply, Status, StreamEnd, TrajectoryPiece)
from services.codec import move_from_message
from execution import states
from execution.states import AUTO, ESTOP, FAULT, HOLD, IDLE, MANUAL
from services.executor.jogging import JogPath, Jogger, Replan
from execution.measure import measure, trace_frames
from services.executor.encoders import EncoderLog
from execution.stepper import DERIVS, Stepper

log = logging.getLogger("snapcnc")

WINDOW = 64
STATUS_HZ = 50.0
LOOKAHEAD = 2.0  # s of path time the receiver may get ahead of production
MAX_OVERRIDE = 2.0
CAP_EVERY = 0.064  # s: how often the override cap above 100 % is recomputed
HISTORY_ROWS = 2000  # position_log: 2 s of the status history (a row per ms)
STARVE_AHEAD = 0.5  # s of path known ahead of production below which a job holds
STARVE_RESUME = 1.0  # ... and above which it goes on
RESET_WAIT = 3.0  # s a reset waits for the stopped job to end before it is refused
STALL_MEMORY_S = 10.0  # s of this process's stalls a cut's margin remembers
CUT_MARGIN = 0.048  # s of wall time a cut leaves in the machine's ring: the time the
# executor has to fit the ramp and send the first new frame (32 ms ran dry after a 39 ms
# stall on an idle 2-core VM, 24 ms before that)


class Stopped(JobFailed):
    """The operator stopped the job: the rest of its stream is dropped."""


class Job:
    """What the executor keeps of the job it is running."""

    def __init__(self, start: JobStart, node: Node, autostart: bool, feed: float = 1.0
                 ) -> None:
        cfg = node.cfg
        self.start = start
        self.period = cfg.control_period
        self.frame_entries = cfg.frame_entries(start.speed)
        self.stepper = Stepper(np.asarray(start.origin, float),
                               np.array([a.steps_per_mm for a in cfg.axes]), self.period)
        self.pending = np.zeros(0, dtype=frames.ENTRY)
        self.pending_first = 0  # the period the first pending entry runs in
        self.frame_ends: list[int] = [0]  # period after each stream item (item 0: start)
        self.pieces: list[TimedMove] = []  # the program's moves as streamed (a jog's
        # are in ``path``)
        self.actions: list[Action] = []  # non-motion blocks waiting for their path time
        self.done_actions: list[tuple[int, Action]] = []  # (period, action) performed
        self.last_cut: dict | None = None  # the machine's answer to the last cut
        self.cap: tuple[float, float] | None = None  # (valid until t, rate cap)
        self.urgent = False  # the operator's hold or stop: cut what is in flight
        self.cut_next = False  # the operator's resume or feed change: cut, once
        self.starved = False  # holding because the trajectory is late (Executor.starved)
        self.encoders = EncoderLog(start.job)
        self.t0s: list[float] = []
        self.lines: list[int] = []
        self.frames = 0
        self.min_order = 4  # the lowest profile order of the job's moves: what is limited
        self.error: str | None = None
        self.horizon = 0.0  # path time up to which the trajectory is final
        self.end: StreamEnd | None = None
        self.started = autostart
        self.rate_changed = False  # the path clock left τ = t
        self.target = feed  # the rate the operator asked for (hold: 0)
        if feed != 1.0:  # the override set before the job: its clock starts at that rate
            self.stepper.clock = PathClock(min(feed, 1.0))
            self.rate_changed = True
        self.stopping: str | None = None  # why the job ends once the clock stands still
        self.finished = threading.Event()
        self.failed_fit: tuple | None = None
        self.lost: str | None = None  # a process on the motion path that went away
        self.jog = False  # the executor's own jog (services.executor.jogging)
        self.path: JogPath | None = None  # a jog's trajectory as re-planned (to rewind)
        self.replan: Replan | None = None  # a jog's re-plan for the producer to apply
        self.swaps: list[tuple] = []  # a jog's re-plans to swap in at their times
        self.refill: tuple | None = None  # (a jog's re-plan, the period sent up to which
        # it is answered)
        self.closing = False  # the producer reached the end: the job is finishing
        self.linked = False  # the machine took the job's start (the link's handshake
        # ended, or failed): the producer waits for it (a stop before it ended the stream
        # with an item the machine took for the start repeated, and waited forever)

    def line_at(self, t: float) -> int:
        i = bisect.bisect_right(self.t0s, t) - 1
        if i < 0:
            return 0
        move = self.pieces[i].move if i < len(self.pieces) else None
        if hasattr(move, "line_at"):  # a look-ahead part: many lines, one per pulse
            return move.line_at(t - self.t0s[i])
        return self.lines[i]

    def lookahead(self) -> Trajectory:
        """A copy of the trajectory to evaluate ahead of production (it retires moves)."""
        tr = Trajectory(self.stepper.trajectory.base)
        for p in self.stepper.trajectory.active:
            tr.append(p)
        tr.end_time = self.stepper.trajectory.end_time
        return tr

    def program_from(self, tau: float) -> Trajectory:
        """The program's trajectory to evaluate from path time ``tau`` on (a rewind)."""
        tr = Trajectory.from_pieces(np.asarray(self.start.origin, float), self.pieces, tau)
        tr.end_time = self.stepper.trajectory.end_time  # (a dwell may hold it longer)
        return tr

    def produce(self, n: int) -> None:
        """The next ``n`` periods' motion entries, evaluated and queued to be sent."""
        _, steps = self.stepper.produce(n)
        self.pending = np.concatenate((self.pending, frames.motion_entries(steps)))

    def known_until(self) -> float:
        return self.stepper.trajectory.end_time if self.end is not None else self.horizon


RETRY_FRAMES = 4  # frames between two tries of a ramp that did not fit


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
        self.feed = 1.0
        self.job: Job | None = None
        self.here = np.zeros(3)  # where the machine stands after the last job (mm)
        self.axis_limits = np.array([a.limits for a in cfg.axes]).T  # (4, 3)
        self.steps_per_mm = np.array([a.steps_per_mm for a in cfg.axes])
        self.path_limits = np.array(cfg.path_limits)
        self.tx = StreamSender(node, "frames", cfg.frame_window(1.0))
        self.command_log: collections.deque = collections.deque(maxlen=256)
        self.trace_pub = node.declare_publisher(keys.trace(node.machine))
        self.status_pub = node.declare_publisher(keys.status(node.machine, "executor"),
                                                 reliable=False)
        self.jogger = Jogger(self)
        self.rx: StreamReceiver | None = None  # the trajectory stream (start() sets it)

    # ---- state ----------------------------------------------------------------------
    def set_state(self, state: str, reason: str = "") -> None:
        if state != self.state:
            old, self.state, self.reason = self.state, state, reason
            job = self.job.start.job if self.job else None
            text = f"{old.upper()} -> {state.upper()}" + (f": {reason}" if reason else "")
            # (in the process log too: a latch must say why where the operator looks)
            log.log(logging.WARNING if state in (ESTOP, FAULT) else logging.INFO,
                    "executor: %s", text)
            self.node.emit("state", text, job=job,
                           data={"from": old, "to": state, "reason": reason})

    # ---- receiver side --------------------------------------------------------------
    def begin(self, item: JobStart) -> None:
        with self.cv:
            if self.job is not None and self.job.jog and not self.job.finished.is_set():
                raise JobFailed(f"refused: the machine is jogging (job {self.job.start.job},"
                                " state MANUAL): stop the jog, then load the program")
            job = Job(item, self.node, item.autostart, self.feed)
            self.job = job
            if self.state not in (ESTOP, FAULT):  # (latched: the machine refuses the job)
                self.set_state(AUTO if job.started else IDLE, "" if job.started else
                               f"job {item.job} loaded, waiting for start")
        self.tx.window = self.cfg.frame_window(item.speed)
        try:
            self.tx.begin(item)
        finally:  # (failed: the producer's first send says why and ends the job)
            with self.cv:
                job.linked = True
                self.cv.notify_all()

    def begin_jog(self, item: JobStart, prepare: Callable[[Job], None]) -> None:
        """Start a jog job (``prepare`` gives it its motion before the producer sees it)."""
        with self.cv:
            if self.job is not None and not self.job.finished.is_set():
                raise ProtocolError("refused", f"jog: job {self.job.start.job} is running",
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
                job.target = 0.0
                self.cv.notify_all()

    # ---- producer -------------------------------------------------------------------
    def produce_forever(self) -> None:
        while not self.node.stopping.is_set():
            with self.cv:
                job = self.job
                if job is None or job.finished.is_set() or not (job.started and job.linked):
                    self.cv.wait(0.05)
                    continue
            try:
                self.produce_step(job)
            except (StreamBroken, StepOverflow) as exc:
                self.node.report(f"job {job.start.job}: {exc}", job=job.start.job)
                job.error = job.error or str(exc)
                if not self.node.alive("hardware_sim"):
                    job.lost = job.lost or "hardware_sim lost during the job"
                    job.error = job.lost
                self.finish(job, {})
            except Exception as exc:  # a bug fails the job, never the process
                import traceback
                self.node.report(f"job {job.start.job}: internal error {exc!r}\n"
                                 + traceback.format_exc(), job=job.start.job)
                job.error = job.error or f"executor: internal error: {exc!r}"
                self.finish(job, {})

    def produce_step(self, job: Job) -> None:
        """One frame's worth of entries (or less, up to the committed horizon), an action
        whose time has come, or the job's end.  Frames go out as credits allow, never
        blocking: so a command reaches production within a couple of milliseconds."""
        self.send_frames(job, final=False)
        with self.cv:
            st = job.stepper
            self.jogger.refilled(job)
            if job.replan is not None:
                self.jogger.apply(job)
            if job.swaps:
                self.jogger.swap(job)
            self.apply_rate(job)
            if len(job.pending) >= job.frame_entries and job.stopping is None:
                self.cv.wait(0.002)  # a frame waits for its credit
                return
            if job.actions and st.count_until(job.actions[0].t, 1) == 0:
                self.act(job, job.actions.pop(0))  # the path has reached it
                return
            limit = job.actions[0].t if job.actions else job.known_until()
            ended = job.end is not None and not job.actions
            if job.swaps:  # a jog's re-plan: up to its time, then it is swapped in
                limit, ended = job.swaps[0][0], False
            if job.stopping is not None and not job.actions:
                # stopping and no ramp fits the path known: run the known moves out (each
                # ends at rest by itself), never past them
                limit, ended = st.trajectory.end_time, True
            held = st.clock.steady(st.next_period * st.period) == 0.0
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
        self.finish(job, self.tx.finish(job.error, verify=self.machine_done))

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

    def apply_rate(self, job: Job) -> None:
        """Start a ramp to the rate asked for once the last one has run, fitted to the
        limits on the path known ahead (retried every frame until one fits)."""
        st = job.stepper
        clock = st.clock
        now = st.next_period * st.period
        if clock.ramping_until() > now + 1e-12:
            return
        target = 0.0 if self.starved(job) else job.target
        if target > 1.0:
            target = min(target, self.rate_cap(job))
        if target == clock.rate_after():
            return
        # a fit fails where the motion itself uses a limit fully (a ramp adds to it):
        # retried once more path is known, or further along the path (every
        # RETRY_FRAMES frames: a fit costs a frame's worth of evaluations and more)
        attempt = (target, job.known_until(), job.end is not None,
                   st.next_period // (job.frame_entries * RETRY_FRAMES))
        if job.failed_fit == attempt:
            return
        known = job.known_until() + (1e9 if job.end is not None else 0)
        T = self.fit(job, now, target, known, RAMP_LADDER)  # first here: a cut leaves
        # the machine only its margin to wait; the operator's hold, stop, resume and
        # override change are worth it (the link holds half a second), a stop for a lost
        # process (the bus may be struggling) starts after the frames in flight
        if T is not None and ((target == 0.0 and job.urgent) or job.cut_next) \
                and self.cut(job):
            now = st.next_period * st.period  # the ramp starts where the ring ends now
            T = self.fit(job, now, target, known, tuple(r for r in RAMP_LADDER if r >= T))
        job.failed_fit = attempt if T is None else None
        if T is not None:
            job.cut_next = False
            clock.change(now, target, T)
            job.rate_changed = True
            self.node.emit("rate", f"feed rate {clock.rate_after() * 100:.0f} % in "
                           f"{T * 1000:.0f} ms from t={now:.3f} s", job=job.start.job,
                           data={"rate": target, "ramp": T, "t": now,
                                 "cut": job.last_cut})

    def starved(self, job: Job) -> bool:
        """The trajectory is late (a stage before the executor fell behind, or hangs):
        with less than ``STARVE_AHEAD`` s of path known ahead of production the job holds
        on the path (a ramp within the limits, like the operator's hold) instead of
        running the machine dry; it goes on by itself once ``STARVE_RESUME`` s are there
        (or the stream has ended)."""
        st = job.stepper
        running = job.start.speed > 0 and self.tx.consumed > 1  # the machine's clock runs
        # (before, and as fast as possible, a late trajectory cannot run it dry)
        if job.end is not None or job.stopping is not None or not running:
            was, job.starved = job.starved, False
        else:
            ahead = job.horizon - st.tau
            was = job.starved
            job.starved = ahead < (STARVE_RESUME if was else STARVE_AHEAD)
        if job.starved != was:
            self.node.emit("starved" if job.starved else "fed", (
                f"the trajectory is late ({job.horizon - st.tau:.2f} s of path ahead): "
                "holding on the path until it catches up" if job.starved else
                "the trajectory caught up: going on"), job=job.start.job,
                data={"t": st.next_period * st.period, "path_time": st.tau})
        return job.starved

    def fit(self, job: Job, now: float, target: float, known: float,
            ladder: tuple[float, ...]) -> float | None:
        st = job.stepper
        tau0 = float(st.clock.at(np.array([now]))[0, 0])
        return fit_ramp(job.lookahead().evaluate, now, tau0, st.clock.rate_after(), target,
                        st.period, self.axis_limits, self.path_limits, job.min_order,
                        known_until=known, ladder=ladder)

    def cut(self, job: Job) -> bool:
        """A program's cut for the operator's hold, stop, resume or override (called by
        the producer, the only sender, so nothing is being sent meanwhile)."""
        st = job.stepper
        if self.tx.sent <= 1 or job.start.speed <= 0 or job.jog:
            return False  # nothing sent yet; at full speed the link is the pace; a jog
            # cuts for its re-plans only (Jogger.apply)
        reach = self.tx.window * job.frame_entries * st.period  # how far back a cut goes
        if st.clock.ramping_until() > st.next_period * st.period - reach:
            return False  # it could land inside the last ramp: start after it instead
        if self.cut_margin() * job.start.speed > self.cut_room():
            return False  # too busy a computer for what the ring can keep: the change
            # starts after the frames in flight (late, never a machine run dry: a resume
            # cut to 56 ms underran at the next stall under 4 busy processes on 2 cores)
        return self.cut_frames(job, job.program_from) is not None

    def cut_frames(self, job: Job, rebuild: Callable[[float], Trajectory]) -> int | None:
        """Have the machine drop the frames that have not reached its ring and rewind
        production to where the ring ends (``rebuild``: the trajectory from a path time
        on); the period production goes on from, or None if nothing was cut (producer
        only, cv held)."""
        st = job.stepper
        keep = self.cut_keep(job.start.speed)
        try:
            reply = self.node.request("hardware_sim", "cut", Cut(job.start.job,
                                                                 self.tx.sent - 1, keep),
                                      timeout=2.0)
        except (RequestFailed, TimeoutError) as exc:
            self.node.report(f"job {job.start.job}: the machine did not cut: {exc}",
                             level="warning")
            return None
        period = int(reply.data["period"])
        job.last_cut = dict(reply.data, producing=st.next_period)
        if period >= st.next_period - len(job.pending):
            return None  # nothing the machine has not got yet
        st.rewind(period, rebuild)
        job.pending = np.zeros(0, dtype=frames.ENTRY)
        job.pending_first = period
        job.frame_ends = [min(f, period) for f in job.frame_ends]
        redo = [a for p, a in job.done_actions if p >= period]
        job.done_actions = [(p, a) for p, a in job.done_actions if p < period]
        job.actions = redo + job.actions
        return period

    def machine_time(self, job: Job) -> float:
        """Where the machine is, at most (machine time): the end of the frame it runs,
        the oldest not credited yet (cv held)."""
        ends = job.frame_ends
        return ends[min(self.tx.consumed, len(ends) - 1)] * job.period

    def cut_keep(self, speed: float) -> int:
        """Ring entries a cut leaves: ``CUT_MARGIN``, or on a busy computer twice the
        longest stall this process had in the last ``STALL_MEMORY_S``, so the first frame
        after the cut arrives in time (a hold that starts later, never one that runs the
        machine dry); at most 7/8 of the ring (a cut drops the link FIFO whole)."""
        return min(int(self.cut_margin() * speed / self.cfg.control_period),
                   int(self.cut_room() / self.cfg.control_period))

    def cut_margin(self) -> float:
        """The wall time a cut should leave in the ring: ``CUT_MARGIN`` or twice the
        recent longest stall."""
        probe = self.node.probe
        stall = probe.longest_since(STALL_MEMORY_S) / 1e3 if probe else 0.0
        return max(CUT_MARGIN, 2 * stall)

    def cut_room(self) -> float:
        """The most a cut can leave: 7/8 of the ring (it drops the link FIFO whole)."""
        return self.cfg.section("machine")["buffer_entries"] * 7 // 8 * self.cfg.control_period

    def rate_cap(self, job: Job) -> float:
        """The highest constant rate the next ``LOOKAHEAD`` s of path allow (an override
        above 100 %): 1 where that much of the path is not known yet.  Recomputed every
        ``CAP_EVERY`` s of production (the window is 2 s ahead: a phase entering it is
        still ≥ 1 s of machine time away at 200 %)."""
        st = job.stepper
        if job.cap is not None and st.next_period * st.period < job.cap[0]:
            return job.cap[1]
        cap = self._rate_cap(job)
        job.cap = (st.next_period * st.period + CAP_EVERY, cap)
        return cap

    def _rate_cap(self, job: Job) -> float:
        st = job.stepper
        tau = st.tau
        until = tau + LOOKAHEAD
        if job.end is None and job.horizon < until:
            return 1.0
        grid = tau + st.period * np.arange(1, int(LOOKAHEAD / st.period) + 1)
        d = np.zeros((5, grid.size))
        d[0], d[1] = grid, 1.0
        state = compose(job.lookahead().evaluate(grid), d)
        return max(1.0, allowed_rate(state, self.axis_limits, self.path_limits,
                                     job.min_order) * (1 - 1e-9))

    def act(self, job: Job, item: Action) -> None:
        """Non-motion blocks, at rest at ``item.t``: spindle, coolant and dwell become
        command entries, the others events."""
        b = item.block
        st = job.stepper
        job.done_actions.append((st.next_period, item))  # (redone if production rewinds)
        if b.kind == "dwell":
            st.trajectory.hold_until(item.t + b.seconds)
            n = st.periods_until(item.t + b.seconds, limit=job.frame_entries * 64)
            if n and st.clock.steady(st.next_period * st.period) == 1.0:
                job.pending = np.concatenate((job.pending, frames.command_entry(
                    frames.CMD_DWELL, periods=n)))
                st.skip(n)
            return  # otherwise in path time: the held trajectory makes still entries
        if b.kind == "spindle":
            job.pending = np.concatenate((job.pending, frames.command_entry(
                frames.CMD_SPINDLE, on=int(b.on), ccw=int(b.ccw), rpm=float(b.rpm))))
        elif b.kind == "coolant":
            job.pending = np.concatenate((job.pending, frames.command_entry(
                frames.CMD_COOLANT, flood=int(b.flood), mist=int(b.mist))))
        text = b.text if b.kind == "message" else f"{b.kind.replace('_', ' ')} at t={item.t:.3f} s"
        self.node.emit(b.kind, text, job=item.job, line=b.line,
                       data={k: v for k, v in messages.to_obj(b).items()
                             if v is not None and k not in ("type", "v", "job", "seq")})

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

    def finish(self, job: Job, summary: dict) -> None:
        self.report(job, summary)
        with self.cv:
            st = job.stepper
            steps = summary.get("steps") if summary else None
            self.here = (np.asarray(st.origin_steps) + np.asarray(steps[:3])) \
                / st.steps_per_mm if steps else st.last_abs / st.steps_per_mm
            if job.jog:
                self.jogger.flags = {}
            job.finished.set()
            if job.replan is not None:  # (not applied: the jog ended first)
                job.replan.done.set()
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

    def report(self, job: Job, summary: dict) -> None:
        st = job.stepper
        spm = st.steps_per_mm
        own = (st.last_abs - st.origin_steps).tolist()
        summed = [int(s) for s in summary.get("steps", [0, 0, 0])[:3]]
        violations = st.violations(self.axis_limits, self.path_limits, order=job.min_order)
        state = summary.get("state", "ok")
        if summary and state == "ok" and summed != own:
            violations.append(f"machine summed steps {summed} != commanded {own}")
        if summary and state != "ok" and job.error is None:
            job.error = f"machine {state.upper()}: {summary.get('reason', '')}"
        contour = self.measured(job, summary)
        final_steps = [int(o) + s for o, s in zip(st.origin_steps, summed)]
        rep = JobReport(
            job=job.start.job, completed=job.error is None, name=job.start.name,
            profile=job.start.profile, cycle_time=st.trajectory.end_time,
            frames_sent=job.frames, frames_received=int(summary.get("frames", 0)),
            final_steps=final_steps,
            final_position=(np.array(final_steps) / spm).tolist(),
            encoder_counts=summary.get("encoder_counts", {}),
            encoder_position=summary.get("encoder_position", {}),
            max_abs={n: st.max_abs[r].tolist() for r, n in enumerate(DERIVS)},
            axis_limits={n: self.axis_limits[r].tolist() for r, n in enumerate(DERIVS)},
            violations=violations, underruns=int(summary.get("underruns", 0)),
            clock_slips=int(summary.get("clock_slips", 0)),
            limited=list(DERIVS[:job.min_order]),
            machine_state=state, min_fill=summary.get("min_fill"),
            min_margin=summary.get("min_margin"),
            clock_wall=float(summary.get("clock_wall", 0.0)),
            machine_time=int(summary.get("program_periods", 0)) * job.period,
            io=summary.get("io", []),
            illegal_transitions=int(summary.get("illegal_transitions", 0)),
            contour=contour, error=job.error, path_time=st.tau)
        self.node.emit_message(rep)
        self.node.stats["jobs"] = self.node.stats.get("jobs", 0) + 1

    def measured(self, job: Job, summary: dict) -> dict:
        """Contour and tracking errors from the job's encoder batches; the trace published."""
        cfg = self.cfg
        if not summary or not cfg.encoder_axes or job.jog:
            return {}
        samples = job.encoders.wait(int(summary.get("encoder_batches", 0)))
        if samples is None:
            return {"error": "encoder batches missing: no contour measurement"}
        if summary.get("stop_period") is not None:  # the program stopped there
            samples = samples[samples["period"] <= summary["stop_period"]]
            if not len(samples):
                return {}
        if job.rate_changed:  # (measure() compares with X(t), not X(τ(t)))
            why = (f"the job ended early ({job.error})" if job.error else
                   "a hold or a feed override re-timed the path")
            return {"error": f"{why}: no contour measurement"}
        errors = measure(cfg, job.pieces, np.asarray(job.start.origin, float), samples)
        for payload in trace_frames(job.start.job, samples, errors):
            self.trace_pub.put(payload)
        return errors.summary()

    # ---- operator commands ------------------------------------------------------------
    def logged(self, name: str, handler: Callable[[bytes], Reply]) -> Callable[[bytes], Reply]:
        """``handler`` with every call kept in the command log: when, what, the state
        before and after, and the outcome."""
        def run(payload: bytes) -> Reply:
            entry = {"wall": time.time(), "command": name, "state_before": self.state}
            try:
                reply = handler(payload)
                entry["outcome"] = "ok"
                return reply
            except ProtocolError as exc:
                entry["outcome"] = f"{exc.code}: {exc.message}"
                raise
            finally:
                entry["state_after"] = self.state
                self.command_log.append(entry)
        return run

    def position_log(self) -> dict:
        """The motion the machine ran, every ms for the last 2 s of the current or last
        job: period, path time, position."""
        with self.cv:
            job = self.job
            if job is None:
                return {"job": None, "rows": []}
            st = job.stepper
            n = min(st.history_n, HISTORY_ROWS)
            rows = st.history[(st.history_n - n + np.arange(n)) % len(st.history)]
            done = job.frame_ends[max(min(self.tx.consumed, len(job.frame_ends)) - 1, 0)]
            rows = rows[rows[:, 0] <= done]
            return {"job": job.start.job, "columns": ["period", "path_time", "x", "y", "z"],
                    "rows": rows[:, :5].tolist()}

    def command(self, name: str, payload: bytes) -> Reply:
        if name == "feed":
            msg = messages.decode(payload, FeedOverride)
            if not 0.0 <= msg.override <= MAX_OVERRIDE:
                raise ProtocolError("invalid_field", f"feed_override.override must lie in "
                                    f"[0, {MAX_OVERRIDE:g}], got {msg.override!r}",
                                    field="override")
        else:
            no_payload(name, payload)
            msg = None
        with self.cv:
            states.check(name, self.state)
            if not (name == "stop" and self.state == MANUAL):
                self._apply(name, msg)
                self.cv.notify_all()
                return Reply(True, self.snapshot())
        return self.jogger.stop()  # (it plans outside the lock)

    def _apply(self, name: str, msg: FeedOverride | None) -> None:
        """An allowed operator command's effect on the job and the state (cv held)."""
        job = self.job
        if name == "start":
            if job is None or job.finished.is_set() or job.started:
                raise ProtocolError("refused", "start: no program is loaded and waiting "
                                    "(load one with start: false)", state=self.state)
            job.started = True
            self.set_state(AUTO, f"job {job.start.job} started")
        elif name == "hold":
            job.target, job.urgent = 0.0, True
            self.set_state(HOLD, "operator hold")
        elif name == "resume":
            job.target, job.cut_next = self.feed, True
            self.set_state(AUTO, "operator resume")
        elif name == "stop":
            if job is None or job.finished.is_set():
                raise ProtocolError("refused", "stop: no program to stop", state=self.state)
            job.target, job.urgent = 0.0, True
            job.stopping = "stopped by the operator"
            if not job.started:  # never moved: end it where it stands
                job.stepper.clock.freeze(job.stepper.next_period * job.period)
                job.started = True
        elif name == "feed":
            self.feed = msg.override
            if job is not None and self.state == AUTO:
                job.target, job.cut_next = self.feed, True

    def estop(self, payload: bytes) -> Reply:
        no_payload("estop", payload)
        try:
            reply = self.node.request("hardware_sim", "estop", timeout=2.0)
        except (RequestFailed, TimeoutError) as exc:
            raise ProtocolError("refused", f"the machine did not take the e-stop: {exc}",
                                state=self.state) from None
        with self.cv:
            job = self.job
            if job is not None and not job.finished.is_set():
                job.stopping = job.error = job.error or "e-stop"
                job.target = 0.0  # the machine drops whatever still comes: end at once
                job.stepper.clock.freeze(job.stepper.next_period * job.period)
                job.started = job.rate_changed = True
            self.set_state(ESTOP, "e-stop")
            self.cv.notify_all()
            return Reply(True, {**self.snapshot(), "machine": reply.data})

    def reset(self, payload: bytes) -> Reply:
        no_payload("reset", payload)
        with self.cv:
            states.check("reset", self.state)
            job = self.job
        if job is not None and not job.finished.wait(RESET_WAIT):  # (an e-stop's job ends
            # once the machine has said where it stopped: a moment)
            raise ProtocolError("refused", "reset: the job is still ending",
                                state=self.state)
        down = [p for p in keys.PROCESSES if p != "executor" and not self.node.alive(p)]
        if down:
            raise ProtocolError("refused", f"reset: {', '.join(down)} not running (the "
                                "launcher restarts a lost process: reset again once it "
                                "is back)", state=self.state)
        reply = self.node.request("hardware_sim", "reset", timeout=2.0)
        with self.cv:
            self.set_state(IDLE, "reset")
            return Reply(True, {**self.snapshot(), "machine": reply.data})

    def process_lost(self, process: str, text: str) -> None:
        """The launcher says a process on the motion path died (or hung and was killed):
        FAULT with its reason, whatever the state (a job running is stopped on the path
        by :meth:`watch`, which saw its token go); a restarted executor hears of itself."""
        with self.cv:
            if self.state == FAULT and text not in self.reason:
                self.reason = f"{self.reason}; {text}"
                self.node.emit("state", f"FAULT: {self.reason}", data={
                    "from": FAULT, "to": FAULT, "reason": self.reason})
            elif self.state not in (ESTOP, FAULT):
                self.set_state(FAULT, text)
            self.cv.notify_all()

    def adopt_machine_state(self) -> None:
        """At start (perhaps restarted after a crash): the machine's own latch, if any,
        is the executor's state, so nothing runs before a reset, and where it stands is
        where the next program starts."""
        data = self.machine_state()
        if data is None:
            return  # not up yet: a job's start asks it anyway
        with self.cv:
            self.here = np.asarray(data["steps"], float) / self.steps_per_mm
            if data.get("state") in (ESTOP, FAULT):
                self.set_state(data["state"], f"the machine is latched: {data['reason']}")

    def watch(self) -> None:
        """Liveliness of every process on the motion path while a job runs: one that dies
        (its token goes at once) or hangs (at the lease) stops the job — on the path
        within the limits if the machine is there, else at once — and latches FAULT."""
        path = [p for p in keys.PROCESSES if p != "executor"]
        while not self.node.stopping.wait(0.02):
            with self.cv:
                job = self.job
                if job is None or job.finished.is_set() or not job.started:
                    continue
            lost = [p for p in (["hardware_sim"] if job.jog else path)
                    if not self.node.alive(p)]
            if not lost:
                continue
            reason = f"{', '.join(lost)} lost during the job"
            with self.cv:
                if job.finished.is_set() or job.lost:
                    continue
                job.lost = reason
                if job.stopping is None:
                    job.error = job.stopping = reason
                    job.target = 0.0
                if "hardware_sim" in lost:  # nothing to stop on: end now
                    job.stepper.clock.freeze(job.stepper.next_period * job.period)
                self.set_state(FAULT, reason)
                self.cv.notify_all()

    def machine_event(self, kind: str, text: str) -> None:
        """The machine latched a stop by itself (e-stop input, hard limit, underrun, a
        fault): the state follows at once and the job ends where it stands."""
        state = FAULT if kind in ("fault", "underrun", "link_lost") else ESTOP
        with self.cv:
            job = self.job
            if kind in ("underrun", "link_lost") and job is not None:
                text = f"{text}; {self.why_underrun(job)}"
            if job is not None and not job.finished.is_set():
                job.stopping = job.error = job.error or text
                job.target = 0.0
                job.stepper.clock.freeze(job.stepper.next_period * job.period)
                job.started = job.rate_changed = True
            self.set_state(state, text)
            self.cv.notify_all()

    def why_underrun(self, job: Job) -> str:
        """Which stage fell behind when the machine ran dry, and what to do (cv held)."""
        st = job.stepper
        ahead = job.known_until() - st.tau  # s of path the producer could still evaluate
        stall = self.node.probe.longest_since(2.0) if self.node.probe else 0.0
        waiting = self.rx.waiting() if self.rx is not None else 0
        if ahead > job.frame_entries * job.period:
            where = (f"the executor fell behind: it had {ahead:.2f} s of trajectory ready "
                     f"and {self.tx.sent - self.tx.consumed} frames in flight"
                     + (f"; it did not run for {stall:.0f} ms just before" if stall else ""))
        else:
            where = (f"the trajectory ran out: the executor had {max(ahead, 0.0):.3f} s of "
                     f"path ahead and {waiting} trajectory items waiting (the blender or a "
                     "stage before it fell behind)")
        return (f"{where}. On a busy computer: close other work, use --speed max for a dry "
                "run, or set machine.priority = \"realtime\" (docs/realtime.md)")

    def snapshot(self) -> dict:
        """State, feed, and the motion the machine is running now (called with cv held)."""
        job = self.job
        out: dict[str, Any] = {"state": self.state, "reason": self.reason,
                               "feed": self.feed, "job": job.start.job if job else None,
                               "here": self.here.tolist(), "jog": dict(self.jogger.flags)}
        if job is not None:
            done = min(self.tx.consumed, len(job.frame_ends)) - 1
            # a finished job: where it ended (every frame ran), not the last credit's
            period = job.frame_ends[-1] if job.finished.is_set() else job.frame_ends[max(done, 0)]
            row = job.stepper.state_at(period)
            if job.finished.is_set():  # at rest where the machine's steps ended
                row = np.concatenate(([period, job.stepper.tau], self.here, np.zeros(12)))
            out.update(period=int(period), t=period * job.period, path_time=float(row[1]),
                       rate=float(job.stepper.clock.at(np.array([period * job.period]))[1, 0]),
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
                          self.here.tolist(), zero, 0, feed=self.feed, health=health)
        snap = self.snapshot()
        in_flight = 0 if job.finished.is_set() else max(0, self.tx.sent - self.tx.consumed)
        return Status(
            self.node.machine, job.start.job, self.state, job.line_at(snap["path_time"]),
            snap["path_time"], job.stepper.trajectory.end_time, snap["position"],
            snap["velocity"], job.frames, acceleration=snap["acceleration"],
            jerk=snap["jerk"], snap=snap["snap"], feed=self.feed, rate=snap["rate"],
            frames_in_flight=in_flight, health=health, machine_time=snap["t"],
            duration_final=job.end is not None)


def start(node: Node) -> Callable[[], None]:
    cfg = node.cfg
    ex = Executor(node)
    rx = StreamReceiver(node, "trajectory", WINDOW,
                        decode_json_stream(JobStart, TrajectoryPiece, Action, StreamEnd))
    ex.rx = rx

    def on_encoders(sample) -> None:
        job = ex.job
        if job is None:
            return
        try:
            job.encoders.add(frames.decode(sample.payload.to_bytes(),
                                           len(cfg.encoder_axes)))
        except ProtocolError as exc:
            node.report(f"bad encoder batch: {exc.message}", level="warning")

    node.subscribe(keys.encoders(node.machine), on_encoders)

    def handle(item) -> dict | None:
        if isinstance(item, JobStart):
            ex.begin(item)
        elif isinstance(item, TrajectoryPiece):
            ex.add_piece(item)
        elif isinstance(item, Action):
            ex.add_action(item)
        elif isinstance(item, StreamEnd):
            return ex.end(item)
        return None

    for name in ("start", "hold", "resume", "stop", "feed"):
        node.on_command(name, ex.logged(name, lambda payload, name=name:
                                        ex.command(name, payload)))
    node.on_command("jog", ex.logged("jog", ex.jogger.command))
    node.on_command("estop", ex.logged("estop", ex.estop))
    node.on_command("reset", ex.logged("reset", ex.reset))
    node.on_command("command_log", lambda p: no_payload("command_log", p) or Reply(
        True, {"entries": list(ex.command_log)}))
    node.on_command("position_log", lambda p: no_payload("position_log", p) or Reply(
        True, ex.position_log()))
    node.on_command("motion", lambda p: no_payload("motion", p) or Reply(True, _locked(ex)))
    node.on_command("position", lambda p: no_payload("position", p) or Reply(
        True, {k: v for k, v in _locked(ex).items() if k in ("position", "period", "t", "here")}))
    node.on_command("time", lambda p: no_payload("time", p) or Reply(
        True, {"wall": time.time(), "monotonic": time.monotonic(),
               **{k: v for k, v in _locked(ex).items() if k in ("t", "path_time", "period")}}))
    node.on_command("version", lambda p: no_payload("version", p) or Reply(
        True, {"software": software_version(), "protocol": messages.VERSION}))
    node.on_command("config", lambda p: no_payload("config", p) or Reply(True, cfg.public()))
    node.on_command("states", lambda p: no_payload("states", p) or Reply(
        True, {"states": list(states.STATES), "commands": states.table()}))
    def events_of(process: str, handle: Callable[[Event], None]) -> None:
        """Subscribe ``handle`` to ``process``'s events; a bad one is reported, dropped."""
        def on_event(sample) -> None:
            try:
                ev = messages.decode(sample.payload.to_bytes())
            except ProtocolError as exc:
                node.report(f"bad {process} event: {exc.message}", level="warning")
                return
            if isinstance(ev, Event):
                handle(ev)
        node.subscribe(keys.events(node.machine, process), on_event)

    def confirmed(kind: str) -> bool:
        """A latch or a reset the machine itself confirms (its state, asked): anyone on
        the bus can publish on its events key, so an event alone changes nothing."""
        data = ex.machine_state()
        if data is None:
            return True  # it cannot contradict (a latch is the safe side anyway)
        actual = data["state"]
        if (kind == "reset") == (actual == "ok"):
            return True
        node.report(f"a machine event {kind!r} that the machine does not confirm (it is "
                    f"{actual}): ignored", level="warning")
        return False

    def on_machine_event(ev: Event) -> None:
        kind = ev.kind
        if kind not in ("estop", "hard_limit", "fault", "underrun", "link_lost", "reset") or \
                not confirmed(kind):
            return
        if kind != "reset":
            ex.machine_event(kind, ev.message)
        else:
            with ex.cv:
                if ex.state in (ESTOP, FAULT):
                    ex.set_state(IDLE, "the machine was reset")

    events_of("hardware_sim", on_machine_event)

    def on_launcher_event(ev: Event) -> None:
        data = ev.data or {}
        if data.get("process") not in keys.PROCESSES:
            return  # the recorder: never the machine's business
        if ev.kind == "process_lost" or (ev.kind == "process_restarted"
                                         and data["process"] == "executor"):
            ex.process_lost(data["process"], ev.message)

    events_of(keys.LAUNCHER, on_launcher_event)

    def loop() -> None:
        ex.adopt_machine_state()
        threading.Thread(target=ex.publish_status, daemon=True).start()
        threading.Thread(target=ex.produce_forever, daemon=True).start()
        threading.Thread(target=ex.watch, daemon=True).start()
        run_stage(node, rx, handle, (StreamBroken, StepOverflow, JobFailed), ex.failed)

    return loop


def _locked(ex: Executor) -> dict:
    with ex.cv:
        return ex.snapshot()


