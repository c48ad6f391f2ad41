"""Blending: the thesis's Table 1 and Fig. 10 on this project's programs, the cost per
corner, and the blender's speed ahead of real time.

    python -m benchmarks.blending [--corpus DIR] [--json]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.common import report
from motion.moves import plan_line
from motion.profiles import Limits, top_share
from protocol.config import parse_machine
from planning.blend_superposition import blend
from planning.stream import plan_program

ROOT = Path(__file__).resolve().parents[1]
T1_LIMITS = "[limits]\nvelocity = 10\nacceleration = 50\njerk = 1000\nsnap = 5000\n" + "".join(
    f"[axes.{a}]\nvelocity = 10\nacceleration = 50\njerk = 1000\nsnap = 5000\n" for a in "xyz")
T1_TOLERANCES = (0.0, 0.015, 0.05, 0.1, 0.25)


def table1() -> dict:
    """examples/blend.ngc at F600 under the T1 limits, for each tolerance."""
    cfg = parse_machine(T1_LIMITS, "T1 limits")
    text = (ROOT / "examples/blend.ngc").read_text()
    rows = []
    for eps in T1_TOLERANCES:
        plan = plan_program(text, cfg, "snap", tolerance=eps, blend="superposition")
        speeds = plan.corner_speeds()
        devs = [c.deviation for _, _, c in plan.corners]
        rows.append({"tolerance": eps, "min_corner_speed": min(speeds),
                     "max_corner_speed": max(speeds), "min_deviation": min(devs),
                     "max_deviation": max(devs), "cycle_time": plan.cycle_time,
                     "path_length": plan.path_length})
    return {"rows": rows, "lower_bound": rows[0]["path_length"] / 10.0}


def table1_polynomial() -> dict:
    """The same program and limits with ``--blend polynomial``."""
    cfg = parse_machine(T1_LIMITS, "T1 limits")
    text = (ROOT / "examples/blend.ngc").read_text()
    rows = []
    for eps in T1_TOLERANCES:
        plan = plan_program(text, cfg, "snap", tolerance=eps, blend="polynomial")
        c = plan.poly_corners
        rows.append({"tolerance": eps, "blended": len(c),
                     "min_corner_speed": min((x.min_speed for x in c), default=0.0),
                     "min_deviation": min((x.deviation for x in c), default=0.0),
                     "max_deviation": max((x.deviation for x in c), default=0.0),
                     "degrees": sorted({x.degree for x in c}),
                     "cycle_time": plan.cycle_time})
    return {"rows": rows}


def figure10() -> dict:
    """One corner's search trace: ε 0.5, v̄ 30, ā 100, j̄ 1200 (the published pair is not
    given: a 90° corner between 20 mm lines, 15-segment profiles, d̄ 60000), T_s = 1 ms."""
    lim = Limits(30, 100, 1200, 60000)
    half = top_share(lim, 4, 0.5)
    a = plan_line(np.zeros(3), np.array([20.0, 0, 0]), 4, half, [half] * 3, 30)
    b = plan_line(np.array([20.0, 0, 0]), np.array([20.0, 20, 0]), 4, half, [half] * 3, 30)
    r = blend(a, b, 0.5, lim, [lim] * 3, 4)
    return {"trace": [(name, tau, tau / 1e-3) for name, tau in r.trace],
            "overlap": r.overlap, "deviation": r.deviation, "window": r.window}


def corner_costs(text: str, cfg, blend: str = "superposition") -> dict:
    """Plan a program with blending; each corner's search reports its own time."""
    t0 = time.perf_counter()
    plan = plan_program(text, cfg, "snap", blend=blend)
    total = time.perf_counter() - t0
    times = ([corner.seconds for _, _, corner in plan.corners] if blend == "superposition"
             else [c.seconds for c in plan.poly_corners])
    count, times = len(times), times or [0.0]
    return {"corners": count, "median_ms": float(np.median(times)) * 1e3,
            "max_ms": float(np.max(times)) * 1e3, "plan_and_blend_s": total,
            "cycle_time_s": plan.cycle_time, "ahead_of_real_time": plan.cycle_time / total}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, default=ROOT.parent / "shared/corpus/linuxcnc")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cfg = parse_machine()
    contour = (args.corpus / "trajectory-planner/performance/contour.ngc").read_text()
    pocket = (ROOT / "examples/pocket.ngc").read_text()
    res = {"table1": table1(), "table1_polynomial": table1_polynomial(),
           "figure10": figure10(),
           "contour": corner_costs(contour, cfg),
           "butterfly": corner_costs((ROOT / "examples/butterfly.ngc").read_text(), cfg),
           "pocket": corner_costs(pocket, cfg),
           "contour (polynomial)": corner_costs(contour, cfg, "polynomial"),
           "pocket (polynomial)": corner_costs(pocket, cfg, "polynomial")}
    report(res, args.json, render)


def render(res: dict) -> list[str]:
    t1 = res["table1"]
    out = [f"T1 (examples/blend.ngc, F600, v 10 a 50 j 1000 d 5000; length/feed "
           f"{t1['lower_bound']:.3f} s):",
           "  tolerance  min corner speed  deviation min..max  cycle time"]
    for r in t1["rows"]:
        out.append(f"  {r['tolerance']:9.3f}  {r['min_corner_speed']:10.3f} mm/s  "
                   f"{r['min_deviation']:.4f}..{r['max_deviation']:.4f}  "
                   f"{r['cycle_time']:9.3f} s")
    out.append("T1 with --blend polynomial:")
    out.append("  tolerance  blended  lowest speed in a blend  deviation min..max  degrees  "
               "cycle time")
    for r in res["table1_polynomial"]["rows"]:
        out.append(f"  {r['tolerance']:9.3f}  {r['blended']:7d}  {r['min_corner_speed']:10.3f} mm/s"
                   f"           {r['min_deviation']:.4f}..{r['max_deviation']:.4f}  "
                   f"{r['degrees']!s:8} {r['cycle_time']:9.3f} s")
    f10 = res["figure10"]
    out.append("F10 trace (90° corner, ε 0.5): " + " -> ".join(
        f"{name} {samples:.0f}" for name, _, samples in f10["trace"]) + " samples of 1 ms")
    for k in ("contour", "butterfly", "pocket", "contour (polynomial)", "pocket (polynomial)"):
        c = res[k]
        out.append(f"{k}: {c['corners']} corners, median {c['median_ms']:.2f} ms, max "
                   f"{c['max_ms']:.2f} ms; planned and blended in {c['plan_and_blend_s']:.2f} s "
                   f"for {c['cycle_time_s']:.1f} s of motion: {c['ahead_of_real_time']:.0f}x "
                   "ahead of real time")
    return out


if __name__ == "__main__":
    main()
