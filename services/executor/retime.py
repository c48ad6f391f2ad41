"""Re-timing the path: the operator's rate changes (hold, resume, feed override, a stop)
and a starved trajectory as ramps of the path clock (``motion.timescale``) fitted to the
limits on the path known ahead, and the cuts through the link that let such a ramp start
soon instead of after the half second of frames in flight.

Called by the producer only (the one sender: nothing is sent while a cut rewinds), with
the executor's ``cv`` held; the jogs' re-plans cut through the same calls."""
from __future__ import annotations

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
STALL_MEMORY_S = 10.0  # s of this process's stalls a cut's margin remembers
CUT_MARGIN = 0.048  # s of wall time a cut leaves in the machine's ring: the time the
# executor has to fit the ramp and send the first new frame (32 ms ran dry after a 39 ms
# stall on an idle 2-core VM, 24 ms before that)
RETRY_FRAMES = 4  # frames between two tries of a ramp that did not fit


class Retimer:
    """The path clock's ramps and the link's cuts of one executor."""

    def __init__(self, node: Node, tx: StreamSender, axis_limits: np.ndarray,
                 path_limits: np.ndarray) -> None:
        self.node, self.cfg, self.tx = node, node.cfg, tx
        self.axis_limits, self.path_limits = axis_limits, path_limits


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

    # ---- cuts ---------------------------------------------------------------------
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

    # ---- the override above 100 % ------------------------------------------------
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
