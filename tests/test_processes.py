"""Separate OS processes on a real zenoh bus on loopback: runs, scripts, bad input, deaths."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from protocol import frames, keys, messages
from protocol.bus import Node
from protocol.config import parse_machine
from protocol.messages import ErrorReply, Event, JobReport, LoadProgram
from gcode.blocks import MOTION
from gcode.interpreter import Interpreter
from tests.conftest import EXAMPLES, ROOT, pid_of, processes_using, snapcnc

pytestmark = pytest.mark.integration
CFG = parse_machine()


def _programmed_end(path) -> np.ndarray:
    moves = [b for b in Interpreter(path.read_text()).blocks() if isinstance(b, MOTION)]
    return np.array(moves[-1].end)


@pytest.mark.parametrize("name, profile", [("square.ngc", "snap"), ("move3d.ngc", "jerk"),
                                           ("arcs.ngc", "trapezoid")])
def test_run_reaches_the_programmed_end_exactly(endpoint, name, profile):
    res = snapcnc("run", str(EXAMPLES / name), "--json", "--speed", "max", "--profile",
                  profile, env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["completed"] and s["violations"] == [] and s["error"] is None
    assert s["profile"] == profile
    end = _programmed_end(EXAMPLES / name)
    steps = [s["final_position"]["steps"][a] for a in "xyz"]
    assert steps == np.rint(end * 160).astype(int).tolist()
    for axis, count in s["final_position"]["encoder_counts"].items():
        assert abs(count - s["final_position"]["steps"][axis]) <= 1
    assert s["frames_sent"] == s["frames_received"] > 0
    limits = {"v": 50, "a": 1500, "j": 5000, "d": 60000}
    assert s["limited"] == list(limits)[:{"trapezoid": 2, "jerk": 3, "snap": 4}[profile]]
    for name in s["limited"]:
        assert 0 < max(s["max_abs"][name].values()) <= limits[name] * (1 + 1e-6)
    assert processes_using(endpoint) == []


def test_unsupported_word_exits_naming_line_and_column(endpoint, tmp_path):
    prog = tmp_path / "bad.ngc"
    prog.write_text("G0 X1\nG1 X2 F100 Q7\n")  # Q belongs to G64 only
    res = snapcnc("run", str(prog), env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 1
    assert f"{prog}:2:12: Q word with no g code that uses it" in res.stderr
    assert processes_using(endpoint) == []


def test_bad_machine_file_is_named(tmp_path):
    bad = tmp_path / "m.toml"
    bad.write_text("[limits]\nvelocity = 0\n")
    res = snapcnc("run", str(EXAMPLES / "square.ngc"), "--machine", str(bad))
    assert res.returncode == 2 and f"{bad}: limits.velocity must be a positive" in res.stderr


def _start(args, endpoint):
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, SNAPCNC_ENDPOINT=endpoint))


def test_malformed_command_payload_gets_an_error_reply_and_the_process_lives(endpoint):
    proc = _start(["services.interpreter"], endpoint)
    try:
        with Node("observer", CFG, endpoint, listen=True) as node:
            node.wait_alive(["interpreter"], 20)
            key = keys.command(CFG.name, "interpreter", "load")
            for payload, code in [(b"\x00garbage", "malformed"),
                                  (b'{"type": "load_program", "v": 1, "job": 1}',
                                   "invalid_field"),
                                  (messages.encode(LoadProgram(1, "p", "G5 X1",
                                                               validate=True)),
                                   "bad_program")]:
                replies = list(node.session.get(key, payload=payload, timeout=5))
                assert len(replies) == 1 and replies[0].err is not None
                err = messages.decode(replies[0].err.payload.to_bytes(), ErrorReply)
                assert err.code == code and err.process == "interpreter"
            assert err.line == 1 and err.column == 1
            info = node.request("interpreter", "info")  # still there, still answering
            assert info.pid == proc.pid and info.stats["errors"] == 0
            with pytest.raises(Exception, match="unknown_command"):
                node.request("interpreter", "teleport")
            assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    assert proc.returncode == 0


def test_up_serves_a_script_and_every_stream_item_arrives_once(endpoint):
    """A script with nothing but the bus watches all four motion streams while it runs
    the square, the 3-D example and the zig-zag as three jobs on one machine."""
    up = _start(["snapcnc", "up"], endpoint)
    seqs: dict[str, list[tuple[int, int]]] = {t: [] for t in keys.STREAMS}
    lock = threading.Lock()
    try:
        with Node("observer", CFG, endpoint) as node:
            def watch(topic):
                def cb(sample):
                    raw = sample.payload.to_bytes()
                    item = frames.decode(raw) if frames.is_frame(raw) else messages.decode(raw)
                    with lock:
                        seqs[topic].append((item.job, item.seq))
                return cb
            for topic in keys.STREAMS:
                node.subscribe(keys.stream(CFG.name, topic), watch(topic))
            reports = []
            node.subscribe(keys.events(CFG.name, "executor"),
                           lambda s: reports.append(messages.decode(s.payload.to_bytes(),
                                                                    (JobReport, Event))))
            node.wait_alive(keys.PROCESSES, 30)
            time.sleep(0.5)  # our subscriptions reach every peer
            done = {}
            for job, name in enumerate(["square.ngc", "move3d.ngc", "zigzag.ngc"], start=40):
                text = (EXAMPLES / name).read_text()
                reply = node.request("interpreter", "load",
                                     LoadProgram(job, name, text, "snap", 0.0))
                assert reply.ok and reply.data["lines"] >= 5
                deadline = time.monotonic() + 60
                while job not in done:
                    assert time.monotonic() < deadline and up.poll() is None
                    done.update({r.job: r for r in reports if isinstance(r, JobReport)})
                    time.sleep(0.05)
                rep = done[job]
                assert rep.completed and rep.violations == [] and rep.underruns == 0
                assert rep.frames_sent == rep.frames_received
                end = np.rint(_programmed_end(EXAMPLES / name) * 160).astype(int)
                assert rep.final_steps == end.tolist()
            time.sleep(0.2)
        with lock:
            for job, rep in done.items():
                for topic, got in seqs.items():
                    mine = [s for j, s in got if j == job]
                    # start (seq 0, repeated only by the handshake), every item, end: once each
                    assert sorted(set(mine)) == list(range(len(set(mine)))), (job, topic)
                    assert len(mine) - mine.count(0) == len(set(mine)) - 1, (job, topic)
                frame_seqs = {s for j, s in seqs["frames"] if j == job}
                assert frame_seqs == set(range(rep.frames_sent + 2)), job
    finally:
        up.send_signal(signal.SIGINT)
        out, err = up.communicate(timeout=20)
    assert up.returncode == 0, err
    assert "snapcnc up: machine sim on" in out
    assert processes_using(endpoint) == []


def test_run_shows_progress_on_a_terminal_only(endpoint):
    import pty
    leader, follower = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "snapcnc", "run",
                             str(EXAMPLES / "square.ngc"), "--speed", "2"], cwd=ROOT,
                            stdin=subprocess.DEVNULL, stdout=follower, stderr=subprocess.PIPE,
                            env=dict(os.environ, SNAPCNC_ENDPOINT=endpoint))
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(60)
    os.close(leader)
    screen = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0
    assert "\r  line " in screen and "remaining" in screen and "square.ngc: completed" in screen
    piped = snapcnc("run", str(EXAMPLES / "square.ngc"), "--speed", "max",
                    env={"SNAPCNC_ENDPOINT": endpoint})
    assert piped.returncode == 0 and "remaining" not in piped.stdout


def test_service_help_and_version():
    res = snapcnc("service", "planner", "--help")
    assert res.returncode == 0 and "--endpoint" in res.stdout and "--listen" in res.stdout
    res = snapcnc("version")
    assert res.returncode == 0 and "protocol v1" in res.stdout


def test_launcher_names_a_process_that_dies(endpoint):
    run = _start(["snapcnc", "run", str(EXAMPLES / "zigzag.ngc")], endpoint)
    try:
        victim = pid_of(endpoint, "services.executor", run)
        time.sleep(2.0)  # the job is running in real time (19 s)
        os.kill(victim, signal.SIGKILL)
        out, err = run.communicate(timeout=20)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 1
    assert "process executor" in err
    assert processes_using(endpoint) == []


def test_step_count_overflow_fails_the_job_cleanly(endpoint, tmp_path):
    """62,500 steps per period do not fit the frame's int16: an error, never a wrap."""
    machine = tmp_path / "fine.toml"
    machine.write_text("[axes.x]\nsteps_per_rev = 10000000\nscrew_lead = 1.0\n")
    res = snapcnc("run", str(EXAMPLES / "square.ngc"), "--speed", "max", "--json",
                  "--machine", str(machine), env={"SNAPCNC_ENDPOINT": endpoint}, timeout=60)
    assert res.returncode == 1
    s = json.loads(res.stdout)
    assert not s["completed"] and "exceeds int16" in s["error"]
    assert processes_using(endpoint) == []


def test_blended_run_matches_the_offline_plan(endpoint):
    """Through the process chain with --tolerance 0.1: the same end and cycle time as
    `snapcnc plan` computes offline (the same cores on both sides)."""
    res = snapcnc("run", str(EXAMPLES / "blend.ngc"), "--json", "--speed", "max",
                  "--tolerance", "0.1", env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    run = json.loads(res.stdout)
    plan = json.loads(snapcnc("plan", str(EXAMPLES / "blend.ngc"), "--json",
                              "--tolerance", "0.1").stdout)
    assert run["cycle_time"] == pytest.approx(plan["cycle_time"], rel=1e-12)
    stop = json.loads(snapcnc("plan", str(EXAMPLES / "blend.ngc"), "--json",
                              "--tolerance", "0").stdout)
    assert run["cycle_time"] < stop["cycle_time"]  # the corners did blend
    end = np.rint(_programmed_end(EXAMPLES / "blend.ngc") * 160).astype(int)
    assert [run["final_position"]["steps"][a] for a in "xyz"] == end.tolist()
    assert run["violations"] == [] and run["completed"]
    assert processes_using(endpoint) == []


def test_an_error_part_way_ends_the_job_at_that_line(endpoint):
    """validate: false streams at once; the blocks before the error run, then the job
    ends with the error, and the machine is ready for the next program."""
    up = _start(["snapcnc", "up"], endpoint)
    try:
        with Node("observer", CFG, endpoint) as node:
            reports, errors = [], []

            def on_event(sample):
                msg = messages.decode(sample.payload.to_bytes(), (JobReport, Event))
                (reports if isinstance(msg, JobReport) else errors).append(msg)
            node.subscribe(keys.events_any(CFG.name), on_event)
            node.wait_alive(keys.PROCESSES, 30)
            time.sleep(0.5)
            text = "G21 G90\nG1 X5 F600\nG1 Y5\nG1 X[1/0]\nG1 X0\n"
            node.request("interpreter", "load", LoadProgram(7, "bad.ngc", text, "snap", 0.0))
            deadline = time.monotonic() + 30
            while not reports:
                assert time.monotonic() < deadline and up.poll() is None
                time.sleep(0.05)
            rep = reports[0]
            assert not rep.completed and "bad.ngc:4:" in rep.error
            assert "Attempt to divide by zero" in rep.error
            assert rep.final_steps == [800, 800, 0]  # X5 Y5 ran; nothing after line 4
            assert any(e.process == "interpreter" and e.line == 4 for e in errors)
            ok = node.request("interpreter", "load", LoadProgram(8, "ok.ngc", "G0 X1\n",
                                                                  speed=0.0))
            assert ok.ok
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=20)
    assert up.returncode == 0
    assert processes_using(endpoint) == []
