"""Measured like the thesis: the encoder batches of a job against its reference.

The machine publishes encoder counts in batches; the executor keeps those of the job it
runs (``services.executor.encoders``) and, once the machine has acknowledged the end
(saying how many batches it sent), lines them up with the free reference and the
commanded steps at the same periods (motion.contour), in the plane of the encoder axes.
"""
from __future__ import annotations

import numpy as np

from motion.contour import REF_STEP, ContourErrors, contour_errors, corners
from motion.trajectory import TimedMove, positions
from protocol import frames
from protocol.config import AXIS_NAMES, MachineConfig


def measure(cfg: MachineConfig, pieces: list[TimedMove], origin: np.ndarray,
            samples: np.ndarray) -> ContourErrors:
    """Reference, commanded and measured positions at the sample periods, and the errors."""
    enc = [AXIS_NAMES.index(a) for a in cfg.encoder_axes]
    period = cfg.control_period
    spm = np.array([a.steps_per_mm for a in cfg.axes])[enc]
    cpm = np.array([cfg.counts_per_mm(AXIS_NAMES[i]) for i in enc])
    times = samples["period"].astype(float) * period
    end = max(times[-1] if len(times) else 0.0, max((p.t1 for p in pieces), default=0.0))
    path_t = np.arange(int(np.ceil(end / REF_STEP)) + 2) * REF_STEP
    path = positions(pieces, origin, path_t)[:, enc]
    reference = positions(pieces, origin, times)[:, enc]
    quantized = np.rint(reference * spm) / spm
    measured = samples["counts"] / cpm
    corner_pts = corners([p.move for p in pieces], enc)
    return contour_errors(path_t, path, times, reference, quantized, measured, corner_pts)


def no_contour(error: str | None, rate_changed: bool) -> str | None:
    """Why a job has no contour measurement (None: it has one): ``measure`` compares
    with X(t), not X(τ(t)), so a job whose path clock was re-timed (a hold, a feed
    override, a stop) has none."""
    if not rate_changed:
        return None
    why = (f"the job ended early ({error})" if error else
           "a hold or a feed override re-timed the path")
    return f"{why}: no contour measurement"


def trace_frames(job: int, samples: np.ndarray, errors: ContourErrors,
                 per_frame: int = 100_000) -> list[bytes]:
    """The time-aligned measurement as trace frames (for recordings and plots)."""
    c = errors.measured.shape[1]
    out = []
    for lo in range(0, len(errors.times), per_frame):
        hi = min(lo + per_frame, len(errors.times))
        rows = np.zeros(hi - lo, dtype=frames.trace_sample(c))
        rows["period"] = samples["period"][lo:hi]
        rows["reference"] = errors.reference[lo:hi]
        rows["quantized"] = errors.quantized[lo:hi]
        rows["measured"] = errors.measured[lo:hi]
        rows["contour"] = errors.contour[lo:hi]
        rows["tracking"] = errors.tracking[lo:hi]
        out.append(frames.encode(frames.KIND_TRACE, job, len(out), int(rows["period"][0]),
                                 rows))
    return out
