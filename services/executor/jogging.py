"""The executor's ``jog`` command: MANUAL motion on the same path clock, frames and
limits as a program (the motion math is :mod:`motion.jog`).

A jog from rest is a job of the executor's own (id ``protocol.messages.JOG_JOBS`` + n,
from where the machine stands) whose trajectory is one line; it ends, and the state returns to IDLE,
when the motion is at rest with no continuous jog held.  A jog runs with the whole link
in flight, as a program does (half a second: a busy computer's stalls do not run the
machine dry; with two frames beyond the ring, 96 ms, about half the jogs of
``examples/scripts/jog.py`` underran with 4 busy processes on 2 cores).

A jog command during a jog re-plans, outside the lock (the producer goes on meanwhile),
from a time a little ahead of the machine: where the machine is at most, plus what a cut
leaves in its ring and twice the last re-plan's duration (once more of that on each
retry: the duration measured by the one that came too late).  The
producer, the only sender, applies it (:meth:`Jogger.apply`): it has the machine cut
its ring and link, rewinds production to where the ring now ends, makes the motion as
it was up to the re-plan's time and the new one from there.  If the machine had passed
that time, the jog is planned again from later.  The trajectory is kept as re-planned
(:class:`JogPath`), so production can be rewound to any period of it.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from typing import Callable, Protocol

import numpy as np

from motion.jog import AXES, JogLimits, clip_to_travel, redirect, travel_end
from motion.moves import plan_line
from motion.profiles import Limits
from motion.trajectory import TimedMove, Trajectory
from execution import states
from protocol import messages
from protocol.config import MachineConfig
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import Jog, JobStart, Reply, StreamEnd
from services.executor.job import Job
from services.executor.jogpath import JogPath, JogState, Replan

log = logging.getLogger("snapcnc")

PLAN_GUARD = 0.02  # s: a re-plan starts this far past the machine, beyond the cut's
# margin and twice the last re-plan's duration of its kind (once more on each retry: a
# doubling on each made a re-plan under load start seconds ahead, the jog held that long)
PLAN_S = {"stop": 0.05, "target": 0.3}  # s: a re-plan's duration before one is measured
# (a stop took 8-16 ms, a new target 40-175 ms here, idle)
ATTEMPTS = 8
APPLY_WAIT_S = 5.0  # the producer applies a re-plan within a frame; past this, refused


def _kind(target: np.ndarray | None) -> str:
    return "stop" if target is None else "target"


class JogHost(Protocol):
    """What jogging needs of the executor: its state and job under ``cv``, where the
    machine stands, a jog job's start, and the state's snapshot for the reply."""
    cfg: MachineConfig
    cv: threading.Condition
    state: str
    job: Job | None
    here: np.ndarray

    def begin_jog(self, item: JobStart, prepare: Callable[[Job], None]) -> None: ...

    def snapshot(self) -> dict: ...


class JogCuts(Protocol):
    """What jogging needs of the path clock's cuts (:class:`services.executor.retime.Retimer`)."""

    def cut_frames(self, job: Job, rebuild: Callable[[float], Trajectory]) -> int | None: ...

    def machine_time(self, job: Job) -> float: ...

    def cut_keep(self, speed: float) -> int: ...


class Jogger:
    """Continuous-jog flags and the jog jobs of one executor."""

    def __init__(self, ex: JogHost, cuts: JogCuts) -> None:
        self.ex = ex
        self.cuts = cuts
        cfg = ex.cfg
        axes = [Limits(*a.limits) for a in cfg.axes]
        self.homed_travel = [(a.travel_min, a.travel_max) for a in cfg.axes]
        over = cfg.section("plant")["switch_overtravel"]
        # an axis not homed yet: its coordinates are the counter's since switch-on, so it
        # may be anywhere within the span between its limit switches either way
        self.unhomed_travel = [(-(hi - lo + 2 * over), hi - lo + 2 * over)
                               for lo, hi in self.homed_travel]
        self.soft_limits = cfg.soft_travel() is not None
        self.travel, self.soft = self.homed_travel, cfg.soft_travel()
        self.lim = JogLimits(cfg.data["machine"]["profile"], Limits(*cfg.path_limits), axes,
                             cfg.control_period, self.soft)
        self.default_speed = float(cfg.data["machine"]["jog_velocity"])
        self.flags: dict[str, int] = {}  # continuous jogs held: axis -> +1 / -1
        self.count = 0
        self.plan_s = dict(PLAN_S)  # how long the last re-plan of each kind took
        self.lock = threading.Lock()

    def set_homed(self, homed: list[bool]) -> None:
        """The travel each axis keeps (cv held): its own once homed, else the span its
        limit switches allow (no soft limit before homing: LinuxCNC's rule)."""
        self.travel = [h if ok else u for h, u, ok in
                       zip(self.homed_travel, self.unhomed_travel, homed)]
        self.soft = self.travel if self.soft_limits else None
        self.lim = dataclasses.replace(self.lim, travel=self.soft)

    # ---- the command ----------------------------------------------------------------
    def command(self, payload: bytes) -> Reply:
        msg = messages.decode(payload, Jog)
        speed = self._check(msg)
        with self.lock:  # one jog command at a time (jog and stop are two queryables)
            return self._command(msg, speed)

    def internal(self, msg: Jog) -> Reply:
        """A jog of the executor's own (homing: in state HOMING, which refuses the
        operator's jogs)."""
        speed = self._check(msg)
        with self.lock:
            return self._command(msg, speed, internal=True)

    def stop(self, internal: bool = False) -> Reply:
        """``stop`` in MANUAL (or HOMING): every jog brought to rest along its path."""
        with self.lock:
            return self._command(None, self.lim.path.v, internal)

    def _command(self, msg: Jog | None, speed: float, internal: bool = False) -> Reply:
        """Start a jog from rest, or re-plan the one under way (``msg`` None: to rest)."""
        ex = self.ex
        for attempt in range(ATTEMPTS):
            with ex.cv:
                if not (internal and ex.state == states.HOMING):
                    states.check("jog", ex.state)
                job = ex.job
                active = job is not None and not job.finished.is_set()
                if active and not job.jog:
                    raise ProtocolError(ErrorCode.REFUSED, f"jog: program job {job.start.job} is "
                                        "loaded; stop it before jogging", state=ex.state)
                if not active:
                    begin = self._from_rest(msg, speed)
                elif not job.closing:
                    plan = self._snapshot(job, msg, attempt)
            if not active:
                if isinstance(begin, Reply):
                    return begin  # nothing to move
                start, prepare, target, flags = begin
                ex.begin_jog(start, prepare)
                with ex.cv:
                    self.flags = flags
                    return Reply(True, self._reply(target, 0.0))
            if job.closing:  # the jog is ending at rest: the next one starts from there
                job.finished.wait(2.0)
                continue
            t, here, pieces, target, flags = plan
            began = time.monotonic()
            new = redirect(pieces, here, t, target, speed, self.lim)
            self.plan_s[_kind(target)] = time.monotonic() - began
            if new is None:  # no stop fits from t (a limit fully used there): from later
                continue
            replan = Replan(t, here, new)
            with ex.cv:
                if job.finished.is_set() or job.closing:
                    continue
                job.jog.replan = replan
                ex.cv.notify_all()
            if not replan.done.wait(APPLY_WAIT_S):
                with ex.cv:
                    if job.jog.replan is replan:
                        job.jog.replan = None
                break
            if replan.applied:
                with ex.cv:
                    self.flags = flags
                    return Reply(True, self._reply(target, t))
        if active and not job.closing and plan[3] is None:
            return self._halt(job)  # a stop is never refused
        raise ProtocolError(ErrorCode.REFUSED, "jog: the executor is too busy to re-plan the jog "
                            "(the machine kept passing the re-plan time)", state=ex.state)

    def _halt(self, job: Job) -> Reply:
        """A stop whose re-plan kept coming late (a very busy computer): the jog's path
        clock ramps to rest instead, as a program's hold does (after the frames in flight:
        a jog is not cut), and the jog ends there — never a stop refused while the axis
        runs on to the end of its travel."""
        ex = self.ex
        with ex.cv:
            if not job.finished.is_set():
                job.rate.target, job.rate.urgent = 0.0, True
                job.stopping = job.stopping or ("jog stopped on its path (its re-plan came "
                                                "late: a busy computer)")
                ex.cv.notify_all()
            self.flags = {}
            log.warning("executor: a jog's stop re-plan came late %d times: the path clock "
                        "brings it to rest", ATTEMPTS)
            return Reply(True, self._reply(None, 0.0))

    # ---- the producer's side ------------------------------------------------------------
    def apply(self, job: Job) -> None:
        """Take the jog's pending re-plan (the producer, cv held): to swap in at its time
        (:meth:`swap`) if production has not reached it, else after a cut of the
        machine's ring and link back to a period before it, production rewound there
        (the re-plans since swapped in again at their times).  Until its time the motion
        is as it was: a re-plan evaluated before its time put a jump into one period."""
        jog, st = job.jog, job.stepper
        r, jog.replan = jog.replan, None
        period = None
        try:
            if st.next_period * st.period_s > r.t - st.period_s:
                period = self.cuts.cut_frames(job, jog.path.trajectory_from)
                if period is not None:
                    t = period * st.period_s
                    jog.swaps = jog.path.after(t, math.inf if t > r.t - st.period_s else r.t)
                if period is None or period * st.period_s > r.t - st.period_s:
                    log.info("executor: jog re-plan at t=%.3f s came late (the ring ends at "
                             "%s): planned again from later", r.t, period)
                    return  # the machine had passed r.t: planned again from later
            jog.swaps = [v for v in jog.swaps if v[0] < r.t] + [(r.t, r.here, r.pieces)]
            jog.path.add(r.t, r.here, r.pieces)
            r.applied = True
        finally:
            if period is None:
                r.done.set()
            else:  # answered once the ring's worth is sent again: the next re-plan's
                # planning (the interpreter lock) must not slow this refill (a 69 ms
                # stall ran the 48 ms left by the cut dry)
                jog.refill = (r, period + self.ex.cfg.section("machine")["buffer_entries"])

    @staticmethod
    def refilled(job: Job) -> None:
        """Answer the re-plan whose cut is refilled (cv held; also when the job ends)."""
        jog = job.jog
        if jog and jog.refill is not None and (job.pending_first >= jog.refill[1]
                                               or job.finished.is_set()):
            jog.refill[0].done.set()
            jog.refill = None

    @staticmethod
    def swap(job: Job) -> None:
        """Swap in the re-plans whose time production has reached (cv held): it produces
        up to the first one's time (``Producer.produce_step``), never past it."""
        st = job.stepper
        while job.jog.swaps and st.count_until(job.jog.swaps[0][0], 1) == 0:
            t0, here, pieces = job.jog.swaps.pop(0)
            st.trajectory.replace(t0, here, pieces)

    # ---- where a jog goes -----------------------------------------------------------
    def _check(self, msg: Jog) -> float:
        """The jog's speed, once its fields fit its mode (else the field's error)."""
        vmax = self.lim.path.v
        speed = min(self.default_speed, vmax) if msg.speed is None else msg.speed
        if not (isinstance(speed, (int, float)) and 0 < speed <= vmax):
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"jog.speed must lie in (0, {vmax:g}] "
                                f"mm/s, got {msg.speed!r}", field="speed")
        if msg.mode in ("continuous", "increment") and msg.axis is None:
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"jog.axis is required for a {msg.mode} "
                                "jog (x, y or z)", field="axis")
        if msg.mode == "continuous" and msg.direction not in (-1, 0, 1):
            raise ProtocolError(ErrorCode.INVALID_FIELD,
                                "jog.direction must be +1, -1 or 0 (stop), "
                                f"got {msg.direction!r}", field="direction")
        if msg.mode == "increment" and (msg.distance == 0 or not math.isfinite(msg.distance)):
            raise ProtocolError(ErrorCode.INVALID_FIELD,
                                "jog.distance must be a non-zero number of "
                                f"mm, got {msg.distance!r}", field="distance")
        if msg.mode == "to" and msg.target is None:
            raise ProtocolError(ErrorCode.INVALID_FIELD, "jog.target is required for a jog to a "
                                "point", field="target")
        return float(speed)

    def _target(self, msg: Jog | None, here: np.ndarray, going: np.ndarray
                ) -> tuple[np.ndarray | None, dict[str, int]]:
        """Where the jog goes now (None: to rest) and the continuous flags after it."""
        if msg is None:  # stop
            return None, {}
        if msg.mode == "continuous":
            flags = {k: v for k, v in self.flags.items() if k != msg.axis}
            if msg.direction:
                flags[msg.axis] = msg.direction
            d = np.array([flags.get(a, 0) for a in AXES], dtype=float)
            return (travel_end(here, d, self.soft or self.travel) if d.any() else None), flags
        if msg.mode == "increment":
            target = going.copy()
            target[AXES.index(msg.axis)] += msg.distance
            return clip_to_travel(target, self.soft)[0], {}
        target = np.asarray(msg.target, dtype=float)
        if self.soft is not None:
            _, clipped = clip_to_travel(target, self.soft)
            if clipped:
                raise ProtocolError(ErrorCode.REFUSED, f"jog: target {target.tolist()} is outside "
                                    f"the travel on {clipped}", state=self.ex.state,
                                    field="target")
        return target, {}

    # ---- planning -----------------------------------------------------------------------
    def _from_rest(self, msg: Jog | None, speed: float):
        """A jog job from where the machine stands (lock held): its start, what prepares
        it and the target; or the reply when there is nothing to move."""
        here = self.ex.here.copy()
        target, flags = self._target(msg, here, here)
        if target is None or np.linalg.norm(target - here) < 1e-9:
            self.flags = {}
            return Reply(True, self._reply(target, 0.0, moved=False))
        self.count += 1
        start = JobStart(messages.JOG_JOBS + self.count, 0, "jog", str(self.lim.order), 1.0,
                         here.tolist())
        line = plan_line(here, target, self.lim.order, self.lim.path, self.lim.axes, speed)

        def prepare(job: Job) -> None:
            job.end = StreamEnd(start.job, 0, 0)
            first = TimedMove(0.0, line)
            job.stepper.add(first)
            job.jog = JogState(JogPath(here, first))

        return start, prepare, target, flags

    def _snapshot(self, job: Job, msg: Jog | None, attempt: int):
        """What a re-plan starts from (lock held): its time (a re-plan's duration more on
        each ``attempt``), the position then, the moves under way, the new target and
        flags."""
        # (where it goes decides the time to plan it; from the motion now, close enough)
        t_m = self.cuts.machine_time(job)
        now = job.jog.path.trajectory_from(t_m)
        ahead = self._target(msg, now.position_at(t_m),
                             now.position_at(max(t_m, now.end_time)))[0]
        guard = self.cuts.cut_keep(job.start.speed) * job.period_s + PLAN_GUARD \
            + (2 + attempt) * self.plan_s[_kind(ahead)]
        t = max(t_m + guard, job.jog.path.last_time + attempt * PLAN_GUARD)
        traj = job.jog.path.trajectory_from(t)
        here = traj.position_at(t)
        going = traj.position_at(max(t, traj.end_time))
        target, flags = self._target(msg, here, going)
        return t, here, list(traj.active), target, flags

    def _reply(self, target: np.ndarray | None, t: float, moved: bool = True) -> dict:
        ex = self.ex
        return {**ex.snapshot(), "target": None if target is None else target.tolist(),
                "replanned_at": t, "moving": moved, "held": dict(self.flags)}

