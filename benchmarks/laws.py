"""µs per planned move for each law (motion.families): the 1-D law alone, and a whole
3-D line (eq. 4.1 limits and the law) as the planner plans it; random lengths
0.01–100 mm at the thesis's Table 2 limits.  The Hermite and law peaks are computed
once per law (and K) and cached, as in a running planner: the first move's cost is
reported apart.

    python -m benchmarks.laws [--moves N] [--json]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from benchmarks.common import report
from motion.families import plan_1d
from motion.moves import plan_line
from motion.profiles import Limits

LAWS = ("trapezoid", "jerk", "snap", "poly5", "poly7", "poly9", "hermite3", "hermite3:6")
PATH = Limits(50.0, 1500.0, 5000.0, 60000.0)
AXES = [PATH] * 3


def _time(fn, args: list) -> list[float]:
    out = []
    for a in args:
        t0 = time.perf_counter()
        fn(*a)
        out.append((time.perf_counter() - t0) * 1e6)
    return out


def run(n: int, seed: int = 7) -> dict:
    rng = np.random.default_rng(seed)
    lengths = 10 ** rng.uniform(-2, 2, n)
    ends = rng.normal(size=(n, 3))
    ends *= (lengths / np.linalg.norm(ends, axis=1))[:, None]
    rows = {}
    for law in LAWS:
        first = _time(plan_1d, [(law, 1.2345, PATH)])[0]
        one_d = _time(plan_1d, [(law, float(x), PATH) for x in lengths])
        line = _time(plan_line, [(np.zeros(3), e, law, PATH, AXES, 40.0) for e in ends])
        rows[law] = {"first_us": first, "1d_median_us": statistics.median(one_d),
                     "1d_p99_us": float(np.percentile(one_d, 99)),
                     "line_median_us": statistics.median(line),
                     "line_p99_us": float(np.percentile(line, 99))}
    return {"moves": n, "laws": rows}


def render(r: dict) -> list[str]:
    out = [f"{r['moves']} random moves per law (0.01-100 mm, Table 2 limits); µs per move",
           "law          first   1-D median   1-D p99   3-D line median   line p99"]
    for law, x in r["laws"].items():
        out.append(f"{law:<11} {x['first_us']:7.0f}   {x['1d_median_us']:9.1f}  "
                   f"{x['1d_p99_us']:8.1f}   {x['line_median_us']:15.1f}  "
                   f"{x['line_p99_us']:8.1f}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=2000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    report(run(args.moves), args.json, render)


if __name__ == "__main__":
    main()
