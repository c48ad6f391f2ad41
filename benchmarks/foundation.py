"""Foundation benchmarks: planning per 3-D line, evaluation rate, a 1,000-move program end to end.

    python -m benchmarks.foundation [--moves 1000] [--json]

Prints the machine it ran on.  Timings are measurements, not test assertions.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import report
from motion.moves import plan_line
from motion.profiles import Limits
from motion.trajectory import TimedMove
from execution.stepper import Stepper

PATH = Limits(50, 1500, 5000, 60000)
AXES = [PATH] * 3
ROOT = Path(__file__).resolve().parents[1]


def random_points(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = np.round(rng.uniform([-100, -100, -40], [100, 100, 40], size=(n + 1, 3)), 3)
    pts[0] = 0
    return pts


def bench_planning(n: int = 5000) -> dict:
    pts = random_points(n)
    out = {}
    for order, name in ((2, "trapezoid"), (3, "jerk"), (4, "snap")):
        t0 = time.perf_counter()
        for a, b in zip(pts, pts[1:]):
            plan_line(a, b, order, PATH, AXES, 40.0)
        out[name] = (time.perf_counter() - t0) / n * 1e6
    return {"us_per_line": out}


def bench_evaluation(samples: int = 2_000_000) -> dict:
    pts = random_points(200)
    st = Stepper(np.zeros(3), np.array([160.0] * 3), 125e-6)
    t = 0.0
    for a, b in zip(pts, pts[1:]):
        m = plan_line(a, b, 4, PATH, AXES, 40.0)
        st.add(TimedMove(t, m))
        t += m.duration
    n = min(samples, st.remaining())
    t0 = time.perf_counter()
    st.produce(n)
    dt = time.perf_counter() - t0
    return {"stepper_samples_per_s": n / dt, "samples": n}


def bench_end_to_end(moves: int) -> dict:
    pts = random_points(moves, seed=2)
    lines = ["(benchmark: random 3-D moves)", "G21 G90 G1 F2400"]
    lines += [f"X{x:.3f} Y{y:.3f} Z{z:.3f}" for x, y, z in pts[1:]]
    lines.append("M30")
    with tempfile.TemporaryDirectory() as tmp:
        prog = Path(tmp) / "bench.ngc"
        prog.write_text("\n".join(lines) + "\n")
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-m", "snapcnc", "run", str(prog),
                              "--speed", "max", "--json"], cwd=ROOT, capture_output=True,
                             text=True)
        total = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"end-to-end run failed:\n{res.stderr}")
    s = json.loads(res.stdout)
    return {"moves": moves, "cycle_time_s": s["cycle_time"], "job_wall_s": s["wall_time"],
            "command_wall_s": total, "faster_than_real_time": s["cycle_time"] / s["wall_time"],
            "frames": s["frames_sent"], "completed": s["completed"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    result = {"planning": bench_planning(), "evaluation": bench_evaluation(),
              "end_to_end": bench_end_to_end(args.moves)}
    report(result, args.json, render)


def render(result: dict) -> list[str]:
    out = [f"planning a 3-D line ({k}): {v:.1f} µs"
           for k, v in result["planning"]["us_per_line"].items()]
    out.append(f"evaluation + quantization: {result['evaluation']['stepper_samples_per_s']:.3g}"
               " samples/s (x, v, a, j, snap on 3 axes)")
    e = result["end_to_end"]
    out.append(f"{e['moves']}-move program, fast mode, all processes: cycle "
               f"{e['cycle_time_s']:.1f} s, job wall {e['job_wall_s']:.2f} s -> "
               f"{e['faster_than_real_time']:.0f}x real time ({e['frames']} frames; whole "
               f"command incl. start/stop {e['command_wall_s']:.2f} s)")
    return out


if __name__ == "__main__":
    main()
