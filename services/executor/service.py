"""Executor adapter: evaluates the trajectory every T_s, streams step frames to the
machine, publishes status, and reports each job once the machine acknowledges its end."""
from __future__ import annotations

import bisect
import threading
from typing import Callable

import numpy as np

from motion.steps import StepOverflow
from motion.trajectory import TimedMove
from protocol import frames, keys, messages
from protocol.bus import Node, StreamBroken, StreamReceiver, StreamSender, decode_json_stream, run_stage
from protocol.messages import Action, JobReport, JobStart, Status, StreamEnd, TrajectoryPiece
from services.codec import move_from_message
from services.executor.stepper import DERIVS, Stepper

WINDOW = 64
STATUS_HZ = 10.0


class Job:
    """What the executor keeps of the job it is running."""

    def __init__(self, start: JobStart, node: Node) -> None:
        cfg = node.cfg
        self.start = start
        self.period = cfg.control_period
        self.frame_entries = cfg.frame_entries(start.speed)
        self.stepper = Stepper(np.asarray(start.origin, float),
                               np.array([a.steps_per_mm for a in cfg.axes]), self.period)
        self.pending = np.zeros(0, dtype=frames.ENTRY)
        self.pending_first = 0
        self.frame_ends: list[int] = [0]  # period after each stream item (item 0: start)
        self.t0s: list[float] = []
        self.lines: list[int] = []
        self.frames = 0
        self.min_order = 4  # the lowest profile order of the job's moves: what is limited
        self.error: str | None = None

    def line_at(self, t: float) -> int:
        i = bisect.bisect_right(self.t0s, t) - 1
        return self.lines[i] if i >= 0 else 0


def start(node: Node) -> Callable[[], None]:
    cfg = node.cfg
    rx = StreamReceiver(node, "trajectory", WINDOW,
                        decode_json_stream(JobStart, TrajectoryPiece, Action, StreamEnd))
    tx = StreamSender(node, "frames", cfg.frame_window(1.0))
    status_pub = node.declare_publisher(keys.status(node.machine, "executor"), reliable=False)
    axis_limits = np.array([a.limits for a in cfg.axes]).T  # (4, 3)
    path_limits = np.array(cfg.path_limits)
    current: dict[str, Job | None] = {"job": None}

    def send_frames(job: Job, final: bool) -> None:
        """Send every full frame of pending entries (and the rest when ``final``)."""
        fe = job.frame_entries
        n_full = len(job.pending) // fe
        cut = len(job.pending) if final else n_full * fe
        for lo in range(0, cut, fe):
            chunk = job.pending[lo:lo + fe]
            first = job.pending_first + lo
            tx.send(lambda seq: frames.encode(frames.KIND_STEPS, job.start.job, seq, first,
                                              chunk))
            job.frame_ends.append(first + len(chunk))
            job.frames += 1
        job.pending = job.pending[cut:]
        job.pending_first += cut

    def produce(job: Job, count: int, final: bool = False) -> None:
        """Evaluate ``count`` more entries in chunks and send them as frames fill (all of
        them when ``final``)."""
        while True:
            n = min(count, max(4096, job.frame_entries))
            first, steps = job.stepper.produce(n)
            if not len(job.pending):
                job.pending_first = first
            job.pending = np.concatenate((job.pending, frames.motion_entries(steps)))
            count -= n
            send_frames(job, final and count == 0)
            if count == 0:
                return

    def report(job: Job, summary: dict) -> None:
        st = job.stepper
        spm = st.steps_per_mm
        own = (st.last_abs - st.origin_steps).tolist()
        summed = [int(s) for s in summary.get("steps", [0, 0, 0])[:3]]
        violations = st.violations(axis_limits, path_limits, order=job.min_order)
        if summary and summed != own:
            violations.append(f"machine summed steps {summed} != commanded {own}")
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
            axis_limits={n: axis_limits[r].tolist() for r, n in enumerate(DERIVS)},
            violations=violations, underruns=int(summary.get("underruns", 0)),
            late=float(summary.get("late", 0.0)), clock_slips=int(summary.get("clock_slips", 0)),
            limited=list(DERIVS[:job.min_order]),
            error=job.error)
        node.emit_message(rep)
        node.stats["jobs"] = node.stats.get("jobs", 0) + 1

    def handle(item) -> dict | None:
        job = current["job"]
        if isinstance(item, JobStart):
            job = current["job"] = Job(item, node)
            tx.window = cfg.frame_window(item.speed)
            tx.begin(item)
        elif isinstance(item, TrajectoryPiece):
            move = move_from_message(item.move)
            job.min_order = min(job.min_order, item.move.order)
            job.stepper.add(TimedMove(item.t0, move, item.move.line))
            job.t0s.append(item.t0)
            job.lines.append(item.move.line)
            produce(job, job.stepper.periods_until(item.committed))
        elif isinstance(item, Action):
            act(job, item)
        elif isinstance(item, StreamEnd):
            produce(job, job.stepper.remaining(), final=True)
            job.error = item.error
            report(job, tx.finish(item.error))
        return None

    def act(job: Job, item: Action) -> None:
        """Non-motion blocks: a dwell holds the position on the clock; the others are
        announced as events (spindle, coolant and pause reach the machine in later issues)."""
        b = item.block
        if b.kind == "dwell":
            job.stepper.trajectory.hold_until(item.t + b.seconds)
            produce(job, job.stepper.periods_until(item.t + b.seconds))
            return
        text = b.text if b.kind == "message" else f"{b.kind.replace('_', ' ')} at t={item.t:.3f} s"
        node.emit(b.kind, text, job=item.job, line=b.line,
                  data={k: v for k, v in messages.to_obj(b).items()
                        if v is not None and k not in ("type", "v", "job", "seq")})

    def failed(item, exc: Exception) -> None:
        job = current["job"]
        if job is not None and job.start.job == item.job:
            job.error = str(exc)
            report(job, {})

    def publish_status() -> None:
        while not node.stopping.wait(1.0 / STATUS_HZ):
            job = current["job"]
            if job is None:
                continue
            done = min(tx.consumed, len(job.frame_ends)) - 1
            t = job.frame_ends[max(done, 0)] * job.period
            st = job.stepper
            status_pub.put(messages.encode(Status(
                node.machine, job.start.job, "running" if tx.ack is None else "idle",
                job.line_at(t), t, st.trajectory.end_time, st.position.tolist(),
                st.velocity.tolist(), job.frames)))

    def loop() -> None:
        threading.Thread(target=publish_status, daemon=True).start()
        run_stage(node, rx, handle, (StreamBroken, StepOverflow), failed)

    return loop
