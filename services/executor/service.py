"""Executor adapter: evaluates the trajectory every T_s, streams step frames to the
machine, publishes status, and reports each job once the machine acknowledges its end.

Spindle, coolant and dwell blocks (which the blender places at rest) become the
coprocessor's own command entries, in order with the motion: a switch takes no period, a
dwell one entry for all its periods.  The job report carries the machine's account
(state, fault, relays, minimum buffer fill) and the contour error measured from the
encoder batches (services.executor.measure); the time-aligned trace goes out on
``executor/trace``."""
from __future__ import annotations

import bisect
import threading
from typing import Callable

import numpy as np

from motion.steps import StepOverflow
from motion.trajectory import TimedMove
from protocol import frames, keys, messages
from protocol.errors import ProtocolError
from protocol.bus import Node, StreamBroken, StreamReceiver, StreamSender, decode_json_stream, run_stage
from protocol.messages import Action, JobReport, JobStart, Status, StreamEnd, TrajectoryPiece
from services.codec import move_from_message
from services.executor.measure import EncoderLog, measure, trace_frames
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
        self.pending_first = 0  # the period the first pending entry runs in
        self.frame_ends: list[int] = [0]  # period after each stream item (item 0: start)
        self.pieces: list[TimedMove] = []
        self.encoders = EncoderLog(start.job)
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
    trace_pub = node.declare_publisher(keys.trace(node.machine))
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
            first = job.pending_first
            tx.send(lambda seq: frames.encode(frames.KIND_STEPS, job.start.job, seq, first,
                                              chunk))
            job.pending_first += int(frames.ticks(chunk).sum())
            job.frame_ends.append(job.pending_first)
            job.frames += 1
        job.pending = job.pending[cut:]

    def append(job: Job, entries: np.ndarray) -> None:
        job.pending = np.concatenate((job.pending, entries))

    def produce(job: Job, count: int, final: bool = False) -> None:
        """Evaluate ``count`` more entries in chunks and send them as frames fill (all of
        them when ``final``)."""
        while True:
            n = min(count, max(4096, job.frame_entries))
            _, steps = job.stepper.produce(n)
            append(job, frames.motion_entries(steps))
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
        state = summary.get("state", "ok")
        if summary and state == "ok" and summed != own:
            violations.append(f"machine summed steps {summed} != commanded {own}")
        if summary and state != "ok" and job.error is None:
            job.error = f"machine {state.upper()}: {summary.get('reason', '')}"
        contour = measured(job, summary)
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
            clock_slips=int(summary.get("clock_slips", 0)),
            limited=list(DERIVS[:job.min_order]),
            machine_state=state, min_fill=summary.get("min_fill"),
            clock_wall=float(summary.get("clock_wall", 0.0)),
            machine_time=int(summary.get("program_periods", 0)) * job.period,
            io=summary.get("io", []),
            illegal_transitions=int(summary.get("illegal_transitions", 0)),
            contour=contour, error=job.error)
        node.emit_message(rep)
        node.stats["jobs"] = node.stats.get("jobs", 0) + 1

    def measured(job: Job, summary: dict) -> dict:
        """Contour and tracking errors from the job's encoder batches; the trace published."""
        if not summary or not cfg.encoder_axes:
            return {}
        samples = job.encoders.wait(int(summary.get("encoder_batches", 0)))
        if samples is None:
            return {"error": "encoder batches missing: no contour measurement"}
        if summary.get("stop_period") is not None:  # the program stopped there
            samples = samples[samples["period"] <= summary["stop_period"]]
            if not len(samples):
                return {}
        errors = measure(cfg, job.pieces, np.asarray(job.start.origin, float), samples)
        for payload in trace_frames(job.start.job, samples, errors):
            trace_pub.put(payload)
        return errors.summary()

    def on_encoders(sample) -> None:
        job = current["job"]
        if job is None:
            return
        try:
            job.encoders.add(frames.decode(sample.payload.to_bytes(),
                                           len(cfg.encoder_axes)))
        except ProtocolError as exc:
            node.report(f"bad encoder batch: {exc.message}", level="warning")

    def handle(item) -> dict | None:
        job = current["job"]
        if isinstance(item, JobStart):
            job = current["job"] = Job(item, node)
            tx.window = cfg.frame_window(item.speed)
            tx.begin(item)
        elif isinstance(item, TrajectoryPiece):
            move = move_from_message(item.move)
            job.min_order = min(job.min_order, item.move.order)
            piece = TimedMove(item.t0, move, item.move.line)
            job.stepper.add(piece)
            job.pieces.append(piece)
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
        """Non-motion blocks, at rest at ``item.t``: what comes before runs first; spindle,
        coolant and dwell become command entries, the others events."""
        b = item.block
        produce(job, job.stepper.periods_until(item.t))
        if b.kind == "dwell":
            job.stepper.trajectory.hold_until(item.t + b.seconds)
            n = job.stepper.periods_until(item.t + b.seconds)
            if n:
                append(job, frames.command_entry(frames.CMD_DWELL, periods=n))
                job.stepper.skip(n)
            return
        if b.kind == "spindle":
            append(job, frames.command_entry(frames.CMD_SPINDLE, on=int(b.on),
                                             ccw=int(b.ccw), rpm=float(b.rpm)))
        elif b.kind == "coolant":
            append(job, frames.command_entry(frames.CMD_COOLANT, flood=int(b.flood),
                                             mist=int(b.mist)))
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

    node.subscribe(keys.encoders(node.machine), on_encoders)

    def loop() -> None:
        threading.Thread(target=publish_status, daemon=True).start()
        run_stage(node, rx, handle, (StreamBroken, StepOverflow), failed)

    return loop
