"""Interpreter benchmarks: lines/s, peak memory while streaming, first block over the bus.

    python -m benchmarks.interpreter [--corpus DIR] [--json]

Reads LinuxCNC's programs from the corpus (default ../shared/corpus/linuxcnc); the
first-block latency runs the real interpreter process on a loopback bus.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time
import tracemalloc
from pathlib import Path

from benchmarks.common import report
from gcode.interpreter import Interpreter, Options

ROOT = Path(__file__).resolve().parents[1]


def lines_per_second(path: Path, repeat: int = 3) -> dict:
    text = path.read_text()
    n = text.count("\n") + 1
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        blocks = sum(1 for _ in Interpreter(text, Options(file=str(path))).blocks())
        best = min(best, time.perf_counter() - t0)
    return {"file": path.name, "lines": n, "blocks": blocks, "seconds": best,
            "lines_per_s": n / best}


def check_rate(path: Path) -> dict:
    """What ``snapcnc check`` does per line (the interpreter, the summary and the time
    bound), in this process: lines/s."""
    from gcode.summary import ProgramSummary, TimeBound
    from protocol.config import parse_machine
    text = path.read_text()
    summary, bound = ProgramSummary(), TimeBound.of(parse_machine())
    t0 = time.perf_counter()
    for block in Interpreter(text, Options(file=str(path))).check(runs=True):
        summary.add(block)
        bound.add(block)
    seconds = time.perf_counter() - t0
    return {"file": path.name, "lines": text.count("\n") + 1, "seconds": seconds,
            "lines_per_s": (text.count("\n") + 1) / seconds}


def check_command(lines: int = 1_000_000) -> dict:
    """``snapcnc check`` as a user runs it, a process of its own (Python's start
    included), on ``lines`` plain G1 lines (benchmarks.scale's wandering curve); and
    rs274 on the same file where it is installed. Wall seconds, best of two."""
    import tempfile
    from benchmarks.scale import write_program
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plain.ngc"
        write_program(path, lines)
        best = float("inf")
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "snapcnc", "check", str(path)], cwd=ROOT,
                           check=True, capture_output=True)
            best = min(best, time.perf_counter() - t0)
        rs = rs274_rate(path)
    total = lines + 3  # (the program's header and M2)
    return {"lines": total, "seconds": best, "lines_per_s": total / best,
            "rs274_lines_per_s": rs["lines_per_s"] if rs else None}


def rs274_rate(path: Path) -> dict | None:
    """LinuxCNC's rs274 on the same file (its canonical calls to a pipe): lines/s, where
    it is installed."""
    import shutil
    import tempfile
    rs274 = shutil.which("rs274")
    if rs274 is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        var, tbl = Path(tmp) / "p.var", Path(tmp) / "t.tbl"
        var.write_text("")
        tbl.write_text("T1 P1 Z0 D0 ;\n")
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run([rs274, "-g", "-b", "-v", str(var), "-t", str(tbl),
                            str(path.resolve())], capture_output=True, cwd=tmp,
                           env={"HOME": tmp, "PATH": "/usr/bin:/bin"}, timeout=600)
            best = min(best, time.perf_counter() - t0)
    lines = path.read_text().count("\n") + 1
    return {"file": path.name, "lines": lines, "seconds": best, "lines_per_s": lines / best}


def _peak(text: str, file: str) -> int:
    """Peak Python allocation while streaming every block of ``text``."""
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for _ in Interpreter(text, Options(file=file)).blocks():
        pass
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    return peak


def peak_memory(path: Path) -> dict:
    """Peak allocation for the whole file and for its first half: bounded, not growing."""
    text = path.read_text()
    half = text[: text.index("\n", len(text) // 2) + 1]
    return {"file": path.name, "bytes": len(text), "peak_bytes": _peak(text, str(path)),
            "peak_bytes_half_file": _peak(half, str(path))}


def first_block_latency(lines: int = 100_000) -> dict:
    """Time from the load request to the first block on the bus, real process."""
    from protocol import keys, messages
    from protocol.bus import Node, free_endpoint
    from protocol.config import parse_machine
    from protocol.messages import Block, LoadProgram
    cfg = parse_machine()
    endpoint = free_endpoint()
    text = "G21 G90 G1 F600\n" + "".join(f"X{i % 100} Y{(i * 7) % 50}\n" for i in range(lines))
    proc = subprocess.Popen([sys.executable, "-m", "services.interpreter", "--endpoint",
                             endpoint], cwd=ROOT, stderr=subprocess.DEVNULL)
    got = threading.Event()
    stamp = {}
    try:
        # stand in for the planner: credit item 0 so the stream starts, note the first block
        with Node("planner", cfg, endpoint, listen=True) as node:
            credit = node.declare_publisher(keys.credit(cfg.name, "blocks"))

            def on_item(sample):
                msg = messages.decode(sample.payload.to_bytes())
                if msg.seq == 0:
                    credit.put(messages.encode(messages.Credit(msg.job, 1)))
                elif isinstance(msg, Block) and not got.is_set():
                    stamp["t"] = time.perf_counter()
                    got.set()
            node.subscribe(keys.stream(cfg.name, "blocks"), on_item)
            node.announce()
            node.wait_alive(["interpreter"], 30)
            time.sleep(0.5)
            t0 = time.perf_counter()
            node.request("interpreter", "load", LoadProgram(1, "long", text, speed=0.0))
            got.wait(10)
            latency = stamp["t"] - t0
    finally:
        proc.terminate()
        proc.wait(10)
    return {"lines": lines, "first_block_ms": latency * 1e3}


RUNAWAY = {  # loops that never end: how soon each is refused
    "o1 while [1], empty": "o1 while [1]\no1 endwhile\nM2\n",
    "o1 while [1], back and forth": "G21 F600\no1 while [1]\nG1 X1\nG1 X0\no1 endwhile\nM2\n",
    "o1 while [1], #1 counting": "o1 while [1]\n#1=[#1+1]\no1 endwhile\nM2\n",
}


def runaway_loops(rs274_timeout: float = 5.0) -> list[dict]:
    """CPU time to the refusal of each loop in ``RUNAWAY`` (a constant condition and no
    way out, or a pass that changes nothing: at once), and what LinuxCNC's ``rs274``
    does with it within ``rs274_timeout`` s where it is installed (it has no bound)."""
    import shutil
    import tempfile
    rs274 = shutil.which("rs274")
    out = []
    for name, text in RUNAWAY.items():
        t0 = time.process_time()
        try:
            for _ in Interpreter(text).blocks():
                pass
            result = "ended"
        except Exception as exc:  # the refusal is the result
            result = str(exc).split(": ", 1)[-1]
        row = {"loop": name, "cpu_s": time.process_time() - t0, "result": result}
        if rs274:
            with tempfile.TemporaryDirectory() as tmp:
                prog, var, tbl = (Path(tmp) / n for n in ("p.ngc", "p.var", "t.tbl"))
                prog.write_text(text)
                var.write_text("")
                tbl.write_text("T1 P1 Z0 D0 ;\n")
                t1 = time.perf_counter()
                try:
                    subprocess.run([rs274, "-g", "-b", "-v", str(var), "-t", str(tbl),
                                    str(prog)], capture_output=True, timeout=rs274_timeout,
                                   cwd=tmp, env={"HOME": tmp, "PATH": "/usr/bin:/bin"})
                    row["rs274"] = f"ended in {time.perf_counter() - t1:.2f} s"
                except subprocess.TimeoutExpired:
                    row["rs274"] = f"still running after {rs274_timeout:g} s (stopped)"
        out.append(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, default=ROOT.parent / "shared/corpus/linuxcnc")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    perf = args.corpus / "trajectory-planner/performance"
    res = {"contour": lines_per_second(perf / "contour.ngc"),
           "arcspiral": lines_per_second(args.corpus / "nc_files/arcspiral.ngc"),
           "stellabee1": lines_per_second(perf / "stellabee1.ngc", repeat=1),
           "check": [check_rate(perf / "contour.ngc"), check_rate(perf / "stellabee1.ngc")],
           "rs274": [r for r in (rs274_rate(perf / "contour.ngc"),
                                 rs274_rate(perf / "stellabee1.ngc")) if r],
           "check_command": check_command(),
           "memory": peak_memory(perf / "stellabee1.ngc"),
           "first_block": first_block_latency(),
           "runaway": runaway_loops()}
    report(res, args.json, render)


def render(res: dict) -> list[str]:
    out = [f"{r['file']}: {r['lines']} lines, {r['blocks']} blocks in {r['seconds']:.3f} s "
           f"= {r['lines_per_s']:,.0f} lines/s"
           for r in (res["contour"], res["arcspiral"], res["stellabee1"])]
    out += [f"snapcnc check's work, {r['file']}: {r['lines_per_s']:,.0f} lines/s"
            for r in res["check"]]
    out += [f"LinuxCNC's rs274, {r['file']}: {r['lines_per_s']:,.0f} lines/s"
            for r in res["rs274"]]
    cc = res["check_command"]
    out.append(f"`snapcnc check` (a process) on {cc['lines']:,} plain lines: {cc['seconds']:.2f} s "
               f"= {cc['lines_per_s']:,.0f} lines/s" + (
                   f"; rs274 {cc['rs274_lines_per_s']:,.0f} lines/s"
                   if cc["rs274_lines_per_s"] else ""))
    mem = res["memory"]
    out.append(f"{mem['file']} ({mem['bytes'] / 1e6:.1f} MB): peak allocation while streaming "
               f"{mem['peak_bytes'] / 1e3:.0f} kB (half the file: "
               f"{mem['peak_bytes_half_file'] / 1e3:.0f} kB)")
    out.append(f"first block of a {res['first_block']['lines']:,}-line program on the bus: "
               f"{res['first_block']['first_block_ms']:.1f} ms after the load request")
    for r in res["runaway"]:
        out.append(f"{r['loop']}: refused in {r['cpu_s']:.3f} CPU s ({r['result']})"
                   + (f"; rs274: {r['rs274']}" if "rs274" in r else ""))
    return out


if __name__ == "__main__":
    main()
