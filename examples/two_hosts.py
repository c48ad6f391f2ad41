"""Run a program with the machine split across two hosts — two network namespaces on
this machine joined by a veth pair — through a zenoh router, and compare its job report
with the same program on one host (needs root: ``ip netns``).

    python examples/two_hosts.py PROGRAM [--speed 1] [--json]

Host A (namespace ``snc<pid>a``, 10.213.N.1): ``snapcnc router`` and ``snapcnc up --only
executor,hardware_sim``; host B (``snc<pid>b``, 10.213.N.2): ``snapcnc up --only
interpreter,planner,blender`` and ``snapcnc ctl run PROGRAM``.  Both hosts' machine file
says only ``bus.mode = "client"`` and ``bus.endpoint = "tcp/10.213.N.1:7447"``: nothing
else changes.  The addresses exist only inside the two namespaces, which are deleted
at the end; the one-host run is on loopback.  Exit 0 when both runs complete with the
same outcome (steps, encoder counts, cycle time, frames, limits).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAME = ("completed", "cycle_time", "frames_sent", "frames_received", "final_steps",
        "encoder_counts", "max_abs", "violations", "underruns", "machine_time")


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True)


def snapcnc(ns: str | None, *args: str, **kw) -> subprocess.Popen:
    prefix = ["ip", "netns", "exec", ns] if ns else []
    env = {k: v for k, v in os.environ.items() if k != "SNAPCNC_ENDPOINT"}  # the file's
    return subprocess.Popen([*prefix, sys.executable, "-m", "snapcnc", *args],
                            cwd=ROOT, stdin=subprocess.DEVNULL, text=True, env=env,
                            start_new_session=True, **kw)


def stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def run_program(ns: str | None, program: str, speed: str, machine: Path) -> dict:
    res = snapcnc(ns, "ctl", "run", program, "--json", "--speed", speed, "--machine",
                  str(machine),
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = res.communicate(timeout=600)
    if res.returncode != 0:
        raise RuntimeError(f"ctl run failed ({res.returncode}): {err.strip()}")
    return json.loads(out)


def wait_up(proc: subprocess.Popen, timeout: float = 60) -> None:
    """Until ``snapcnc up`` prints that its processes are alive."""
    deadline = time.monotonic() + timeout
    line = proc.stdout.readline()
    if "snapcnc up:" not in line or time.monotonic() > deadline:
        raise RuntimeError(f"snapcnc up did not start: {line!r}")


def split_run(program: str, speed: str, tmp: Path) -> dict:
    tag = f"snc{os.getpid() % 100000}"
    a, b, n = f"{tag}a", f"{tag}b", os.getpid() % 250 + 1
    ip_a, ip_b = f"10.213.{n}.1", f"10.213.{n}.2"
    machine = tmp / "two_hosts.toml"
    machine.write_text(f'[bus]\nmode = "client"\nendpoint = "tcp/{ip_a}:7447"\n')
    procs: list[subprocess.Popen] = []
    try:
        sh("ip", "netns", "add", a)
        sh("ip", "netns", "add", b)
        sh("ip", "link", "add", f"{tag}a0", "netns", a, "type", "veth", "peer",
           "name", f"{tag}b0", "netns", b)
        for ns, dev, addr in ((a, f"{tag}a0", ip_a), (b, f"{tag}b0", ip_b)):
            sh("ip", "-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        procs.append(snapcnc(a, "router", "--listen", f"tcp/{ip_a}:7447",
                             "--machine", str(machine), stdout=subprocess.DEVNULL))
        for ns, only in ((a, "executor,hardware_sim"), (b, "interpreter,planner,blender")):
            procs.append(snapcnc(ns, "up", "--only", only, "--machine", str(machine),
                                 stdout=subprocess.PIPE))
            wait_up(procs[-1])
        return run_program(b, program, speed, machine)
    finally:
        stop(procs)
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def one_host_run(program: str, speed: str, tmp: Path) -> dict:
    with socket.socket() as s:  # a free loopback port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    machine = tmp / "one_host.toml"
    machine.write_text(f'[bus]\nendpoint = "tcp/127.0.0.1:{port}"\n')
    up = snapcnc(None, "up", "--machine", str(machine), stdout=subprocess.PIPE)
    try:
        wait_up(up)
        return run_program(None, program, speed, machine)
    finally:
        stop([up])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("program")
    ap.add_argument("--speed", default="1", help="machine clock: 1 real time, 0 max")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    program = str(Path(args.program).resolve())
    with tempfile.TemporaryDirectory(prefix="snapcnc-hosts-") as tmp:
        t0 = time.monotonic()
        split = split_run(program, args.speed, Path(tmp))
        t1 = time.monotonic()
        one = one_host_run(program, args.speed, Path(tmp))
        t2 = time.monotonic()
    diff = {k: (split.get(k), one.get(k)) for k in SAME if split.get(k) != one.get(k)}
    out = {"program": args.program, "speed": args.speed, "same": not diff,
           "differences": diff, "two_hosts_wall_s": round(t1 - t0, 2),
           "one_host_wall_s": round(t2 - t1, 2),
           **{k: split.get(k) for k in SAME}}
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{args.program}: two hosts {'the same as' if not diff else 'DIFFERENT from'} "
              f"one host: completed {split['completed']}, cycle {split['cycle_time']:.4f} s, "
              f"steps {split['final_steps']}, encoders {split['encoder_counts']}, "
              f"frames {split['frames_sent']}; wall {out['two_hosts_wall_s']} s (both "
              f"hosts, setup included) vs {out['one_host_wall_s']} s"
              + (f"; differences: {diff}" if diff else ""))
    return 0 if not diff and split["completed"] else 1


if __name__ == "__main__":
    sys.exit(main())
