"""The report of a recording: what the job did, recomputed from the recorded bus.

Nothing is taken on trust from the live job report but its violations and outcome: the
trajectory is rebuilt from the recorded ``piece`` and ``action`` messages with the
executor's own codec, and the path clock from the executor's ``rate`` events (each
carries the clock segment it added, and how far a cut rewound the clock before it), so
the motion the machine was sent is evaluated exactly — x(τ(t)) composed as the executor
composes it — at every control period the machine ran (its end-of-job account says how
many; up to where it stopped if it did): per-axis maxima of |v|, |a|, |j|, |snap|, and
at 1 kHz the speed and the acceleration spectra.  The contour measurement is recomputed
from the recorded encoder batches with the executor's own code (execution.measure), by
the executor's own rule of when there is none.  A job that ended early is reported as
such: its outcome, the line and the time it stopped, and only the path it ran.  So a
report equals the live run's summary to rounding, and a difference would show a
recording that lost something.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from execution.measure import measure, no_contour
from motion.profiles import DERIVATIVES
from motion.spectrum import amplitude_spectrum, threshold_frequency
from motion.timescale import PathClock, Segment, compose
from motion.trajectory import TimedMove, Trajectory, line_at
from protocol.config import AXIS_NAMES, MachineConfig
from protocol.messages import JobReport, JobStart
from services.codec import move_from_message
from snapcnc.job import ended
from protocol.recording import Recorded, frames_of, messages_of, read

SPECTRUM_RATE, SPECTRUM_THRESHOLD = 1000.0, 0.05  # Hz, mm/s² (thesis Fig. 6)
CHUNK = 65536  # periods evaluated at once


@dataclass
class JobAnalysis:
    job: int
    live: JobReport
    start: JobStart | None
    pieces: list[TimedMove] = field(default_factory=list)
    clock: PathClock = field(default_factory=PathClock)
    rate_changed: bool = False
    outcome: str = "completed"
    cycle_time: float = 0.0  # path time: the program's, or where it ended
    path_time: float = 0.0  # path time reached
    machine_time: float = 0.0  # s of periods the machine ran
    line: int = 0  # the program line at the end
    path_length: float = 0.0  # mm run
    maxima: np.ndarray | None = None  # (4, 3)
    t: np.ndarray | None = None  # 1 kHz machine times
    states: np.ndarray | None = None  # (5, 3, N) at 1 kHz
    errors: object = None  # motion.contour.ContourErrors
    contour_error: str | None = None  # why there is no contour measurement
    spectrum: dict = field(default_factory=dict)
    feeds: list[tuple[float, float]] = field(default_factory=list)  # (length, feed cap)
    # of each planned move, in order


def machine_config(meta: dict) -> MachineConfig:
    mc = meta.get("machine_config")
    if not mc:
        raise ValueError("the recording has no machine_config metadata")
    return MachineConfig(json.loads(mc["data"]), mc.get("source", "<recording>"))


def recorded_clock(rates: list[dict]) -> PathClock:
    """The executor's path clock from its ``rate`` events, in order: a rewind forgets the
    segments after it, then each event's segment is added as the executor added it."""
    clock = PathClock()
    for d in rates:
        if d.get("rewound_to") is not None:
            clock.truncate(float(d["rewound_to"]))
        clock.segments.append(Segment(*(float(v) for v in d["segment"])))
    return clock


def outcome_of(live: JobReport) -> str:
    """The live outcome (recordings before it was sent: completed or failed)."""
    if live.outcome:
        return live.outcome
    return "completed" if live.completed and not live.violations else "failed"


class Executed:
    """The motion the machine was sent: the trajectory on the path clock, evaluated at
    machine times (derivatives composed as the executor composes them)."""

    def __init__(self, a: JobAnalysis, planned_end: float) -> None:
        self.origin = np.asarray(a.start.origin if a.start else (0, 0, 0), float)
        self.pieces, self.end, self.clock = a.pieces, planned_end, a.clock

    def trajectory(self) -> Trajectory:
        """A new one: a trajectory is evaluated forward (finished moves fold away)."""
        traj = Trajectory(self.origin)
        for p in self.pieces:
            traj.append(p)
        traj.hold_until(self.end)
        return traj

    def at(self, t: np.ndarray, traj: Trajectory | None = None, chunk: int = 8192
           ) -> np.ndarray:
        """The state (5, 3, N) at increasing machine times ``t``; pass one ``traj`` to
        successive calls that go on forward from each other."""
        traj = traj or self.trajectory()
        out = np.zeros((5, 3, len(t)))
        for lo in range(0, len(t), chunk):
            d = self.clock.at(t[lo:lo + chunk])
            out[:, :, lo:lo + chunk] = compose(traj.evaluate(d[0]), d)
        return out


def _machine_account(records: list[Recorded], job: int) -> dict:
    """The machine's end-of-job account (its credit that acknowledged the end)."""
    return next((m.summary for r, m in messages_of(records, "credit")
                 if m.job == job and m.end and r.key.endswith("/frames/credit")), {})


def analyse_job(cfg: MachineConfig, records: list[Recorded], live: JobReport) -> JobAnalysis:
    job = live.job
    a = JobAnalysis(job, live, next((m for _, m in messages_of(records, "job_start")
                                     if m.job == job), None))
    for r, m in messages_of(records, "piece"):
        if m.job == job and r.key.endswith("/trajectory"):
            a.pieces.append(TimedMove(m.t0, move_from_message(m.move), m.move.line))
    ends = [p.t1 for p in a.pieces]
    for r, m in messages_of(records, "action"):
        if m.job == job and m.block.kind == "dwell":
            ends.append(m.t + m.block.seconds)
    planned = max(ends, default=0.0)
    rates = [m.data for r, m in messages_of(records, "event")
             if m.job == job and m.kind == "rate" and "segment" in m.data]
    a.clock, a.rate_changed = recorded_clock(rates), bool(rates)
    a.outcome = outcome_of(live)
    account = _machine_account(records, job)
    period = cfg.control_period
    n = int(account.get("program_periods", 0)) or int(np.ceil(planned / period - 1e-9))
    a.machine_time = n * period
    executed = Executed(a, planned)
    maxima, length, last = np.zeros((4, 3)), 0.0, None
    k, traj = np.arange(1, n + 1), executed.trajectory()
    for lo in range(0, n, CHUNK):
        s = executed.at(k[lo:lo + CHUNK] * period, traj)
        np.maximum(maxima, np.abs(s[1:]).max(axis=2), out=maxima)
        x = s[0] if last is None else np.column_stack([last, s[0]])
        length += float(np.linalg.norm(np.diff(x, axis=1), axis=0).sum())
        last = s[0][:, -1:]
    a.maxima = maxima
    a.path_time = float(a.clock.at(np.array([a.machine_time]))[0, 0]) if n else 0.0
    t0s = [p.t0 for p in a.pieces]
    a.line = line_at(a.pieces, t0s, min(a.path_time, planned - 1e-9))
    a.feeds = [(m.length, m.limits[0]) for r, m in messages_of(records, "move")
               if m.job == job and r.key.endswith("/moves")]
    if a.outcome == "completed":
        a.cycle_time = planned
        a.path_length = sum(length for length, _ in a.feeds)
    else:  # only what it ran
        a.cycle_time, a.path_length = a.path_time, length
    a.t = np.arange(int(a.machine_time * SPECTRUM_RATE) + 1) / SPECTRUM_RATE
    a.states = executed.at(a.t)
    for i, axis in enumerate(AXIS_NAMES):
        f, amp = amplitude_spectrum(a.states[2, i], SPECTRUM_RATE)
        crossing = threshold_frequency(f, amp, SPECTRUM_THRESHOLD)["crossing"]
        a.spectrum[axis] = crossing if np.isfinite(crossing) and crossing > 0 else None
    a.contour_error = no_contour(live.error, a.rate_changed)
    a.errors = None if a.contour_error else _contour(cfg, records, a, account)
    return a


def _contour(cfg: MachineConfig, records: list[Recorded], a: JobAnalysis, account: dict):
    batches = sorted((f for f in frames_of(records, "frame.encoders",
                                           len(cfg.encoder_axes)) if f.job == a.job),
                     key=lambda f: f.seq)
    if not batches or not cfg.encoder_axes:
        return None
    samples = np.concatenate([f.data for f in batches])
    stop = account.get("stop_period")
    if stop is not None:
        samples = samples[samples["period"] <= stop]
    if not len(samples):
        return None
    origin = np.asarray(a.start.origin if a.start else (0, 0, 0), float)
    return measure(cfg, a.pieces, origin, samples)


def analyse(path: str | Path) -> tuple[MachineConfig, dict, list[JobAnalysis]]:
    meta, records = read(path)
    cfg = machine_config(meta)
    lives = [m for r, m in messages_of(records, "job_report")]
    return cfg, meta, [analyse_job(cfg, records, live) for live in lives]


def job_summary(cfg: MachineConfig, a: JobAnalysis) -> dict:
    limits = np.array([ax.limits for ax in cfg.axes]).T
    contour = a.errors.summary() if a.errors is not None else (
        {"error": a.contour_error} if a.contour_error else {})
    return {
        "job": a.job, "name": a.live.name, "profile": a.live.profile,
        "outcome": a.outcome, "completed": a.outcome == "completed",
        "machine_state": a.live.machine_state, "error": a.live.error,
        "cycle_time": a.cycle_time, "path_time": a.path_time,
        "machine_time": a.machine_time, "line": a.line, "path_length": a.path_length,
        "contour": contour,
        "max_abs": {d: dict(zip(AXIS_NAMES, a.maxima[i].tolist()))
                    for i, d in enumerate(DERIVATIVES)},
        "limits": {d: dict(zip(AXIS_NAMES, limits[i].tolist())) for i, d in enumerate(DERIVATIVES)},
        "limited": a.live.limited,
        "violations": a.live.violations,
        "spectrum_threshold_hz": a.spectrum,
    }


def report_of(path: str | Path, cfg: MachineConfig, meta: dict, jobs: list[JobAnalysis]
              ) -> dict:
    programs = {k.split("/", 1)[1]: v.get("name", "") for k, v in meta.items()
                if k.startswith("program/")}
    return {"file": str(path), "recorder": meta.get("snapcnc", {}), "machine": cfg.name,
            "programs": programs, "jobs": [job_summary(cfg, a) for a in jobs]}


def print_report(rep: dict) -> list[str]:
    out = [f"{rep['file']}: machine {rep['machine']}, {len(rep['jobs'])} job(s), "
           f"recorded by snapcnc {rep['recorder'].get('version', '?')}"]
    for j in rep["jobs"]:
        c = j["contour"]
        out.append(f"job {j['job']} {Path(j['name']).name}: {j['outcome'].upper()} "
                   f"(profile {j['profile']}, machine {j['machine_state']})")
        if j["completed"]:
            out.append(f"  cycle time {j['cycle_time']:.4f} s, path {j['path_length']:.3f} mm"
                       f" (machine time {j['machine_time']:.4f} s)")
        else:
            out.append(f"  {ended(j['outcome'], j['line'], j['path_time'])} "
                       f"({j['machine_time']:.4f} s of machine time); ran "
                       f"{j['path_length']:.3f} mm")
        if c.get("contour"):
            out.append(f"  contour error RMS {c['contour']['rms'] * 1e3:.2f} µm, max "
                       f"{c['contour']['max'] * 1e3:.2f} µm; tracking RMS "
                       f"{c['tracking']['rms'] * 1e3:.2f} µm, max "
                       f"{c['tracking']['max'] * 1e3:.2f} µm; corner error area "
                       f"{c['corner_area_mean']:.5f} mm² (mean of {c['corners']})")
        elif c.get("error"):
            out.append(f"  contour: {c['error']}")
        for d in DERIVATIVES:
            cells = "  ".join(f"{ax} {j['max_abs'][d][ax]:.6g}/{j['limits'][d][ax]:g}"
                              for ax in AXIS_NAMES)
            out.append(f"  max |{d}| / limit: {cells}")
        spec = ", ".join(f"{ax} {'-' if v is None else f'{v:.2f} Hz'}"
                         for ax, v in j["spectrum_threshold_hz"].items())
        out.append(f"  acceleration under {SPECTRUM_THRESHOLD} mm/s² beyond: {spec}")
        for v in j["violations"]:
            out.append(f"  VIOLATION {v}")
        if j["error"]:
            out.append(f"  error: {j['error']}")
    return out
