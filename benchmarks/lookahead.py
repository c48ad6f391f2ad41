"""The look-ahead on programs of short moves (issue 16's table): cycle time per profile
order, its ratio to one exact move of the same length at the same feed, the peers' times
(LinuxCNC 2.9, grbl 1.1h, as measured for issue 16), the lowest speed inside a stretch,
the largest deviation from the programmed path and the largest |v| |a| |j| |snap| —
both measured on the executed motion at every control period — and planning speed, with
the blender's own cost per move (median and 99th percentile).
Then, on random chains of short lines, arcs and helices: how the cycle time compares
with the superposition blend's and across tolerances.

    python -m benchmarks.lookahead [--corpus DIR] [--quick] [--json]
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from benchmarks.common import report
from motion.profiles import ORDERS, Limits, plan_profile
from protocol.config import parse_machine
from gcode import blocks as b
from gcode.interpreter import Interpreter, Options
from planning.stream import PlanStream, plan_program
from planning.pathcheck import SPACING, path_deviation, programmed_points

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT.parent / "shared" / "corpus" / "linuxcnc" / "trajectory-planner" / "performance"
CFG = parse_machine()
# LinuxCNC 2.9 (simulated, G64 P0.1), LinuxCNC with Q0, grbl 1.1h (grbl-sim, junction
# deviation 0.01 mm), same v and a: the figures issue 16 reports (s)
PEERS = {"circle-720": (2.99, 3.02, 2.97), "sine-2000": (2.94, 3.03, 3.01),
         "contour.ngc": (3.78, 16.4, 7.17), "wheels.ngc": (10.8, 11.9, 11.2),
         "short_segments_0.001.ngc": (1.62, 3.12, 2.40), "butterfly.ngc": (27.5, 27.5, 27.4)}


def circle_720() -> str:
    lines = ["G21 G90 G17", "G0 X20 Y0", "F3000"]
    for i in range(1, 721):
        a = 2 * math.pi * i / 720
        lines.append(f"G1 X{20 * math.cos(a):.4f} Y{20 * math.sin(a):.4f}")
    return "\n".join(lines) + "\nM2\n"


def sine_2000() -> str:
    lines = ["G21 G90 G17", "G0 X0 Y0", "F6000"]
    for i in range(1, 2001):
        x = 100 * i / 2000
        lines.append(f"G1 X{x:.4f} Y{5 * math.sin(2 * math.pi * x / 20):.4f}")
    return "\n".join(lines) + "\nM2\n"


def chords_005() -> str:
    """Issue 16's 0.05 mm moves at F6000: three turns of a 20 mm circle as 7,540 chords,
    ``G64 P0.1`` (1,000 moves a second at 50 mm/s; the real-time run's program)."""
    lines = ["G21 G90 G17 G64 P0.1 F6000", "G0 X20 Y0"]
    for i in range(1, 7541):
        lines.append(f"G1 X{20 * math.cos(0.0025 * i):.4f} Y{20 * math.sin(0.0025 * i):.4f}")
    return "\n".join(lines) + "\nM2\n"


def programs(corpus: Path) -> dict[str, str]:
    out = {"circle-720": circle_720(), "sine-2000": sine_2000(), "chords-0.05": chords_005()}
    for name in ("contour.ngc", "wheels.ngc", "short_segments_0.001.ngc"):
        if (corpus / name).exists():
            out[name] = (corpus / name).read_text()
    out["butterfly.ngc"] = (ROOT / "examples" / "butterfly.ngc").read_text()
    return out


def single_move_time(text: str, length: float, order: int) -> float:
    """One exact rest-to-rest move of the program's path length at its (top) feed."""
    feeds = [blk.feed for blk in Interpreter(text, Options()).blocks()
             if isinstance(blk, (b.Line, b.Arc)) and blk.feed]
    path = Limits(*CFG.path_limits)
    v = min([path.v] + ([max(feeds)] if feeds else []))
    return plan_profile(order, length, Limits(v, path.a, path.j, path.d)).duration


def measure(text: str, profile: str, rate: float) -> dict:
    t0 = time.perf_counter()
    plan = plan_program(text, CFG, profile)
    planning = time.perf_counter() - t0
    moves = sum(1 for blk in Interpreter(text, Options()).blocks()
                if isinstance(blk, (b.Line, b.Arc)))
    order = ORDERS[profile]
    points = programmed_points(text)
    dev, peak_path, peak_axes = 0.0, np.zeros(4), np.zeros(4)
    traj = plan.trajectory()
    n = int(math.floor(plan.cycle_time * rate + 1e-9)) + 1
    for lo in range(0, n, 65536):
        t = np.arange(lo, min(n, lo + 65536)) / rate
        s = traj.evaluate(t)
        dev = max(dev, float(path_deviation(points, s[0].T).max()))
        for r in range(1, 5):
            peak_path[r - 1] = max(peak_path[r - 1], float(np.linalg.norm(s[r], axis=0).max()))
            peak_axes[r - 1] = max(peak_axes[r - 1], float(np.abs(s[r]).max()))
    single = single_move_time(text, plan.path_length, order)
    return {"profile": profile, "cycle_time": plan.cycle_time,
            "ratio": plan.cycle_time / single, "single_move": single,
            "low_speed": plan.low_speed, "deviation": dev - SPACING / 2,
            "tolerance": CFG.section("machine")["tolerance"],
            "peak": peak_path.tolist(), "peak_axes": peak_axes.tolist(),
            "limits": list(CFG.path_limits)[:order], "planning_time": planning,
            "moves": moves, "moves_per_s": moves / planning if planning > 0 else math.inf,
            "blender_per_move": blender_costs(text, profile)}


def blender_costs(text: str, profile: str) -> dict:
    """The blender's time per move (``add_move``: the look-ahead's planning, checks and
    commits; the final stop's counted in the summary's planning time only)."""
    stream = PlanStream(text, CFG, profile)
    stream.move_costs = []
    for _ in stream:
        pass
    c = np.array(stream.move_costs) * 1e6
    return {"median_us": float(np.median(c)), "p99_us": float(np.percentile(c, 99)),
            "max_us": float(c.max()), "mean_us": float(c.mean())}


def random_chain(rng: np.random.Generator, moves: tuple[int, int] = (3, 15)) -> str:
    """A program of 3–14 (``moves``: from, below) short lines, arcs and helices: lengths
    0.005–5 mm, turns up to ±162°, radii 0.5–8 mm, a random G64 P tolerance and feed (the
    property tests' too)."""
    x = y = z = 0.0
    heading = rng.uniform(0, 2 * math.pi)
    tol = rng.choice([0.005, 0.02, 0.1, 0.5])
    lines = [f"G21 G90 G17 G64 P{tol} F{rng.choice([600, 1800, 3000])}"]
    for _ in range(rng.integers(*moves)):
        length = float(rng.choice([0.005, 0.02, 0.1, 0.5, 1.0, 2.0, 5.0]))
        heading += rng.uniform(-0.9 * math.pi, 0.9 * math.pi)
        kind = rng.choice(["line", "line", "line", "arc", "helix"])
        if kind == "line":
            x += length * math.cos(heading)
            y += length * math.sin(heading)
            lines.append(f"G1 X{x:.6f} Y{y:.6f}")
            continue
        r = float(rng.choice([0.5, 2.0, 8.0]))
        sweep = min(length / r, 1.5 * math.pi)
        side = 1.0 if rng.random() < 0.5 else -1.0
        cx, cy = x - side * r * math.sin(heading), y + side * r * math.cos(heading)
        i, j = cx - x, cy - y
        a1 = math.atan2(y - cy, x - cx) + side * sweep
        x, y = cx + r * math.cos(a1), cy + r * math.sin(a1)
        heading += side * sweep
        rise = ""
        if kind == "helix":
            z += float(rng.choice([0.1, -0.2, 0.5]))
            rise = f" Z{z:.6f}"
        lines.append(f"{'G3' if side > 0 else 'G2'} X{x:.6f} Y{y:.6f}{rise} I{i:.6f} J{j:.6f}")
    return "\n".join(lines) + "\nM2\n"


def comparisons(count: int, seed: int = 11) -> dict:
    """Random chains: look-ahead against superposition, and across tolerances."""
    rng = np.random.default_rng(seed)
    ratios, monotone = [], 0
    for _ in range(count):
        text = random_chain(rng)
        profile = str(rng.choice(["trapezoid", "jerk", "snap"]))
        look = plan_program(text, CFG, profile).cycle_time
        sup = plan_program(text, CFG, profile, blend="superposition").cycle_time
        ratios.append(look / sup)
        body = text.split("\n", 1)[1]
        times = [plan_program(f"G21 G90 G17 G64 P{tol} F1800\n" + body, CFG,
                              profile).cycle_time for tol in (0.01, 0.1, 1.0)]
        monotone += times[0] >= times[1] * 0.99 and times[1] >= times[2] * 0.99
    r = np.array(ratios)
    return {"programs": count, "median_ratio_to_superposition": float(np.median(r)),
            "worst_ratio": float(r.max()), "within_1pct": int((r <= 1.01).sum()),
            "monotone_in_tolerance": monotone}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.lookahead")
    ap.add_argument("--corpus", type=Path, default=CORPUS)
    ap.add_argument("--quick", action="store_true", help="2 kHz sampling, 10 random programs")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rate = 2000.0 if args.quick else 1.0 / CFG.control_period
    rows = []
    for name, text in programs(args.corpus).items():
        for profile in ("trapezoid", "jerk", "snap"):
            row = measure(text, profile, rate)
            row["program"] = name
            row["peers"] = PEERS.get(name)
            rows.append(row)
    result = {"sample_rate": rate, "rows": rows,
              "random": comparisons(10 if args.quick else 40)}
    report(result, args.json, render)


def render(result: dict) -> list[str]:
    out = [f"executed motion sampled at {result['sample_rate']:g} Hz; tolerance "
           f"{result['rows'][0]['tolerance']} mm; thesis machine limits",
           "| program | profile | cycle s | ratio | LinuxCNC / Q0 / grbl s | lowest v | "
           "deviation mm | max v a j snap | planning s | moves/s | blender µs/move "
           "median / p99 |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in result["rows"]:
        peers = " / ".join(f"{p:g}" for p in r["peers"]) if r["peers"] else "—"
        peak = " ".join(f"{p:.4g}" for p in r["peak"][:len(r["limits"])])
        out.append(f"| {r['program']} | {r['profile']} | {r['cycle_time']:.3f} | "
                   f"{r['ratio']:.2f} | {peers} | {r['low_speed']:.2f} | "
                   f"{r['deviation']:.4f} | {peak} | {r['planning_time']:.2f} | "
                   f"{r['moves_per_s']:.0f} | {r['blender_per_move']['median_us']:.0f} / "
                   f"{r['blender_per_move']['p99_us']:.0f} |")
    c = result["random"]
    out.append(f"random chains: {c['programs']} programs, look-ahead / superposition cycle "
               f"median {c['median_ratio_to_superposition']:.3f}, worst "
               f"{c['worst_ratio']:.3f}, within 1 %: {c['within_1pct']}; monotone in the "
               f"tolerance: {c['monotone_in_tolerance']}")
    return out


if __name__ == "__main__":
    main()
