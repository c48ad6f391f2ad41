"""Simulated machine benchmarks: the plant's fast-mode rate, and the thesis's Tables 3 and 4.

    python -m benchmarks.machine [--rate] [--tables [--machine M.toml]] [--entries N] [--json]

``--rate``: entries per second through the machine core (ring handshake, plant, encoders
at 1 kHz, limit switches) in 512-entry gulps, as the coprocessor's loop feeds it at
``--speed max``.  ``--tables``: the butterfly and the pocket with the three profiles at
Table 2 limits through the real processes (``snapcnc run --speed max --json``): cycle
time, contour error RMS and max, tracking error (the thesis's measure), corner error area
and the computation time of the offline plan (interpreter, planner, blender), beside the
published values.  Prints the machine it ran on; timings are measurements.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import report
from hardware_sim.machine import Machine
from services.hardware_sim.service import machine_spec
from protocol import frames
from protocol.config import load_machine, parse_machine
from planning.stream import plan_program

ROOT = Path(__file__).resolve().parents[1]
PROFILES = ("trapezoid", "jerk", "snap")
PUBLISHED = {  # spec/EXPERIMENTS.md T3, T4: cycle s, RMS µm, max µm, compute ms, area mm²
    "butterfly": {"trapezoid": (30.009, 24.3, 53.4, 312, None),
                  "jerk": (37.438, 19.6, 47.5, 636, None),
                  "snap": (39.612, 19.2, 45.5, 743, None)},
    "pocket": {"trapezoid": (10.336, 16.4, 37.2, 119, 0.0045),
               "jerk": (12.198, 14.5, 31.9, 257, 0.0031),
               "snap": (14.521, 13.4, 31.9, 273, 0.0025)},
}


def bench_rate(entries: int) -> dict:
    """Entries/s through the machine core, 512 at a time, with encoders on."""
    cfg = parse_machine("[axes.x]\ntravel_min = -1e6\ntravel_max = 1e6\n"
                        "[axes.y]\ntravel_min = -1e6\ntravel_max = 1e6\n")
    m = Machine(machine_spec(cfg))
    rng = np.random.default_rng(1)
    speed = np.interp(np.arange(entries), np.linspace(0, entries, 64),
                      rng.uniform(-1.0, 1.0, 64))  # up to 50 mm/s, smoothly varying
    pos = np.rint(np.cumsum(np.stack([speed, -speed, 0 * speed]), axis=1))
    steps = np.diff(np.concatenate((np.zeros((3, 1)), pos), axis=1), axis=1)
    ring = m.ring
    data = frames.motion_entries(steps.astype(np.int16))
    t0 = time.perf_counter()
    for lo in range(0, entries, ring.free or 1):
        n = min(ring.free, entries - lo)
        m.write(data[lo:lo + n])
        m.run(n)
    dt = time.perf_counter() - t0
    return {"entries": entries, "entries_per_s": entries / dt,
            "real_time_factor": entries * cfg.control_period / dt,
            "illegal_transitions": m.illegal}


def _run(program: Path, profile: str, machine: str | None) -> dict:
    extra = ["--machine", machine] if machine else []
    res = subprocess.run([sys.executable, "-m", "snapcnc", "run", str(program),
                          "--speed", "max", "--json", "--profile", profile, *extra], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    if res.returncode not in (0, 1) or not res.stdout.strip():
        raise RuntimeError(f"{program.name} {profile}: {res.stderr.strip()}")
    return json.loads(res.stdout)


def bench_tables(machine: str | None = None) -> dict:
    cfg = load_machine(machine)
    rows = []
    for name in ("butterfly", "pocket"):
        program = ROOT / "examples" / f"{name}.ngc"
        text = program.read_text()
        for profile in PROFILES:
            t0 = time.perf_counter()
            plan_program(text, cfg, profile)
            compute = time.perf_counter() - t0
            s = _run(program, profile, machine)
            c = s["contour"]
            rows.append({"program": name, "profile": profile, "completed": s["completed"],
                         "cycle_time": s["cycle_time"], "compute_s": compute,
                         "contour_rms_um": c["contour"]["rms"] * 1e3,
                         "contour_max_um": c["contour"]["max"] * 1e3,
                         "tracking_rms_um": c["tracking"]["rms"] * 1e3,
                         "tracking_max_um": c["tracking"]["max"] * 1e3,
                         "corner_area_mm2": c["corner_area_mean"], "corners": c["corners"],
                         "illegal": s["illegal_transitions"],
                         "published": PUBLISHED[name][profile]})
    return {"tables": rows}


def render(r: dict) -> list[str]:
    out = []
    if "entries_per_s" in r:
        out.append(f"machine core: {r['entries_per_s'] / 1e6:.2f} M entries/s "
                   f"({r['real_time_factor']:.0f}x real time) over {r['entries']:,} entries, "
                   f"{r['illegal_transitions']} illegal transitions")
    if "tables" in r:
        out.append("program   profile    cycle s (pub)     contour RMS/max µm  "
                   "tracking RMS/max µm (pub)   corner area mm² (pub)  compute ms (pub)")
        for row in r["tables"]:
            p = row["published"]
            area = f"{row['corner_area_mm2']:.4f}" + (f" ({p[4]:.4f})" if p[4] else "")
            out.append(f"{row['program']:9} {row['profile']:9} {row['cycle_time']:7.3f} "
                       f"({p[0]:.3f})  {row['contour_rms_um']:6.2f} / {row['contour_max_um']:6.2f}"
                       f"     {row['tracking_rms_um']:5.1f} / {row['tracking_max_um']:5.1f} "
                       f"({p[1]} / {p[2]})   {area:22} {row['compute_s'] * 1e3:7.1f} ({p[3]})")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", action="store_true", help="the machine core's entries/s")
    ap.add_argument("--tables", action="store_true", help="thesis Tables 3 and 4")
    ap.add_argument("--entries", type=int, default=4_000_000)
    ap.add_argument("--machine", help="machine TOML for --tables (default: the thesis's)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    both = not (args.rate or args.tables)
    result: dict = {}
    if args.rate or both:
        result.update(bench_rate(args.entries))
    if args.tables or both:
        result.update(bench_tables(args.machine))
    report(result, args.json, render)
    return 0


if __name__ == "__main__":
    sys.exit(main())
