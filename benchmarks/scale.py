"""Scale: time and peak memory of ``snapcnc plan``, ``check``, ``spectrum`` on N-line programs.

    python -m benchmarks.scale [--lines 10000,100000,1000000] [--json]

The programs are N short G1 lines (0.2–2 mm, F1200) along a wandering 3-D curve, made
here (seeded): the case of a CAM finish pass. Each command runs as its own process;
its peak resident memory is the kernel's (``wait4``'s ``ru_maxrss``), its time the CPU
time it used.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import report

ROOT = Path(__file__).resolve().parents[1]
BOX = np.array([100.0, 100.0, 40.0])  # mm: the curve turns back inside ±BOX


def wandering_program(lines: int, seed: int = 1) -> str:
    """``lines`` G1 moves of 0.2–2 mm at F1200, each turning by up to 25° from the last,
    steered back inside ±BOX (the thesis machine's travel is ±150, ±150, ±50)."""
    rng = np.random.default_rng(seed)
    pos = np.zeros(3)
    heading = np.array([1.0, 0.0, 0.0])
    out = ["G21 G90", "G1 F1200"]
    lengths = rng.uniform(0.2, 2.0, lines)
    kicks = rng.normal(0.0, 0.2, (lines, 3))
    for length, kick in zip(lengths, kicks):
        heading = heading + kick - 0.5 * np.clip(pos / BOX, -1.0, 1.0) ** 3
        heading /= np.linalg.norm(heading)
        pos = pos + length * heading
        out.append(f"X{pos[0]:.4f} Y{pos[1]:.4f} Z{pos[2]:.4f}")
    out.append("M2")
    return "\n".join(out) + "\n"


def _high_water_kb(pid: int) -> int:
    """The process's peak resident memory so far (``VmHWM``: its own, from its exec on)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def measure(command: list[str]) -> dict:
    """Run ``command`` (output discarded): its CPU seconds, wall seconds and peak RSS.
    The peak is read from /proc while it runs: ``wait4``'s ``ru_maxrss`` would count
    this process's memory too, which the child had until its exec."""
    t0 = time.monotonic()
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            cwd=ROOT)
    peak = 0
    while True:
        peak = max(peak, _high_water_kb(proc.pid))
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        time.sleep(0.02)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    return {"rc": proc.returncode, "cpu_s": usage.ru_utime + usage.ru_stime,
            "wall_s": time.monotonic() - t0, "peak_mb": peak / 1024,
            "error": err.strip()[-400:]}


def write_program(path: Path, lines: int) -> None:
    """The program made in a process of its own (so this one stays small)."""
    code = ("import sys; from benchmarks.scale import wandering_program; "
            "open(sys.argv[1], 'w').write(wandering_program(int(sys.argv[2])))")
    subprocess.run([sys.executable, "-c", code, str(path), str(lines)], cwd=ROOT,
                   check=True)


COMMANDS = {
    "plan": ["plan", "--json"],  # blending within the machine's tolerance (0.1 mm)
    "plan --tolerance 0": ["plan", "--json", "--tolerance", "0"],
    "check": ["check", "--json"],
    "check --time": ["check", "--json", "--time"],
    "spectrum": ["spectrum", "--json"],
    "plan --samples --out": ["plan", "--json", "--samples", "100", "--out", "{tmp}/samples.csv"],
}


def run(sizes: list[int], commands: list[str]) -> dict:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            path = Path(tmp) / f"wander_{n}.ngc"
            write_program(path, n)
            for name in commands:
                argv = [a.replace("{tmp}", tmp) for a in COMMANDS[name]]
                cmd = [sys.executable, "-m", "snapcnc", argv[0], str(path), *argv[1:]]
                rows.append({"lines": n, "command": name, **measure(cmd)})
                out = Path(tmp) / "samples.csv"
                if out.exists():  # (the file --out wrote: its size, then gone)
                    rows[-1]["out_mb"] = out.stat().st_size / 1e6
                    out.unlink()
    return {"rows": rows}


def render(result: dict) -> list[str]:
    out = [f"{'lines':>9} {'command':<20} {'cpu s':>9} {'wall s':>9} {'peak MB':>8} "
           f"{'µs/line':>8}  rc"]
    for r in result["rows"]:
        out.append(f"{r['lines']:9d} {r['command']:<20} {r['cpu_s']:9.2f} {r['wall_s']:9.2f} "
                   f"{r['peak_mb']:8.1f} {r['cpu_s'] / r['lines'] * 1e6:8.1f}  {r['rc']}"
                   + (f"  (wrote {r['out_mb']:,.1f} MB)" if "out_mb" in r else "")
                   + (f"  {r['error']}" if r["rc"] else ""))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", default="10000,100000,1000000",
                    help="program sizes, comma-separated (10000,100000,1000000)")
    ap.add_argument("--commands", default=",".join(COMMANDS),
                    help=f"which commands ({','.join(COMMANDS)})")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.lines.split(",") if s]
    commands = [c for c in args.commands.split(",") if c]
    unknown = [c for c in commands if c not in COMMANDS]
    if unknown or not sizes or min(sizes) < 1:
        ap.error(f"unknown command {unknown}" if unknown else "--lines must be positive")
    report(run(sizes, commands), args.json, render)
    return 0


if __name__ == "__main__":
    sys.exit(main())
