"""Re-timing the path: the operator's rate changes (hold, resume, feed override, a stop)
and a starved trajectory as ramps of the path clock (``motion.timescale``) fitted to the
limits on the path known ahead, and the cuts through the link that let such a ramp start
soon instead of after the half second of frames in flight.

Called by the producer only (the one sender: nothing is sent while a cut rewinds), with
the executor's ``cv`` held; the jogs' re-plans cut through the same calls."""
from __future__ import annotations

import bisect
import time
from typing import Callable

import numpy as np

from motion.timescale import RAMP_LADDER, allowed_rate, compose, fit_ramp
from motion.trajectory import Trajectory
from protocol import frames
from protocol.bus import Node, RequestFailed, StreamSender
from protocol.messages import Cut
from services.executor.job import Job

LOOKAHEAD = 2.0  # s of path time the receiver may get ahead of production
CAP_EVERY = 0.064  # s: how often the override cap above 100 % is recomputed
STARVE_AHEAD = 0.5  # s of path known ahead of production below which a job holds
STARVE_RESUME = 1.0  # ... and above which it goes on
START_WAIT_S = 2.0  # s of wall time a job's start waits at most for its trajectory
STALL_MEMORY_S = 10.0  # s of this process's stalls a cut's margin remembers
CUT_MARGIN = 0.048  # s of wall time a cut leaves in the machine's ring: the time the
# executor has to fit the ramp and send the first new frame (32 ms ran dry after a 39 ms
# stall on an idle 2-core VM, 24 ms before that)
RETRY_FRAMES = 4  # frames between two tries of a ramp that did not fit, at least
RETRY_COST = 4.0  # ... and at least this many times the failed try's own time
RAPID_LEAD = 0.2  # s of path time before a rapid's line its rapid override is asked for
REST_CHANGE_S = 0.4  # s ahead in which a change that fits no ramp is made at a rest
LONG_RAMP_S = 1.0  # a slow-down ramp longer than this is taken only once a quarter of
# its length has gone by in tries: where only a long one fits (the path uses a limit
# fully there: the end of an acceleration), a short one fits a little later (a hold at
# the end of a move's acceleration took a 4.2 s ramp and the program ended before the
# machine stood still; 16 ms later a 0.45 s one fitted)


class Retimer:
    """The path clock's ramps and the link's cuts of one executor."""

    def __init__(self, node: Node, tx: StreamSender, axis_limits: np.ndarray,
                 path_limits: np.ndarray) -> None:
        self.node, self.cfg, self.tx = node, node.cfg, tx
        self.axis_limits, self.path_limits = axis_limits, path_limits
        self.rapid_override = 1.0  # the operator's, 0 … 1: on the rapids' lines

    def target(self, job: Job) -> float:
        """The rate asked for where production is: the operator's (hold 0, resume and
        the feed override), on a rapid's line times the rapid override (there the feed
        override only slows, never speeds: min(feed, 1) × rapid, as a machinist expects
        of a rapid already at the machine's speed) — from ``RAPID_LEAD`` s of path before
        the rapid's line (its ramp down done as it starts; the ramp back up after it)."""
        target = job.rate.target
        if self.rapid_override == 1.0 or target == 0.0 or not job.rapid_lines:
            return target
        tau = job.stepper.tau
        if job.line_at(tau) in job.rapid_lines or \
                job.line_at(tau + RAPID_LEAD) in job.rapid_lines:
            return min(target, 1.0) * self.rapid_override
        return target

    def apply_rate(self, job: Job) -> None:
        """Start a ramp to the rate asked for once the last one has run, fitted to the
        limits on the path known ahead (retried every frame until one fits)."""
        st = job.stepper
        clock = st.clock
        now = st.next_period * st.period_s
        if clock.ramping_until() > now + 1e-12:
            return
        target = 0.0 if self.starved(job) else self.target(job)
        if target > 1.0:
            target = min(target, self.rate_cap(job))
        if target == clock.rate_after():
            return
        if st.next_period == 0 and target > 0.0:  # nothing made yet: the job starts at
            # rest, where the clock's rate may change at once (every derivative is 0)
            self.announce(job, clock.change(0.0, target, 0.0))
            job.rate_changed = True
            return
        # a fit fails where the motion itself uses a limit fully (a ramp adds to it):
        # retried once more path is known, or further along the path: every
        # RETRY_FRAMES frames, or four times the failed try's cost later (where nothing
        # fits, a try over the whole ladder cost 40 ms: tried every 64 ms, the producer
        # fell behind and the machine ran dry)
        what = (target, job.known_until(), job.end is not None)
        if job.rate.failed_fit == what and now < job.rate.retry_at:
            return
        began = time.perf_counter()
        known = job.known_until() + (1e9 if job.end is not None else 0)
        ladder = self.patient_ladder(job, now, target, clock.rate_after())
        start, T = now, None
        # the operator's hold, stop, resume and override change cut through the frames in
        # flight (the link holds half a second); a stop for a lost process (the bus may
        # be struggling) and a starved hold start after them
        if ((target == 0.0 and job.rate.urgent) or job.rate.cut_next) and self.may_cut(job):
            cut, start, T = self.cut_and_fit(job, target, known, ladder)
            if cut:
                job.rate.urgent = job.rate.cut_next = False  # one cut a change: the rest without
        if T is None:
            start = st.next_period * st.period_s
            T = self.fit(job, start, target, known, ladder)
            if target == 0.0:
                rest = self.next_rest(job, start, start + (LONG_RAMP_S if T is None else T))
                if rest is not None:
                    start, T = rest, 0.0
            elif T is None:  # no ramp fits (the path uses a limit fully): at once where
                # the path itself comes to rest soon, if it does (every derivative 0 there)
                rest = self.next_rest(job, start, start + REST_CHANGE_S)
                if rest is not None:
                    start, T = rest, 0.0
        job.rate.failed_fit = what if T is None else None
        if T is None:
            cost = time.perf_counter() - began
            job.rate.retry_at = st.next_period * st.period_s + max(
                RETRY_FRAMES * job.frame_entries * st.period_s,
                RETRY_COST * cost * max(job.start.speed, 1.0))
        else:
            job.rate.cut_next = False
            job.rate.slowing_since = None
            seg = clock.change(start, target, T)
            job.rate_changed = True
            self.announce(job, seg)

    def announce(self, job: Job, seg, why: str = "") -> None:
        """Say a change of the path clock (``seg``, its new segment) as a ``rate`` event:
        how a recording rebuilds the clock."""
        self.node.emit("rate", f"feed rate {seg.r1 * 100:.0f} % in {seg.T * 1000:.0f} ms from "
                       f"t={seg.t0:.3f} s" + (f" ({why})" if why else ""), job=job.start.job,
                       data={"rate": seg.r1, "ramp": seg.T, "t": seg.t0,
                             "cut": job.rate.last_cut, "rewound_to": job.rate.rewound_to,
                             "segment": [seg.t0, seg.tau0, seg.r0, seg.r1, seg.T]})
        job.rate.rewound_to = None

    def cut_and_fit(self, job: Job, target: float, known: float,
                    ladder: tuple[float, ...]) -> tuple[bool, float, float | None]:
        """A cut and the ramp after it: (cut made, the ramp's start, its duration or
        None).  The ramp is fitted first where the cut will leave production (about
        the machine's time plus the cut's margin: no hurry, the frames in flight are
        still there); no cut where none fits there.  After the cut, a few rungs from
        where the ring really ends (the machine waits on the margin meanwhile: a re-fit
        over the whole ladder cost tens of ms); else from where it fitted, which
        production reaches again."""
        st = job.stepper
        ahead = self.machine_time(job) + self.cut_keep(job.start.speed) * st.period_s
        T = self.fit(job, ahead, target, known, ladder, rewound=True)
        rest = None if target != 0.0 else \
            self.next_rest(job, ahead, ahead + (LONG_RAMP_S if T is None else T))
        if rest is not None:
            ahead, T = rest, 0.0
        if T is None or self.cut_frames(job, job.program_from) is None:
            return False, 0.0, None
        now = st.next_period * st.period_s
        if T > 0:
            sooner = self.fit(job, now, target, known,
                              tuple(r for r in ladder if T <= r <= 2 * T))
            if sooner is not None:
                return True, now, sooner
        return (True, ahead, T) if ahead >= now else (True, now, None)

    def next_rest(self, job: Job, t0: float, t1: float) -> float | None:
        """The first instant in [``t0``, ``t1``] (machine time) where the path itself is at
        rest (a move's end where the next starts from rest: v and every derivative below
        the profile's top one zero), at the steady rate from ``t0``; None if there is
        none.  A hold there stops the clock at once: the motion is the path's own stop
        (a hold in the deceleration into a reversal waited for a ramp after it, 1.3-1.7 s
        to stand still)."""
        st = job.stepper
        rate = st.clock.steady(t0)
        if not rate:
            return None
        tau0 = float(st.clock.at(np.array([t0]))[0, 0])
        tau1 = tau0 + (t1 - t0) * rate
        lo = max(0, bisect.bisect_left(job.t0s, tau0) - 64)  # (moves overlap by few)
        hi = bisect.bisect_right(job.t0s, tau1)
        # only where the motion is final: a part that ends past the committed horizon
        # is at rest there only until the next part, which overlaps it, arrives
        tau1 = min(tau1, job.known_until())
        ends = sorted({p.t1 for p in job.pieces[lo:hi] if tau0 <= p.t1 <= tau1})
        if not ends:
            return None
        d = job.program_from(tau0).evaluate(np.array(ends))[1:job.min_order]
        tol = 1e-9 * np.maximum(self.path_limits[:job.min_order - 1], 1.0)[:, None, None]
        still = np.all(np.abs(d) <= tol, axis=(0, 1))
        if not still.any():
            return None
        return t0 + (ends[int(np.argmax(still))] - tau0) / rate

    @staticmethod
    def patient_ladder(job: Job, now: float, target: float, rate: float
                       ) -> tuple[float, ...]:
        """The ramp durations a change to ``target`` may take now: any to speed up (the
        machine moves on meanwhile); to slow down, none longer than ``LONG_RAMP_S`` or
        four times the tries so far (``job.rate.slowing_since``: the first try's time)."""
        if target >= rate:
            return RAMP_LADDER
        if job.rate.slowing_since is None or job.rate.slowing_since[0] != target:
            job.rate.slowing_since = (target, now)
        longest = max(LONG_RAMP_S, 4 * (now - job.rate.slowing_since[1]))
        return tuple(r for r in RAMP_LADDER if r <= longest)

    def may_start(self, job: Job) -> bool:
        """Whether a program's motion may start: once the trajectory known reaches
        ``STARVE_RESUME`` s past what the link holds (at most ``LOOKAHEAD``, where the
        receiver waits; production fills the link at once:
        started sooner, the job would hold on the path at once for a late trajectory, a
        stop in the middle of the cut — every run of a 720-chord circle did, 0.5 s in),
        or the stream has ended, a non-motion block waits (the motion up to it is final
        and ends at rest), the job is stopping, or ``START_WAIT_S`` s have passed (then
        the starved hold guards).  Real time only: as fast as possible cannot run dry."""
        st = job.stepper
        if job.under_way or job.jog or job.start.speed <= 0:
            return True
        now = time.monotonic()
        if job.waiting_since is None:
            job.waiting_since = now
        in_flight = self.tx.window * job.frame_entries * st.period_s
        job.under_way = (job.end is not None or bool(job.actions) or job.stopping is not None
                         or job.horizon - st.tau >= min(in_flight + STARVE_RESUME, LOOKAHEAD)
                         or now - job.waiting_since >= START_WAIT_S)
        if job.under_way:
            self.node.emit("under_way", f"motion starts with {job.known_until():.2f} s of "
                           f"path known, {now - job.waiting_since:.2f} s after the start",
                           job=job.start.job, data={"known": job.known_until(),
                                                    "waited": now - job.waiting_since})
        return job.under_way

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
            was, job.rate.starved = job.rate.starved, False
        else:
            ahead = job.horizon - st.tau
            was = job.rate.starved
            job.rate.starved = ahead < (STARVE_RESUME if was else STARVE_AHEAD)
        if job.rate.starved != was:
            self.node.emit("starved" if job.rate.starved else "fed", (
                f"the trajectory is late ({job.horizon - st.tau:.2f} s of path ahead): "
                "holding on the path until it catches up" if job.rate.starved else
                "the trajectory caught up: going on"), job=job.start.job,
                data={"t": st.next_period * st.period_s, "path_time": st.tau})
        return job.rate.starved

    def fit(self, job: Job, now: float, target: float, known: float,
            ladder: tuple[float, ...], rewound: bool = False) -> float | None:
        """The shortest ramp on ``ladder`` from ``now`` that keeps the limits (None: none);
        ``rewound``: ``now`` may lie before production (the program's trajectory from
        there)."""
        st = job.stepper
        tau0 = float(st.clock.at(np.array([now]))[0, 0])
        path = job.program_from(tau0) if rewound else job.lookahead()
        return fit_ramp(path.evaluate, now, tau0, st.clock.rate_after(), target,
                        st.period_s, self.axis_limits, self.path_limits, job.min_order,
                        known_until=known, ladder=ladder)

    # ---- cuts ---------------------------------------------------------------------
    def may_cut(self, job: Job) -> bool:
        """Whether a program's cut for the operator's hold, stop, resume or override may
        be made now (by the producer, the only sender: nothing is sent meanwhile)."""
        st = job.stepper
        if self.tx.sent <= 1 or job.start.speed <= 0 or job.jog:
            return False  # nothing sent yet; at full speed the link is the pace; a jog
            # cuts for its re-plans only (Jogger.apply)
        reach = self.tx.window * job.frame_entries * st.period_s  # how far back a cut goes
        if st.clock.ramping_until() > st.next_period * st.period_s - reach:
            return False  # it could land inside the last ramp: start after it instead
        if self.cut_margin() > self.cut_room(job.start.speed):
            return False  # too busy a computer for a cut to gain much: the change starts
            # after the frames in flight (late, never a machine run dry: a resume cut to
            # 56 ms underran at the next stall under 4 busy processes on 2 cores)
        return True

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
        job.rate.last_cut = dict(reply.data, producing=st.next_period)
        if period >= st.next_period - len(job.pending):
            return None  # nothing the machine has not got yet
        st.rewind(period, rebuild)
        job.rate.rewound_to = period * st.period_s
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
        return ends[min(self.tx.consumed, len(ends) - 1)] * job.period_s

    def cut_keep(self, speed: float) -> int:
        """Entries a cut leaves the machine (its ring's, then its link FIFO's): the wall
        time of :meth:`cut_margin`, so the first frame after the cut arrives in time (a
        hold that starts later, never one that runs the machine dry), at most
        :meth:`cut_room`."""
        seconds = min(self.cut_margin(), self.cut_room(speed))
        return int(seconds * max(speed, 1e-9) / self.cfg.control_period)

    def cut_margin(self) -> float:
        """The wall time a cut should leave: ``CUT_MARGIN`` or twice the longest stall
        this process had in the last ``STALL_MEMORY_S`` (20-50 ms every few seconds on an
        idle 2-core VM, 50-117 ms under load)."""
        probe = self.node.probe
        stall = probe.longest_since(STALL_MEMORY_S) / 1e3 if probe else 0.0
        return max(CUT_MARGIN, 2 * stall)

    def cut_room(self, speed: float) -> float:
        """The most a cut leaves, in wall time: half the frames in flight (a cut that
        keeps more gains little over none)."""
        cfg = self.cfg
        entries = cfg.frame_window(speed) * cfg.frame_entries(speed)
        return entries * cfg.control_period / max(speed, 1e-9) / 2

    # ---- the override above 100 % ------------------------------------------------
    def rate_cap(self, job: Job) -> float:
        """The highest constant rate the next ``LOOKAHEAD`` s of path allow (an override
        above 100 %): 1 where that much of the path is not known yet.  Recomputed every
        ``CAP_EVERY`` s of production (the window is 2 s ahead: a phase entering it is
        still ≥ 1 s of machine time away at 200 %)."""
        st = job.stepper
        if job.rate.cap is not None and st.next_period * st.period_s < job.rate.cap[0]:
            return job.rate.cap[1]
        cap = self._rate_cap(job)
        job.rate.cap = (st.next_period * st.period_s + CAP_EVERY, cap)
        return cap

    def _rate_cap(self, job: Job) -> float:
        st = job.stepper
        tau = st.tau
        until = tau + LOOKAHEAD
        if job.end is None and job.horizon < until:
            return 1.0
        grid = tau + st.period_s * np.arange(1, int(LOOKAHEAD / st.period_s) + 1)
        d = np.zeros((5, grid.size))
        d[0], d[1] = grid, 1.0
        state = compose(job.lookahead().evaluate(grid), d)
        return max(1.0, allowed_rate(state, self.axis_limits, self.path_limits,
                                     job.min_order) * (1 - 1e-9))
