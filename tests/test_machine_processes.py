"""The simulated machine in the process chain on a real loopback bus: command entries,
e-stop, reset, hard limits, underrun, and the contour measurement in the report."""
from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from protocol import frames, keys, messages
from protocol.bus import Node
from protocol.config import parse_machine
from protocol.messages import Event, JobReport, LoadProgram
from planning.stream import plan_program
from tests.conftest import EXAMPLES, pid_of, processes_using, snapcnc
from tests.test_processes import _start

pytestmark = pytest.mark.integration
CFG = parse_machine()
T = CFG.control_period


def _steps_at(text: str, period: int) -> list[int]:
    """Absolute steps the program commands at the end of ``period`` (the offline plan)."""
    traj = plan_program(text, CFG).trajectory()
    return np.rint(traj.evaluate(np.array([period * T]), 1)[0][:, 0] * 160).astype(int).tolist()


def _run_report(prog, endpoint: str) -> dict:
    """``snapcnc run --json`` of a program at full speed: its job report, completed."""
    res = snapcnc("run", str(prog), "--json", "--speed", "max",
                  env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["completed"] and s["machine_state"] == "ok"
    return s


def test_spindle_coolant_and_dwell_reach_the_machine_as_entries(endpoint, tmp_path):
    prog = tmp_path / "io.ngc"
    prog.write_text("G21 G90\nM3 S1200\nM8\nG1 X2 F600\nG4 P0.25\nM9\nM5\nG1 X0\nM30\n")
    s = _run_report(prog, endpoint)
    io = [(c["spindle"], c["rpm"], c["flood"]) for c in s["io"]]
    assert io == [(1, 1200.0, 0), (1, 1200.0, 1), (1, 1200.0, 0), (0, 0.0, 0)]
    move = (s["cycle_time"] - 0.25) / 2  # the two moves mirror each other
    # M9 comes after the move and the whole dwell, measured in machine periods
    assert (s["io"][2]["period"] - s["io"][1]["period"]) * T == pytest.approx(
        move + 0.25, abs=2 * T)
    assert s["final_position"]["steps"] == {"x": 0, "y": 0, "z": 0}
    assert processes_using(endpoint) == []


def test_back_boring_orients_the_spindle_on_the_machine(endpoint, tmp_path):
    """G87 and M19 through the processes: the machine's spindle stops and holds angle 0
    twice for the hole, turns again between, and M19 R90 ends oriented at 90."""
    prog = tmp_path / "g87.ngc"
    prog.write_text("G21 G90 F300 S800 M3\nG0 Z5\nG98 G87 X10 Y10 Z-8 R1 I3 J0 K-5\nG80\n"
                    "M19 R90 P2\nG0 Z10\nM2\n")
    s = _run_report(prog, endpoint)
    io = [(c["spindle"], c["oriented"], c["orient_angle"]) for c in s["io"]]
    assert io == [(1, 0, 0.0), (0, 0, 0.0), (0, 1, 0.0), (1, 0, 0.0), (0, 0, 0.0),
                  (0, 1, 0.0), (1, 0, 0.0), (0, 1, 90.0)]
    assert s["violations"] == [] and s["final_position"]["steps"] == {
        "x": 1600, "y": 1600, "z": 1600}
    assert processes_using(endpoint) == []


def _observer_on_up(endpoint):
    up = _start(["snapcnc", "up"], endpoint)
    node = Node("observer", CFG, endpoint).__enter__()
    got: dict[str, list] = {"reports": [], "events": [], "trace": []}

    def on_event(sample):
        msg = messages.decode(sample.payload.to_bytes(), (JobReport, Event))
        got["reports" if isinstance(msg, JobReport) else "events"].append(msg)
    node.subscribe(keys.events_any(CFG.name), on_event)
    node.subscribe(keys.trace(CFG.name),
                   lambda s: got["trace"].append(frames.decode(s.payload.to_bytes(), 2)))
    node.wait_alive(keys.PROCESSES, 30)
    time.sleep(0.5)
    return up, node, got


def _stop_up(node, up, endpoint) -> None:
    """Close the observer, stop `snapcnc up` as Ctrl-C does, and check nothing is left."""
    node.__exit__(None, None, None)
    up.send_signal(signal.SIGINT)
    up.communicate(timeout=20)
    assert up.returncode == 0
    assert processes_using(endpoint) == []


def _report(got, job, up, timeout=60.0) -> JobReport:
    deadline = time.monotonic() + timeout
    while True:
        for r in got["reports"]:
            if r.job == job:
                return r
        assert time.monotonic() < deadline and up.poll() is None
        time.sleep(0.05)


def test_estop_stops_steps_latches_and_reset_clears_it(endpoint):
    up, node, got = _observer_on_up(endpoint)
    try:
        text = (EXAMPLES / "zigzag.ngc").read_text()
        node.request("interpreter", "load", LoadProgram(1, "zigzag.ngc", text, "snap", 1.0))
        time.sleep(1.5)  # in real time, mid-program (a 17 s program: the look-ahead plans a
        # short one whole before it moves, which on a loaded machine takes up to a second)
        reply = node.request("hardware_sim", "estop")
        stop = reply.data["period"]
        assert reply.data["state"] == "estop" and 0 < stop < 16000
        assert stop == reply.data["clock_period"]  # no step after the period it came in
        rep = _report(got, 1, up)
        assert not rep.completed and rep.machine_state == "estop"
        assert "e-stop input" in rep.error
        # not a step after the stop; the machine is exactly where the program was then
        assert rep.final_steps == _steps_at(text, stop)
        for axis, count in rep.encoder_counts.items():
            assert abs(count - rep.final_steps["xyz".index(axis)]) <= 1
        assert any(e.kind == "estop" for e in got["events"])
        # latched: the next job is refused at once, nothing moves (in real time: before,
        # it ran its whole path for a machine that dropped every frame, reset refused
        # meanwhile — "the job is still ending")
        node.request("interpreter", "load", LoadProgram(2, "x.ngc", "G0 X3\nG1 X60 F600\n",
                                                        speed=1.0))
        refused = _report(got, 2, up)
        assert not refused.completed and "reset it first" in refused.error
        assert refused.path_time == 0.0, refused.path_time
        assert refused.final_steps == rep.final_steps
        with pytest.raises(Exception, match="malformed"):
            node.request("hardware_sim", "reset", LoadProgram(9, "p", "G0 X1"))
        assert node.request("hardware_sim", "reset").data["state"] == "ok"
        node.request("interpreter", "load", LoadProgram(3, "x.ngc", "G0 X3\n", speed=0.0))
        ok = _report(got, 3, up)
        assert ok.completed and ok.machine_state == "ok"
        assert ok.contour["samples"] > 0
        # the trace goes out before the report, on its own key: it may arrive after it
        deadline = time.monotonic() + 10
        while (rows := sum(len(f.data) for f in got["trace"] if f.job == 3)) \
                < ok.contour["samples"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert rows == ok.contour["samples"]
    finally:
        _stop_up(node, up, endpoint)


def test_a_hard_limit_latches_estop_and_stops_the_job(endpoint, tmp_path):
    """With soft limits on, the program is refused before it moves; with them off (a
    machine whose travel is wrong), the switch past the travel stops it."""
    machine = tmp_path / "short.toml"
    machine.write_text("[axes.x]\ntravel_max = 5.0\n[plant]\nswitch_overtravel = 0.5\n")
    res = snapcnc("run", str(EXAMPLES / "square.ngc"), "--json", "--speed", "max",
                  "--machine", str(machine), env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 1 and "square.ngc:3: the move leaves the travel: x reaches " \
        "10.0000 mm, beyond its travel 5 mm" in res.stderr
    machine.write_text("[machine]\nsoft_limits = false\n[axes.x]\ntravel_max = 5.0\n"
                       "[plant]\nswitch_overtravel = 0.5\n")
    res = snapcnc("run", str(EXAMPLES / "square.ngc"), "--json", "--speed", "max",
                  "--machine", str(machine), env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 1
    s = json.loads(res.stdout)
    assert s["machine_state"] == "estop" and "hard limit x+" in s["error"]
    x = s["final_position"]["steps"]["x"]
    assert 5.5 * 160 < x < 5.6 * 160  # stopped just past the switch (the carriage lags)
    assert abs(s["final_position"]["encoder_counts"]["x"] - x) <= 1
    assert processes_using(endpoint) == []


def test_soft_limits_stop_a_streamed_program_at_the_line(endpoint):
    """validate: false streams at once: the planner ends the job at the line that would
    leave the travel; the moves before it run."""
    up, node, got = _observer_on_up(endpoint)
    try:
        text = "G21 G90\nG1 X20 F3000\nG1 X160\nG1 X0\n"
        node.request("interpreter", "load", LoadProgram(1, "far.ngc", text, speed=0.0))
        rep = _report(got, 1, up)
        assert not rep.completed and "far.ngc:3: the move leaves the travel: x reaches " \
            "160.0000 mm, beyond its travel 150 mm" in rep.error
        assert rep.final_steps == [3200, 0, 0]
        with pytest.raises(Exception, match="leaves the travel"):
            node.request("interpreter", "load", LoadProgram(2, "far.ngc", text, speed=0.0,
                                                            validate=True))
    finally:
        node.__exit__(None, None, None)
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=20)
    assert processes_using(endpoint) == []


def _machine_period(node: Node) -> int:
    try:
        return node.request("hardware_sim", "state", timeout=5.0).data["period"]
    except Exception:  # not up yet
        return 0


def test_a_frozen_executor_is_stopped_on_the_path_by_the_machine(endpoint):
    """The executor frozen for 1.2 s in real time (twice what is in flight, 576 ms; less
    than the lease): before the ring runs dry the machine slows what it holds to rest on
    the programmed path and FAULTs (before: it ran it out and stopped dead, an underrun);
    the message says which stage fell behind; the rest of the job is dropped."""
    run = _start(["snapcnc", "run", str(EXAMPLES / "zigzag.ngc"), "--json"],
                 endpoint)
    try:
        victim = pid_of(endpoint, "services.executor", run)
        with Node("observer", CFG, endpoint) as node:  # until the machine has run 1 s
            deadline = time.monotonic() + 60
            while _machine_period(node) < 8000:
                assert time.monotonic() < deadline and run.poll() is None
                time.sleep(0.05)
        os.kill(victim, signal.SIGSTOP)
        time.sleep(1.2)  # within the liveliness lease: hung, not yet declared dead
        os.kill(victim, signal.SIGCONT)
        out, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 1, err
    s = json.loads(out)
    assert s["machine_state"] == "fault" and s["underruns"] == 0
    assert "no frame for" in s["error"] and "stopped on the path by the machine" in \
        s["error"]
    assert "the executor fell behind" in s["error"] and "machine.priority" in s["error"]
    # the whole of what it held, slowed: it stands where the program is at some period
    steps = [s["final_position"]["steps"][a] for a in "xyz"]
    traj = plan_program((EXAMPLES / "zigzag.ngc").read_text(), CFG).trajectory()
    at = np.rint(traj.evaluate(np.arange(8000, 40000) * T, 1)[0] * 160).astype(int)
    assert (at == np.array(steps)[:, None]).all(axis=0).any()
    for axis, count in s["final_position"]["encoder_counts"].items():
        assert abs(count - s["final_position"]["steps"][axis]) <= 1
    assert processes_using(endpoint) == []


def test_the_report_measures_contour_and_tracking_error(endpoint):
    res = snapcnc("run", str(EXAMPLES / "pocket.ngc"), "--json", "--speed", "max",
                  "--profile", "jerk", env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    c = s["contour"]
    settle = CFG.section("plant")["settle_time"]
    assert abs(c["samples"] - (s["cycle_time"] + settle) * 1000) <= 1  # 1 kHz, to rest
    # three squares' corners (4 + 4 + 4, each last one turning into the diagonal link)
    # and the two ends of links turning 45° into the next square
    assert c["corners"] == 14
    assert 0.005 < c["tracking"]["rms"] < 0.1  # tens of µm, as the thesis measured
    assert c["contour"]["max"] < c["tracking"]["max"]  # the lag along the path is not off it
    assert 0 < c["corner_area_mean"] < 0.05
    assert s["illegal_transitions"] == 0
    assert processes_using(endpoint) == []
