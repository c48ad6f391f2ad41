"""A job's report: what the executor commanded against the machine's account of it, and
the contour error measured from the encoder batches (``execution.measure``)."""
from __future__ import annotations

from typing import Callable

import numpy as np

from execution.measure import measure, no_contour, trace_frames
from motion.profiles import DERIVATIVES
from protocol.config import MachineConfig
from protocol.messages import JobReport
from services.executor.job import Job


def job_report(job: Job, summary: dict, cfg: MachineConfig, axis_limits: np.ndarray,
               path_limits: np.ndarray, publish_trace: Callable[[bytes], None]) -> JobReport:
    """The job's report from what the executor commanded and the machine's account of it
    (``summary``: its end acknowledgement; empty when it gave none): the limits checked
    on the executed motion, the steps summed on both sides, the contour measured (the
    trace published).  A machine that stopped in ESTOP or FAULT fails the job."""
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
    contour = measured(cfg, job, summary, publish_trace)
    completed = job.error is None
    final_steps = [int(o) + s for o, s in zip(st.origin_steps, summed)]
    return JobReport(
        job=job.start.job, completed=completed, name=job.start.name,
        profile=job.start.profile,
        cycle_time=st.trajectory.end_time if completed else st.tau,
        frames_sent=job.frames, frames_received=int(summary.get("frames", 0)),
        final_steps=final_steps,
        final_position=(np.array(final_steps) / spm).tolist(),
        encoder_counts=summary.get("encoder_counts", {}),
        encoder_position=summary.get("encoder_position", {}),
        max_abs={n: st.max_abs[r].tolist() for r, n in enumerate(DERIVATIVES)},
        axis_limits={n: axis_limits[r].tolist() for r, n in enumerate(DERIVATIVES)},
        violations=violations, underruns=int(summary.get("underruns", 0)),
        clock_slips=int(summary.get("clock_slips", 0)),
        limited=list(DERIVATIVES[:job.min_order]),
        machine_state=state, min_fill=summary.get("min_fill"),
        min_margin=summary.get("min_margin"),
        clock_wall=float(summary.get("clock_wall", 0.0)),
        machine_time=int(summary.get("program_periods", 0)) * job.period_s,
        io=summary.get("io", []),
        illegal_transitions=int(summary.get("illegal_transitions", 0)),
        contour=contour, error=job.error, path_time=st.tau,
        outcome=outcome(job, state, violations), line=job.line_at(st.tau))


def outcome(job: Job, machine_state: str, violations: list[str]) -> str:
    """How the job ended (``JobReport.outcome``)."""
    if job.error is None:
        return "failed" if violations else "completed"
    if job.stopping == "stopped by the operator" and machine_state == "ok":
        return "stopped"
    if machine_state != "ok" or job.lost:
        return "faulted"
    return "failed"


def measured(cfg: MachineConfig, job: Job, summary: dict,
             publish_trace: Callable[[bytes], None]) -> dict:
    """Contour and tracking errors from the job's encoder batches; the trace published."""
    if not summary or not cfg.encoder_axes or job.jog:
        return {}
    samples = job.encoders.wait(int(summary.get("encoder_batches", 0)))
    if samples is None:
        return {"error": "encoder batches missing: no contour measurement"}
    if summary.get("stop_period") is not None:  # the program stopped there
        samples = samples[samples["period"] <= summary["stop_period"]]
        if not len(samples):
            return {}
    why = no_contour(job.error, job.rate_changed)
    if why:
        return {"error": why}
    errors = measure(cfg, job.pieces, np.asarray(job.start.origin, float), samples)
    for payload in trace_frames(job.start.job, samples, errors):
        publish_trace(payload)
    return errors.summary()
