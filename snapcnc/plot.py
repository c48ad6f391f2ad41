"""The report's picture (needs matplotlib, the ``plot`` extra): the thesis's Figs. 27-31
on one sheet — programmed and measured toolpath, speed, per-axis v, a, j, snap with the
limits, and the contour error over time."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from protocol.config import AXIS_NAMES, MachineConfig
from snapcnc.report import JobAnalysis


def plot(cfg: MachineConfig, a: JobAnalysis, out: str | Path) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # the numbers do not need it; the picture does
        raise RuntimeError("--plot needs matplotlib: pip install 'snapcnc[plot]'") from exc
    limits = np.array([ax.limits for ax in cfg.axes]).T
    enc = [AXIS_NAMES.index(n) for n in cfg.encoder_axes]
    fig, ax = plt.subplots(4, 2, figsize=(14, 16))
    fig.suptitle(f"{Path(a.live.name).name}: job {a.job}, profile {a.live.profile}, "
                 f"cycle {a.cycle_time:.3f} s")
    tp = ax[0, 0]
    s = a.states
    tp.plot(s[0, 0], s[0, 1], lw=0.8, label="programmed (reference)")
    if a.errors is not None and len(enc) >= 2:
        m = a.errors.measured
        tp.plot(m[:, 0], m[:, 1], lw=0.6, label="measured (encoders)")
    tp.set_aspect("equal")
    tp.set_title("toolpath, mm")
    tp.legend(loc="best", fontsize=8)
    speed = np.linalg.norm(s[1], axis=0)
    ax[0, 1].plot(a.t, speed, lw=0.8)
    ax[0, 1].axhline(cfg.path_limits[0], color="c", lw=0.8)
    ax[0, 1].set_title("path speed |v|, mm/s (limit in cyan)")
    names = ("velocity, mm/s", "acceleration, mm/s²", "jerk, mm/s³", "snap, mm/s⁴")
    for k, (row, col) in enumerate(((1, 0), (1, 1), (2, 0), (2, 1))):
        p = ax[row, col]
        for i, axis in enumerate("xy"):
            p.plot(a.t, s[k + 1, i], lw=0.7, label=axis)
        for sign in (1, -1):
            p.axhline(sign * limits[k, 0], color="c", lw=0.8)
        p.set_title(f"{names[k]} per axis (limits in cyan)")
        p.legend(loc="upper right", fontsize=8)
    ce = ax[3, 0]
    if a.errors is not None:
        ce.plot(a.errors.times, a.errors.contour * 1e3, lw=0.6, label="contour")
        ce.plot(a.errors.times, a.errors.tracking * 1e3, lw=0.6, label="tracking")
        ce.legend(loc="upper right", fontsize=8)
    ce.set_title("error, µm")
    ce.set_xlabel("t, s")
    ax[3, 1].axis("off")
    if a.errors is not None:
        smry = a.errors.summary()
        ax[3, 1].text(0.0, 0.9, "\n".join([
            f"contour RMS {smry['contour']['rms'] * 1e3:.2f} µm, max "
            f"{smry['contour']['max'] * 1e3:.2f} µm",
            f"tracking RMS {smry['tracking']['rms'] * 1e3:.2f} µm, max "
            f"{smry['tracking']['max'] * 1e3:.2f} µm",
            f"corner error area {smry['corner_area_mean']:.5f} mm² "
            f"(mean of {smry['corners']})",
            f"path {a.path_length:.1f} mm"]), va="top", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
