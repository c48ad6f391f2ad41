"""The report of a recording: what the thesis reported, recomputed from the recorded bus.

Nothing is taken on trust from the live job report but its violations and outcome: the
trajectory is rebuilt from the recorded ``piece`` and ``action`` messages with the
executor's own codec, evaluated exactly at every control period (per-axis maxima of |v|,
|a|, |j|, |snap|) and at 1 kHz (speed, acceleration spectra); the contour measurement is
recomputed from the recorded encoder batches with the executor's own code
(execution.measure), up to where the machine stopped if it did.  So a report
equals the live run's summary to rounding, and a difference would show a recording that
lost something.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motion.profiles import DERIVATIVES
from motion.spectrum import amplitude_spectrum, threshold_frequency
from motion.trajectory import TimedMove, Trajectory
from protocol.config import AXIS_NAMES, MachineConfig
from protocol.messages import JobReport, JobStart
from services.codec import move_from_message
from execution.measure import measure
from protocol.recording import Recorded, frames_of, messages_of, read

SPECTRUM_RATE, SPECTRUM_THRESHOLD = 1000.0, 0.05  # Hz, mm/s² (thesis Fig. 6)


@dataclass
class JobAnalysis:
    job: int
    live: JobReport
    start: JobStart | None
    pieces: list[TimedMove] = field(default_factory=list)
    cycle_time: float = 0.0
    path_length: float = 0.0
    maxima: np.ndarray | None = None  # (4, 3)
    t: np.ndarray | None = None  # 1 kHz times
    states: np.ndarray | None = None  # (5, 3, N) at 1 kHz
    errors: object = None  # motion.contour.ContourErrors
    spectrum: dict = field(default_factory=dict)


def machine_config(meta: dict) -> MachineConfig:
    mc = meta.get("machine_config")
    if not mc:
        raise ValueError("the recording has no machine_config metadata")
    return MachineConfig(json.loads(mc["data"]), mc.get("source", "<recording>"))


def _trajectory(a: JobAnalysis) -> Trajectory:
    traj = Trajectory(np.asarray(a.start.origin if a.start else (0, 0, 0), float))
    for p in a.pieces:
        traj.append(p)
    traj.hold_until(a.cycle_time)
    return traj


def _evaluate(a: JobAnalysis, t: np.ndarray, chunk: int = 8192) -> np.ndarray:
    traj, out = _trajectory(a), np.zeros((5, 3, len(t)))
    for lo in range(0, len(t), chunk):
        out[:, :, lo:lo + chunk] = traj.evaluate(t[lo:lo + chunk])
    return out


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
    a.cycle_time = max(ends, default=0.0)
    a.path_length = sum(m.length for r, m in messages_of(records, "move")
                        if m.job == job and r.key.endswith("/moves"))
    period = cfg.control_period
    n = int(np.ceil(a.cycle_time / period - 1e-9))
    maxima = np.zeros((4, 3))
    k = np.arange(1, n + 1)
    for lo in range(0, n, 65536):
        s = _evaluate(a, k[lo:lo + 65536] * period)
        np.maximum(maxima, np.abs(s[1:]).max(axis=2), out=maxima)
    a.maxima = maxima
    a.t = np.arange(int(a.cycle_time * SPECTRUM_RATE) + 1) / SPECTRUM_RATE
    a.states = _evaluate(a, a.t)
    for i, axis in enumerate(AXIS_NAMES):
        f, amp = amplitude_spectrum(a.states[2, i], SPECTRUM_RATE)
        crossing = threshold_frequency(f, amp, SPECTRUM_THRESHOLD)["crossing"]
        a.spectrum[axis] = crossing if np.isfinite(crossing) and crossing > 0 else None
    a.errors = _contour(cfg, records, a)
    return a


def _contour(cfg: MachineConfig, records: list[Recorded], a: JobAnalysis):
    batches = sorted((f for f in frames_of(records, "frame.encoders",
                                           len(cfg.encoder_axes)) if f.job == a.job),
                     key=lambda f: f.seq)
    if not batches or not cfg.encoder_axes:
        return None
    samples = np.concatenate([f.data for f in batches])
    stop = next((m.summary.get("stop_period") for r, m in messages_of(records, "credit")
                 if m.job == a.job and m.end and r.key.endswith("/frames/credit")), None)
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
    contour = a.errors.summary() if a.errors is not None else {}
    return {
        "job": a.job, "name": a.live.name, "profile": a.live.profile,
        "completed": a.live.completed and not a.live.violations,
        "machine_state": a.live.machine_state, "error": a.live.error,
        "cycle_time": a.cycle_time, "path_length": a.path_length,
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
        out.append(f"job {j['job']} {Path(j['name']).name}: "
                   f"{'completed' if j['completed'] else 'FAILED'} (profile {j['profile']}, "
                   f"machine {j['machine_state']})")
        out.append(f"  cycle time {j['cycle_time']:.4f} s, path {j['path_length']:.3f} mm")
        if c:
            out.append(f"  contour error RMS {c['contour']['rms'] * 1e3:.2f} µm, max "
                       f"{c['contour']['max'] * 1e3:.2f} µm; tracking RMS "
                       f"{c['tracking']['rms'] * 1e3:.2f} µm, max "
                       f"{c['tracking']['max'] * 1e3:.2f} µm; corner error area "
                       f"{c['corner_area_mean']:.5f} mm² (mean of {c['corners']})")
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
