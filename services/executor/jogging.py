"""The executor's ``jog`` command: MANUAL motion on the same path clock, frames and
limits as a program (the motion math is :mod:`motion.jog`).

A jog from rest is a job of the executor's own (id ``JOG_BASE`` + n, from where the
machine stands) whose trajectory is one line; it ends, and the state returns to IDLE,
when the motion is at rest with no continuous jog held.  A jog command during a jog
re-plans from ``PLAN_GUARD`` s of path time past what has been produced (twice that on
each retry), outside the lock (the producer goes on meanwhile), and replaces the trajectory from there if
production has not reached that time yet (else it plans again from later).  What the
machine does differently starts once the frames in flight have run: a jog runs with
``JOG_LINK_FRAMES`` link frames beyond the ring (≈ 100 ms at real time), so a jog
change reaches the machine ≈ 130 ms after the command (``benchmarks.control``).
"""
from __future__ import annotations

import math
import threading
from typing import TYPE_CHECKING

import numpy as np

from motion.jog import AXES, JogLimits, clip_to_travel, redirect, travel_end
from motion.moves import plan_line
from motion.profiles import Limits
from motion.trajectory import TimedMove
from protocol import messages
from protocol.errors import ProtocolError
from protocol.messages import Jog, JobStart, Reply, StreamEnd
from services.executor import control

if TYPE_CHECKING:
    from services.executor.service import Executor, Job

JOG_BASE = messages.JOG_JOBS  # the executor's jog job ids start here
PLAN_GUARD = 0.03  # s: a re-plan starts this far past production (the time to plan it;
# doubled on each retry when production got there first)
JOG_LINK_FRAMES = 2  # frames in flight beyond the ring while jogging: the reaction time
ATTEMPTS = 8


class Jogger:
    """Continuous-jog flags and the jog jobs of one executor."""

    def __init__(self, ex: "Executor") -> None:
        self.ex = ex
        cfg = ex.cfg
        axes = [Limits(*a.limits) for a in cfg.axes]
        self.travel = [(a.travel_min, a.travel_max) for a in cfg.axes]
        self.soft = cfg.soft_travel()
        self.lim = JogLimits(cfg.data["machine"]["profile"], Limits(*cfg.path_limits), axes,
                             cfg.control_period, self.soft)
        self.default_speed = float(cfg.data["machine"]["jog_velocity"])
        self.flags: dict[str, int] = {}  # continuous jogs held: axis -> +1 / -1
        self.count = 0
        self.lock = threading.Lock()

    # ---- the command ----------------------------------------------------------------
    def command(self, payload: bytes) -> Reply:
        msg = messages.decode(payload, Jog)
        speed = self._check(msg)
        with self.lock:  # one jog command at a time (jog and stop are two queryables)
            return self._command(msg, speed)

    def stop(self) -> Reply:
        """``stop`` in MANUAL: every jog brought to rest along its path."""
        with self.lock:
            return self._command(None, self.lim.path.v)

    def _command(self, msg: Jog | None, speed: float) -> Reply:
        """Start a jog from rest, or re-plan the one under way (``msg`` None: to rest)."""
        ex = self.ex
        for attempt in range(ATTEMPTS):
            with ex.cv:
                control.check("jog", ex.state)
                job = ex.job
                active = job is not None and not job.finished.is_set()
                if active and not job.jog:
                    raise ProtocolError("refused", f"jog: program job {job.start.job} is "
                                        "loaded; stop it before jogging", state=ex.state)
                if not active:
                    begin = self._from_rest(msg, speed)
                elif not job.closing:
                    plan = self._snapshot(job, msg, PLAN_GUARD * 2 ** attempt)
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
            new = redirect(pieces, here, t, target, speed, self.lim)
            with ex.cv:
                st = job.stepper
                if job.finished.is_set() or job.closing or \
                        st.next_period * st.period > t - st.period:
                    continue  # production got there first: plan again from later
                # the periods up to t come from the motion as it was (the new plan holds
                # from t on: evaluated before, it put a jump of up to 1 mm into one period)
                n = st.periods_until(t)
                if n:
                    job.produce(n)
                st.trajectory.replace(t, here, new)
                self.flags = flags
                ex.cv.notify_all()
                return Reply(True, self._reply(target, t))
        raise ProtocolError("refused", "jog: the executor is too busy to re-plan the jog "
                            "(production kept passing the re-plan time)", state=ex.state)

    # ---- where a jog goes -----------------------------------------------------------
    def _check(self, msg: Jog) -> float:
        """The jog's speed, once its fields fit its mode (else the field's error)."""
        vmax = self.lim.path.v
        speed = min(self.default_speed, vmax) if msg.speed is None else msg.speed
        if not (isinstance(speed, (int, float)) and 0 < speed <= vmax):
            raise ProtocolError("invalid_field", f"jog.speed must lie in (0, {vmax:g}] "
                                f"mm/s, got {msg.speed!r}", field="speed")
        if msg.mode in ("continuous", "increment") and msg.axis is None:
            raise ProtocolError("invalid_field", f"jog.axis is required for a {msg.mode} "
                                "jog (x, y or z)", field="axis")
        if msg.mode == "continuous" and msg.direction not in (-1, 0, 1):
            raise ProtocolError("invalid_field", "jog.direction must be +1, -1 or 0 (stop), "
                                f"got {msg.direction!r}", field="direction")
        if msg.mode == "increment" and (msg.distance == 0 or not math.isfinite(msg.distance)):
            raise ProtocolError("invalid_field", "jog.distance must be a non-zero number of "
                                f"mm, got {msg.distance!r}", field="distance")
        if msg.mode == "to" and msg.target is None:
            raise ProtocolError("invalid_field", "jog.target is required for a jog to a "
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
                raise ProtocolError("refused", f"jog: target {target.tolist()} is outside "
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
        start = JobStart(JOG_BASE + self.count, 0, "jog", str(self.lim.order), 1.0,
                         here.tolist())
        line = plan_line(here, target, self.lim.order, self.lim.path, self.lim.axes, speed)

        def prepare(job: "Job") -> None:
            job.jog = True
            job.end = StreamEnd(start.job, 0, 0)
            job.stepper.add(TimedMove(0.0, line))

        return start, prepare, target, flags

    def _snapshot(self, job: "Job", msg: Jog | None, guard: float):
        """What a re-plan starts from (lock held): its time, the position then, the moves
        under way, the new target and flags."""
        st = job.stepper
        t = st.next_period * st.period + guard
        traj = st.trajectory
        here = traj.position_at(t)
        going = traj.position_at(max(t, traj.end_time))
        target, flags = self._target(msg, here, going)
        return t, here, list(traj.active), target, flags

    def _reply(self, target: np.ndarray | None, t: float, moved: bool = True) -> dict:
        ex = self.ex
        return {**ex.snapshot(), "target": None if target is None else target.tolist(),
                "replanned_at": t, "moving": moved, "held": dict(self.flags)}

