"""What the executor keeps of the job it runs: the stream's items as they came, the
stepper that evaluates them on the path clock, the frames sent, and the job's lifecycle
flags (set by the receiver, the producer, the operator's commands and the watch, all
under the executor's ``cv``)."""
from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass

import numpy as np

from execution.stepper import Stepper
from motion.timescale import PathClock
from motion.trajectory import TimedMove, Trajectory, line_at
from protocol import frames
from protocol.bus import JobFailed, Node
from protocol.messages import Action, JobStart, StreamEnd
from services.executor.encoders import EncoderLog
from services.executor.jogpath import JogState


class Stopped(JobFailed):
    """The operator stopped the job: the rest of its stream is dropped."""


@dataclass
class RateRequest:
    """What is asked of a job's path clock (by the operator, or by a trajectory that comes
    late), and how fitting its ramp goes (:class:`services.executor.retime.Retimer`)."""
    target: float = 1.0  # the rate the operator asked for (hold: 0)
    urgent: bool = False  # the operator's hold or stop: cut what is in flight
    cut_next: bool = False  # the operator's resume or feed change: cut, once
    starved: bool = False  # holding because the trajectory is late (Retimer.starved)
    cap: tuple[float, float] | None = None  # (valid until t, the rate cap above 100 %)
    failed_fit: tuple | None = None  # what a ramp failed to fit for (until ``retry_at``)
    retry_at: float = 0.0  # when to try again (production time)
    slowing_since: tuple[float, float] | None = None  # (target, t): the first try of a
    # slow-down ramp not started yet (Retimer.patient_ladder)
    last_cut: dict | None = None  # the machine's answer to the last cut
    rewound_to: float | None = None  # machine time production was rewound to since the
    # last ramp (a cut): the clock forgot its segments after it (said in the rate event)


class Job:
    """What the executor keeps of the job it is running."""

    def __init__(self, start: JobStart, node: Node, autostart: bool, feed: float = 1.0
                 ) -> None:
        cfg = node.cfg
        self.start = start
        self.period_s = cfg.control_period
        self.frame_entries = cfg.frame_entries(start.speed)
        self.stepper = Stepper(np.asarray(start.origin, float),
                               np.array([a.steps_per_mm for a in cfg.axes]), self.period_s)
        self.pending = np.zeros(0, dtype=frames.ENTRY)
        self.pending_first = 0  # the period the first pending entry runs in
        self.frame_ends: list[int] = [0]  # period after each stream item (item 0: start)
        self.pieces: list[TimedMove] = []  # the program's moves as streamed (a jog's
        # are in ``jog.path``)
        self.actions: list[Action] = []  # non-motion blocks waiting for their path time
        self.spindle = None  # the last spindle block performed (the override scales it)
        self.rapid_lines: set[int] = set()  # lines that are rapids (the rapid override's)
        self.done_actions: list[tuple[int, Action]] = []  # (period, action) performed
        self.encoders = EncoderLog(start.job)
        self.t0s: list[float] = []
        self.lines: list[int] = []
        self.frames = 0
        self.min_order = 4  # the lowest profile order of the job's moves: what is limited
        self.error: str | None = None
        self.horizon = 0.0  # path time up to which the trajectory is final
        self.end: StreamEnd | None = None
        self.started = autostart
        self.rate = RateRequest(feed)
        self.rate_changed = False  # the path clock left τ = t
        if feed != 1.0:  # the override set before the job: its clock starts at that rate
            self.stepper.clock = PathClock(min(feed, 1.0))
            self.rate_changed = True
        self.stopping: str | None = None  # why the job ends once the clock stands still
        self.finished = threading.Event()
        self.lost: str | None = None  # a process on the motion path that went away
        self.jog: JogState | None = None  # a jog of the executor's own (jogging.py)
        self.closing = False  # the producer reached the end: the job is finishing
        self.waiting_since: float | None = None  # wall time the start began to wait for
        # the trajectory; ``under_way``: the motion has started (Retimer.may_start)
        self.under_way = False
        self.linked = False  # the machine took the job's start (the link's handshake
        # ended, or failed): the producer waits for it (a stop before it ended the stream
        # with an item the machine took for the start repeated, and waited forever)

    def end_at_once(self, reason: str) -> None:
        """End the job where it stands, its first error kept (cv held): the machine
        drops whatever still comes (latched), so nothing ramps down on the path."""
        self.stopping = self.error = self.error or reason
        self.rate.target = 0.0
        self.stepper.clock.freeze(self.stepper.next_period * self.period_s)
        self.started = self.rate_changed = True

    def line_at(self, t: float) -> int:
        i = bisect.bisect_right(self.t0s, t) - 1
        if 0 <= i < len(self.pieces):
            return line_at(self.pieces, self.t0s, t)
        return self.lines[i] if i >= 0 else 0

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
