"""The offline commands stream (issue 22): memory bounded by the look-ahead window, not by
the program; samples and rows the same however the moves arrive; ``check``'s time bound;
progress on a terminal only."""
from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from motion.trajectory import Sampling
from protocol.config import parse_machine
from gcode.interpreter import Interpreter
from gcode.summary import TimeBound
from snapcnc import progress as progress_mod
from snapcnc.progress import ReadProgress
from snapcnc.samples import SampleFile
from planning.stream import PlanStream, plan_program
from tests.conftest import EXAMPLES, ROOT, snapcnc

CFG = parse_machine()


def chords(turns: int, per_turn: int = 360, radius: float = 20.0) -> str:
    """A circle written as short G1 chords, ``turns`` times around."""
    out = ["G21 G90 G64 P0.1", f"G0 X{radius} Y0", "G1 F3000"]
    for i in range(1, turns * per_turn + 1):
        a = 2 * math.pi * i / per_turn
        out.append(f"X{radius * math.cos(a):.4f} Y{radius * math.sin(a):.4f}")
    return "\n".join(out) + "\nM2\n"


def zigzag(lines: int) -> str:
    """Short lines that turn sharply (every corner a stop under tolerance 0)."""
    out = ["G21 G90", "G1 F1200"]
    for i in range(1, lines + 1):
        out.append(f"X{(i % 2) * 2.0:.1f} Y{(i % 40) * 0.5:.1f}")
    return "\n".join(out) + "\nM2\n"


def peak_while_streaming(text: str, **kw) -> int:
    """Peak traced bytes while every placement of ``text`` is made and dropped."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        count = sum(len(p.moves) for p in PlanStream(text, CFG, **kw))
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert count > 0
    return peak


@pytest.mark.parametrize("program, arg, kw", [
    (chords, (2, 8), {"profile": "trapezoid"}),  # the look-ahead
    (chords, (1, 4), {"profile": "trapezoid", "blend": "superposition"}),
    (zigzag, (1000, 4000), {"tolerance": 0.0}),  # exact stops
], ids=["lookahead", "superposition", "exact"])
def test_memory_is_the_window_not_the_program(program, arg, kw):
    small, large = (peak_while_streaming(program(n), **kw) for n in arg)
    # four times the program, about the same memory (the text itself is read whole:
    # a few tens of bytes a line)
    text_growth = len(program(arg[1])) - len(program(arg[0]))
    assert large < 1.3 * small + 2 * text_growth, (small, large)


def test_the_stream_gives_the_plan():
    text = (EXAMPLES / "pocket.ngc").read_text()
    plan = plan_program(text, CFG)
    stream = PlanStream(text, CFG)
    rows, moves = [], []
    for p in stream:
        rows += p.rows
        moves += p.moves
    assert [vars(r) for r in rows] == [vars(r) for r in plan.blocks]
    assert [m.t0 for m in moves] == [m.t0 for m in plan.moves]
    assert stream.cycle_time == plan.cycle_time and stream.fraction == 1.0


def test_plan_json_is_one_document_written_as_it_goes():
    res = snapcnc("plan", str(EXAMPLES / "zigzag.ngc"), "--json")
    assert res.returncode == 0 and res.stderr == ""
    out = json.loads(res.stdout)
    plan = plan_program((EXAMPLES / "zigzag.ngc").read_text(), CFG)
    assert out["blocks"] == [vars(b) for b in plan.blocks]
    assert out["cycle_time"] == plan.cycle_time and out["program"].endswith("zigzag.ngc")
    assert len(res.stdout.splitlines()) >= len(plan.blocks)  # a row a line


def test_a_gcode_error_is_said_before_any_output(tmp_path):
    bad = tmp_path / "bad.ngc"
    bad.write_text("G1 X1 F100\nG1 X2\nG1 X3 Q2\n")
    res = snapcnc("plan", str(bad), "--json", "--samples", "100", "--out",
                  str(tmp_path / "s.npz"))
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr.startswith(f"{bad}:3:")
    assert list(tmp_path.iterdir()) == [bad]


def test_samples_do_not_depend_on_how_the_moves_arrive(monkeypatch):
    monkeypatch.setattr(Sampling, "CHUNK", 1000)  # many chunks
    plan = plan_program((EXAMPLES / "square.ngc").read_text(), CFG)
    t, whole = plan.samples(2000.0)
    s = Sampling(np.zeros(3), 2000.0)
    chunks = []
    for m in plan.moves:  # one by one, as the stream hands them out
        chunks += s.add(m)
    chunks += s.finish(plan.cycle_time)
    assert len(chunks) > 10
    assert np.array_equal(np.concatenate([c[0] for c in chunks]), t)
    assert np.array_equal(np.concatenate([c[1] for c in chunks], axis=2), whole)
    with pytest.raises(ValueError, match="time order"):
        s.add(plan.moves[0])


def test_a_sample_file_appears_whole_or_not_at_all(tmp_path):
    for name in ("a.npz", "a.csv"):
        f = SampleFile(str(tmp_path / name), 100.0)
        f.chunk(np.arange(3.0), np.ones((5, 3, 3)))
        assert not (tmp_path / name).exists()  # written under a temporary name
        f.abort()
    assert list(tmp_path.iterdir()) == []
    f = SampleFile(str(tmp_path / "b.npz"), 100.0)
    state = np.arange(5 * 3 * 4, dtype=float).reshape(5, 3, 4)
    f.chunk(np.arange(4.0), state)
    assert f.close() == {"count": 4, "file": str(tmp_path / "b.npz")}
    data = np.load(tmp_path / "b.npz")
    assert np.array_equal(data["t"], np.arange(4.0))
    assert np.array_equal(data["snap"], state[4].T)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.npz"]


@pytest.mark.parametrize("name", ["arcs", "blend", "butterfly", "move3d", "pocket",
                                  "square", "zigzag"])
def test_the_time_bound_is_a_lower_bound(name):
    text = (EXAMPLES / f"{name}.ngc").read_text()
    bound = TimeBound.of(CFG)
    for block in Interpreter(text).blocks():
        bound.add(block)
    cycle = plan_program(text, CFG).cycle_time
    exact = plan_program(text, CFG, blend="none").cycle_time
    assert 0 < bound.seconds <= cycle and bound.seconds <= exact
    assert bound.seconds > 0.3 * cycle  # and a useful one


def test_progress_is_drawn_on_one_line_and_cleared(monkeypatch):
    out = io.StringIO()
    p = ReadProgress("prog.ngc", True, out, "checking")
    p.show(10, 0.1)  # within the first second: nothing
    assert out.getvalue() == ""
    monkeypatch.setattr(progress_mod, "INTERVAL", 0.0)
    p.next = 0.0
    p.show(500, 0.5)
    text = out.getvalue()
    assert text.startswith("\rchecking prog.ngc: line 500, 50 %,") and "s left" in text
    assert "\n" not in text
    p.clear()
    assert out.getvalue().endswith("\r\x1b[K") and not p.shown
    off = ReadProgress("prog.ngc", False, out)
    off.next = 0.0
    off.show(1, 0.5)
    assert not off.shown


def test_check_with_json_or_not_on_a_terminal_shows_no_progress():
    res = snapcnc("check", str(EXAMPLES / "pocket.ngc"), "--time")
    assert res.returncode == 0 and res.stderr == ""
    assert "planned" in res.stdout


def _killed_part_way(tmp_path, args: list[str], started) -> subprocess.Popen:
    """``snapcnc ARGS`` as a process with its own temporary folder, sent SIGTERM once
    ``started()`` sees its files (at most 60 s); its exit status."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "snapcnc", *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=dict(os.environ, TMPDIR=str(tmp)))
    try:
        deadline = time.monotonic() + 60
        while not started(tmp) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None and started(tmp), "it ended (or never wrote) first"
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc


def _long_program(tmp_path) -> Path:
    from benchmarks.scale import wandering_program
    path = tmp_path / "long.ngc"
    path.write_text(wandering_program(3000))  # about 10 s to plan
    return path


def test_a_killed_spectrum_leaves_no_temporary_files(tmp_path):
    program = _long_program(tmp_path)
    proc = _killed_part_way(tmp_path, ["spectrum", str(program), "--json"],
                            lambda tmp: any(tmp.rglob("a_x.f64")))
    assert proc.returncode == 143, proc.stderr.read()
    assert list((tmp_path / "tmp").iterdir()) == []


def test_a_killed_plan_leaves_no_partial_sample_file(tmp_path):
    program, out = _long_program(tmp_path), tmp_path / "s.csv"
    proc = _killed_part_way(tmp_path, ["plan", str(program), "--json", "--samples", "100",
                                       "--out", str(out)],
                            lambda tmp: (tmp_path / "s.csv.partial").exists())
    assert proc.returncode == 143, proc.stderr.read()
    assert not out.exists() and not (tmp_path / "s.csv.partial").exists()


def test_a_sample_file_that_cannot_be_written_is_said_and_removed(tmp_path):
    """--out where there is no folder, and a --out file past the files' size limit
    (RLIMIT_FSIZE 1 MB: a write past it fails as on a full disk)."""
    import resource
    res = snapcnc("plan", str(EXAMPLES / "square.ngc"), "--samples", "100", "--out",
                  str(tmp_path / "no" / "x.csv"))
    assert res.returncode == 1 and "--out" in res.stderr and "No such file" in res.stderr
    program, out = _long_program(tmp_path), tmp_path / "s.csv"

    def small_files() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))
    res = subprocess.run([sys.executable, "-m", "snapcnc", "plan", str(program), "--json",
                          "--samples", "1000", "--out", str(out)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300, preexec_fn=small_files)
    assert res.returncode == 1 and "File too large" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists() and not (tmp_path / "s.csv.partial").exists()
