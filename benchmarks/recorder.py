"""Recorder benchmark: what recording costs a fast-mode run, and what it writes.

    python -m benchmarks.recorder [--program examples/butterfly.ngc] [--runs 3] [--json]

Runs the program at ``--speed max`` through all processes, alternately without and with
``--record``, and reports the wall times (load to report), the slow-down of the median,
the recorder's throughput over the run (messages/s, MB/s of payload) and the file size per
minute of machine time.  Prints the machine it ran on; timings are measurements.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.common import report
from protocol.recording import read

ROOT = Path(__file__).resolve().parents[1]


def _run(program: Path, record: Path | None) -> dict:
    cmd = [sys.executable, "-m", "snapcnc", "run", str(program), "--speed", "max",
           "--json"] + (["--record", str(record)] if record else [])
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    if res.returncode != 0:
        raise RuntimeError(res.stderr.strip() or res.stdout[-400:])
    return json.loads(res.stdout)


def bench(program: Path, runs: int) -> dict:
    plain, recorded, stats = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            plain.append(_run(program, None)["wall_time"])
            path = Path(tmp) / f"run{i}.mcap"
            s = _run(program, path)
            recorded.append(s["wall_time"])
            _, records = read(path)
            span = (records[-1].wall_time - records[0].wall_time) / 1e9  # (wall)
            payload = sum(len(r.payload) for r in records)
            stats.append({"messages": len(records), "payload_bytes": payload,
                          "file_bytes": path.stat().st_size, "span_s": span,
                          "cycle_time": s["cycle_time"]})
    last = stats[-1]
    return {"program": str(program), "runs": runs, "wall_plain_s": plain,
            "wall_recorded_s": recorded,
            "slowdown": statistics.median(recorded) / statistics.median(plain) - 1,
            "messages": last["messages"],
            "messages_per_s": last["messages"] / last["span_s"],
            "payload_mb_per_s": last["payload_bytes"] / last["span_s"] / 1e6,
            "file_mb": last["file_bytes"] / 1e6,
            "file_mb_per_machine_minute": last["file_bytes"] / 1e6 / (last["cycle_time"] / 60),
            "cycle_time": last["cycle_time"]}


def render(r: dict) -> list[str]:
    return [f"{Path(r['program']).name} at --speed max ({r['cycle_time']:.1f} s of machine "
            f"time), {r['runs']} runs each:",
            f"  wall without recording {', '.join(f'{w:.2f}' for w in r['wall_plain_s'])} s; "
            f"with {', '.join(f'{w:.2f}' for w in r['wall_recorded_s'])} s: "
            f"median slow-down {r['slowdown'] * 100:+.1f} %",
            f"  recorder: {r['messages']:,} messages, {r['messages_per_s']:,.0f} messages/s, "
            f"{r['payload_mb_per_s']:.2f} MB/s of payload",
            f"  file {r['file_mb']:.2f} MB: {r['file_mb_per_machine_minute']:.2f} MB per "
            "minute of machine time"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--program", default=str(ROOT / "examples" / "butterfly.ngc"))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    report(bench(Path(args.program), args.runs), args.json, render)
    return 0


if __name__ == "__main__":
    sys.exit(main())
