"""The report's picture (needs matplotlib, the ``plot`` extra), drawn for a machinist:

- the toolpath, the measured path coloured by its contour error (µm), and the error's
  histogram — where on the part the error is, and how much of it;
- the programmed feed (each move's, as far as the axes allow) against the speed the
  machine ran, along the path (mm) — why a program at F2400 moves at 10–27 mm/s;
- |v|, |a|, |j|, |snap| of each axis as a share of that axis's limit (1 = the limit)
  over machine time: how close the motion came to each limit, and where.

Of a job that ended early, only what it ran.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from motion.profiles import DERIVATIVES
from protocol.config import AXIS_NAMES, MachineConfig
from snapcnc.job import ended
from snapcnc.report import JobAnalysis

AXIS_COLORS = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
NAMES = {"v": "|v|", "a": "|a|", "j": "|jerk|", "d": "|snap|"}


def _pyplot():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # the numbers do not need it; the picture does
        raise RuntimeError("--plot needs matplotlib: pip install 'snapcnc[plot]'") from exc
    return plt


def programmed_feed(a: JobAnalysis) -> tuple[np.ndarray, np.ndarray]:
    """(path length at each move's start and end, its feed) as a step curve."""
    s = np.concatenate(([0.0], np.cumsum([length for length, _ in a.feeds])))
    feed = np.array([f for _, f in a.feeds])
    return np.repeat(s, 2)[1:-1], np.repeat(feed, 2)


def _toolpath(fig, ax, hist, a: JobAnalysis) -> None:
    s = a.states
    ax.plot(s[0, 0], s[0, 1], lw=0.6, color="0.6", label="programmed (reference)")
    if a.errors is not None and a.errors.measured.shape[1] >= 2:
        from matplotlib.collections import LineCollection
        m, err = a.errors.measured[:, :2], a.errors.contour * 1e3
        segs = np.stack([m[:-1], m[1:]], axis=1)
        lc = LineCollection(segs, array=err[1:], cmap="viridis", linewidths=1.6,
                            label="measured, by contour error")
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, label="contour error, µm")
        hist.hist(err, bins=40, color="tab:purple")
        hist.set_xlabel("contour error, µm")
        hist.set_ylabel("samples")
        hist.set_title(f"contour error: {len(err)} samples")
    else:
        hist.axis("off")
        hist.text(0.0, 0.5, "no contour measurement" + (
            f":\n{a.contour_error}" if a.contour_error else ""), wrap=True)
        hist.set_title("contour error")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title("toolpath (mm), coloured by contour error")
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.06), fontsize=8, ncol=2)


def _feed(ax, a: JobAnalysis) -> None:
    speed = np.linalg.norm(a.states[1], axis=0)
    along = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(a.states[0], axis=1),
                                                            axis=0))))
    if a.feeds:
        s, f = programmed_feed(a)
        ax.plot(s, f, color="tab:red", lw=1.0, label="programmed feed (as the axes allow)")
    ax.plot(along, speed, color="tab:blue", lw=0.8, label="actual speed")
    ax.set_xlabel("path, mm")
    ax.set_ylabel("mm/s")
    ax.set_title("programmed feed against actual speed along the path")
    ax.legend(loc="upper right", fontsize=8)


def _limits(axes, cfg: MachineConfig, a: JobAnalysis) -> None:
    limits = np.array([ax.limits for ax in cfg.axes]).T  # (4 derivatives, 3 axes)
    for k, (p, d) in enumerate(zip(axes, DERIVATIVES)):
        for i, axis in enumerate(AXIS_NAMES):
            p.plot(a.t, np.abs(a.states[k + 1, i]) / limits[k, i], lw=0.6,
                   color=AXIS_COLORS[axis], label=f"{axis} (limit {limits[k, i]:g})")
        p.axhline(1.0, color="k", lw=0.8, ls="--")
        p.set_ylim(0, 1.1)
        p.set_title(f"{NAMES[d]} per axis / its limit")
        p.legend(loc="upper right", fontsize=7)
        p.set_xlabel("machine time, s")


def figure(cfg: MachineConfig, a: JobAnalysis):
    """The sheet as a matplotlib figure."""
    plt = _pyplot()
    fig = plt.figure(figsize=(14, 17))
    grid = fig.add_gridspec(4, 2, height_ratios=[1.6, 0.9, 0.9, 0.9])
    _toolpath(fig, fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1]), a)
    _feed(fig.add_subplot(grid[1, :]), a)
    _limits([fig.add_subplot(grid[2 + k // 2, k % 2]) for k in range(4)], cfg, a)
    head = f"{Path(a.live.name).name}: job {a.job}, profile {a.live.profile}"
    head += ", completed" if a.outcome == "completed" else ""
    head += (f", cycle {a.cycle_time:.3f} s, {a.path_length:.1f} mm" if a.outcome ==
             "completed" else f" — {ended(a.outcome, a.line, a.path_time)} "
             f"({a.path_length:.1f} mm run)")
    if a.errors is not None:
        e = a.errors.summary()
        head += (f"\ncontour error RMS {e['contour']['rms'] * 1e3:.2f} µm, max "
                 f"{e['contour']['max'] * 1e3:.2f} µm; corner error area "
                 f"{e['corner_area_mean']:.5f} mm² (mean of {e['corners']})")
    fig.suptitle(head)
    fig.tight_layout()
    return fig


def plot(cfg: MachineConfig, a: JobAnalysis, out: str | Path) -> None:
    fig = figure(cfg, a)
    fig.savefig(out, dpi=80)
    _pyplot().close(fig)
