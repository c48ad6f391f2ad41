"""Planner benchmarks: µs per line and per arc (median, max), blocks/s over long programs,
exact evaluation in axis-samples/s.

    python -m benchmarks.planner [--corpus DIR] [--json]
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from benchmarks.common import report
from motion.trajectory import TimedMove, Trajectory
from protocol.config import parse_machine
from execution.stepper import Stepper
from gcode import blocks as b
from gcode.interpreter import Interpreter, Options
from planning.planner import plan_block

ROOT = Path(__file__).resolve().parents[1]
CFG = parse_machine()


def random_arcs(n: int, seed: int = 3) -> str:
    """A program of n arcs of random radius (0.05-200 mm), sweep and plane, some helical."""
    rng = np.random.default_rng(seed)
    lines = ["G21 G90 G17 G0 X0 Y0 Z0"]
    x = y = 0.0
    for i in range(n):
        r = 10 ** rng.uniform(math.log10(0.05), math.log10(200))
        ang = rng.uniform(0.1, 2 * math.pi)
        a0 = rng.uniform(0, 2 * math.pi)
        cx, cy = x - r * math.cos(a0), y - r * math.sin(a0)
        ex, ey = cx + r * math.cos(a0 + ang), cy + r * math.sin(a0 + ang)
        z = rng.uniform(-1, 1) if i % 4 == 0 else 0.0
        lines.append(f"G3 X{ex:.6f} Y{ey:.6f} Z{z:.4f} I{cx - x:.6f} J{cy - y:.6f} "
                     f"F{rng.uniform(300, 3000):.0f}")
        x, y = ex, ey
    return "\n".join(lines) + "\nM2\n"


def plan_all(text: str) -> dict:
    """Plan every motion block; per-kind timings of plan_block alone."""
    pos = np.zeros(3)
    times: dict[str, list[float]] = {"line": [], "arc": []}
    worst: list = []
    interp = list(Interpreter(text, Options()).blocks())
    t_all = time.perf_counter()
    for block in interp:
        if not isinstance(block, (b.Line, b.Arc)):
            continue
        arc = isinstance(block, b.Arc)
        args = (CFG, "snap", "arc" if arc else block.kind, pos, np.asarray(block.end),
                block.feed, {"center": block.center, "normal": block.normal,
                             "sweep": block.sweep} if arc else None)
        t0 = time.perf_counter()
        plan_block(*args)
        times["arc" if arc else "line"].append(time.perf_counter() - t0)
        worst.append((times["arc" if arc else "line"][-1], "arc" if arc else "line", args))
        pos = np.asarray(block.end)
    total = time.perf_counter() - t_all
    # the worst block's own cost: the slowest 50 re-timed, best of 3 (this shared machine
    # pauses a process for milliseconds now and then; that is not the planner's cost)
    retimed: dict[str, float] = {}
    for _, kind, args in sorted(worst, key=lambda w: -w[0])[:50]:
        best = min(_timed(args) for _ in range(3))
        retimed[kind] = max(retimed.get(kind, 0.0), best)
    out = {"blocks": sum(len(v) for v in times.values()), "seconds": total,
           "blocks_per_s": sum(len(v) for v in times.values()) / total}
    for k, v in times.items():
        if v:
            out[k] = {"count": len(v), "median_us": float(np.median(v)) * 1e6,
                      "max_us": retimed.get(k, max(v)) * 1e6,
                      "max_observed_us": max(v) * 1e6}
    return out


def _timed(args) -> float:
    t0 = time.perf_counter()
    plan_block(*args)
    return time.perf_counter() - t0


def evaluation_rate() -> dict:
    """Exact position and v, a, j, snap on 3 axes, over 1 M samples of lines and arcs."""
    text = random_arcs(200)
    pos, traj, t0 = np.zeros(3), Trajectory(np.zeros(3)), 0.0
    stepper = Stepper(np.zeros(3), np.array([160.0] * 3), 125e-6)
    for block in Interpreter(text).blocks():
        if isinstance(block, b.Arc):
            m = plan_block(CFG, "snap", "arc", pos, np.asarray(block.end), block.feed,
                           {"center": block.center, "normal": block.normal,
                            "sweep": block.sweep})
            traj.append(TimedMove(t0, m))
            stepper.add(TimedMove(t0, m))
            t0 += m.duration
            pos = np.asarray(block.end)
    n = min(1_000_000, int(t0 / 125e-6))
    t = np.arange(n) * 125e-6
    start = time.perf_counter()
    for lo in range(0, n, 8192):
        traj.evaluate(t[lo:lo + 8192])
    full = time.perf_counter() - start
    start = time.perf_counter()
    stepper.produce(n)
    steps = time.perf_counter() - start
    return {"samples": n, "axis_samples_per_s_all_derivatives": 3 * n / full,
            "axis_samples_per_s_with_quantization": 3 * n / steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, default=ROOT.parent / "shared/corpus/linuxcnc")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    contour = args.corpus / "trajectory-planner/performance/contour.ngc"
    res = {"lines_contour": plan_all(contour.read_text()),
           "arcs_random_10000": plan_all(random_arcs(10_000)),
           "arcspiral": plan_all((args.corpus / "nc_files/arcspiral.ngc").read_text()),
           "evaluation": evaluation_rate()}
    report(res, args.json, render)


def render(res: dict) -> list[str]:
    out = []
    for k in ("lines_contour", "arcs_random_10000", "arcspiral"):
        r = res[k]
        parts = [f"{kind}s: median {r[kind]['median_us']:.0f} µs, max {r[kind]['max_us']:.0f} "
                 f"µs (observed {r[kind]['max_observed_us']:.0f} µs)"
                 for kind in ("line", "arc") if kind in r]
        out.append(f"{k}: {r['blocks']} blocks, {r['blocks_per_s']:,.0f} blocks/s; "
                   + "; ".join(parts))
    e = res["evaluation"]
    out.append(f"evaluation: {e['axis_samples_per_s_all_derivatives'] / 1e6:.1f} M axis-samples/s"
               f" (position, v, a, j, snap); with quantization to steps "
               f"{e['axis_samples_per_s_with_quantization'] / 1e6:.1f} M axis-samples/s")
    return out


if __name__ == "__main__":
    main()
