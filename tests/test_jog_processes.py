"""Jogging on the real process chain: continuous (flag on, flag off), by increment, to a
target, re-targeted mid-move without stopping, the soft limit stop, and the refusals.
Every jog's job report carries the executor's check of the motion it sent against the
axis and path limits (``violations``) and the machine's own step count."""
from __future__ import annotations

import time

import numpy as np
import pytest

from protocol.bus import RequestFailed
from protocol.messages import JOG_JOBS, Configure, Jog, LoadProgram
from tests import test_control_processes
from tests.test_control_processes import _cmd, _speed, _wait_state
from tests.test_machine_processes import CFG, _report

pytestmark = pytest.mark.integration
machine = test_control_processes.machine  # the fixture: `snapcnc up` and an observer
SPM = np.array([a.steps_per_mm for a in CFG.axes])
TRAVEL = [(a.travel_min, a.travel_max) for a in CFG.axes]


def _jog_report(got, up, after: int = 0):
    """The first jog job report with a job id above ``after``."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        for r in got["reports"]:
            if r.job >= JOG_JOBS and r.job > after:
                return r
        assert up.poll() is None
        time.sleep(0.05)
    raise AssertionError("no jog report")


def _clean(rep, end):
    assert rep.completed and rep.error is None, rep.error
    assert rep.violations == []  # every limit, per axis and on the path, at every period
    assert rep.machine_state == "ok" and rep.underruns == 0
    np.testing.assert_allclose(rep.final_position, end, rtol=0, atol=0.5 / SPM.min())
    assert rep.final_steps == np.rint(np.asarray(end) * SPM).astype(int).tolist()


def test_incremental_and_to_target_jogs_end_exactly_and_the_program_starts_there(machine):
    node, got, status, up = machine
    r = _cmd(node, "jog", Jog("increment", "x", distance=5.0))
    assert r["state"] == "manual" and r["target"] == [5.0, 0.0, 0.0]
    rep = _jog_report(got, up)
    _clean(rep, [5.0, 0.0, 0.0])
    np.testing.assert_allclose(_wait_state(status, "idle").position, [5, 0, 0], atol=1e-9)
    r = _cmd(node, "jog", Jog("to", target=[-3.0, 7.5, 2.0], speed=30.0))
    rep2 = _jog_report(got, up, rep.job)
    _clean(rep2, [-3.0, 7.5, 2.0])
    assert max(rep2.max_abs["v"]) <= 30.0 * (1 + 1e-9)  # the speed asked for
    assert _cmd(node, "position")["here"] == [-3.0, 7.5, 2.0]
    # a program loaded with origin null starts where the jog left the machine
    node.request("interpreter", "load", LoadProgram(41, "back.ngc", "G0 X0 Y0 Z0\nM30\n",
                                                    speed=0.0, origin=None))
    prog = _report(got, 41, up)
    assert prog.completed and prog.final_position == [0.0, 0.0, 0.0]
    assert prog.cycle_time > 0.2  # it moved from (-3, 7.5, 2), not from zero


def test_continuous_jog_flag_on_accelerates_flag_off_stops_on_the_axis(machine):
    node, got, status, up = machine
    _cmd(node, "jog", Jog("continuous", "y", direction=1, speed=40.0))
    time.sleep(1.0)
    s = _wait_state(status, "manual")
    assert abs(_speed(s) - 40.0) < 1e-6 and s.position[0] == 0.0  # cruising on Y only
    r = _cmd(node, "jog", Jog("continuous", "y", direction=0))
    assert r["held"] == {}
    rep = _jog_report(got, up)
    assert rep.completed and rep.violations == [] and rep.underruns == 0
    y = rep.final_position[1]
    assert 30.0 < y < 80.0 and rep.final_position[0] == 0 and rep.final_position[2] == 0
    assert _speed(_wait_state(status, "idle")) < 1e-6


def test_continuous_jog_stops_at_rest_exactly_on_the_soft_limit(machine):
    node, got, status, up = machine
    _cmd(node, "jog", Jog("to", target=[0.0, 0.0, 45.0], speed=50.0))
    _jog_report(got, up)
    _wait_state(status, "idle")
    _cmd(node, "jog", Jog("continuous", "z", direction=1, speed=50.0))  # 5 mm to the end
    rep = _jog_report(got, up, JOG_JOBS + 1)
    _clean(rep, [0.0, 0.0, TRAVEL[2][1]])
    # past the travel: an increment stops at its end, a target is refused
    r = _cmd(node, "jog", Jog("increment", "z", distance=3.0))
    assert r["moving"] is False and r["target"] == [0.0, 0.0, TRAVEL[2][1]]
    with pytest.raises(RequestFailed, match="outside the travel on z") as exc:
        _cmd(node, "jog", Jog("to", target=[0.0, 0.0, 60.0]))
    assert exc.value.error.code == "refused"


def test_retarget_mid_move_continues_without_stopping_within_the_limits(machine):
    node, got, status, up = machine
    _cmd(node, "jog", Jog("to", target=[100.0, 0.0, 0.0], speed=50.0))
    time.sleep(0.8)  # cruising at 50 mm/s
    r = _cmd(node, "jog", Jog("to", target=[60.0, 40.0, 0.0], speed=50.0))
    assert r["state"] == "manual"
    t_cmd = time.monotonic()
    rep = _jog_report(got, up)
    _clean(rep, [60.0, 40.0, 0.0])
    moving = [s for s in status if s.job == rep.job and s.state == "manual"]
    speeds = np.array([_speed(s) for s in moving])
    x = np.array([s.position[0] for s in moving])
    assert x.max() < 100.0  # it turned before the first target
    start = int(np.argmax(speeds > 49.0))
    end = len(speeds) - int(np.argmax(speeds[::-1] > 5.0))
    assert speeds[start:end].min() > 5.0  # never stopped in between
    assert time.monotonic() - t_cmd < 5.0
    # a second re-target at once after the first: the jog re-plans again
    _cmd(node, "jog", Jog("increment", "x", distance=20.0))
    r = _cmd(node, "jog", Jog("increment", "x", distance=20.0))
    assert r["target"] == [100.0, 40.0, 0.0]  # increments add up while they run
    rep2 = _jog_report(got, up, rep.job)
    _clean(rep2, [100.0, 40.0, 0.0])


def test_jog_refusals_and_stop_in_manual(machine):
    node, got, status, up = machine
    for bad, field in [(Jog("increment", "x"), "distance"), (Jog("continuous", None, 1), "axis"),
                       (Jog("continuous", "x", 2), "direction"), (Jog("to"), "target"),
                       (Jog("increment", "x", distance=1.0, speed=500.0), "speed")]:
        with pytest.raises(RequestFailed) as exc:
            _cmd(node, "jog", bad)
        assert exc.value.error.code == "invalid_field" and exc.value.error.field == field
    _cmd(node, "jog", Jog("continuous", "x", direction=-1))
    _wait_state(status, "manual")
    with pytest.raises(RequestFailed, match="start is refused in state MANUAL"):
        _cmd(node, "start")
    # a program while jogging is refused by the executor, the jog goes on
    node.request("interpreter", "load", LoadProgram(42, "x.ngc", "G0 X3\n", speed=1.0))
    deadline = time.monotonic() + 10
    while not [e for e in got["events"] if e.job == 42 and "jogging" in e.message]:
        assert time.monotonic() < deadline, [e.message for e in got["events"]][-5:]
        time.sleep(0.05)
    assert _wait_state(status, "manual").velocity[0] < 0  # the jog goes on
    assert _cmd(node, "stop")["state"] == "manual"  # decelerating along the jog
    rep = _jog_report(got, up)
    assert rep.completed and rep.violations == [] and rep.final_position[0] < 0
    assert _wait_state(status, "idle")
    # no jog while a program waits for start, nor in ESTOP (until reset)
    node.request("interpreter", "load", LoadProgram(43, "x.ngc", "G0 X3\n", start=False))
    _wait_state(status, "idle")
    deadline = time.monotonic() + 10
    while _cmd(node, "motion")["job"] != 43:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    with pytest.raises(RequestFailed, match="jog: program job 43 is loaded") as exc:
        _cmd(node, "jog", Jog("increment", "x", distance=1.0))
    assert exc.value.error.state == "idle"
    _cmd(node, "stop")
    _report(got, 43, up)
    _cmd(node, "estop")
    with pytest.raises(RequestFailed, match="jog is refused in state ESTOP"):
        _cmd(node, "jog", Jog("increment", "x", distance=1.0))
    _cmd(node, "reset")
    r = _cmd(node, "jog", Jog("increment", "x", distance=1.0))
    assert r["state"] == "manual"
    # (program 43 had the default origin, machine zero: the carriage was placed there)
    _clean(_jog_report(got, up, rep.job), [1.0, 0.0, 0.0])


def test_a_configuration_sent_at_runtime_restarts_every_process_with_it(machine):
    node, got, status, up = machine
    new = "[limits]\nvelocity = 25.0\n[machine]\njog_velocity = 40.0\n"
    for bad, code, text in [("[limits]\nvelocity = -1\n", "invalid_field", "limits.velocity"),
                            ('[bus]\nlease_ms = 500\n', "refused", "[bus] cannot change"),
                            ('[machine]\nname = "other"\n', "refused", "machine.name")]:
        with pytest.raises(RequestFailed, match=text.replace("[", r"\[")) as exc:
            node.request("launcher", "configure", Configure(bad), timeout=5)
        assert exc.value.error.code == code
    _cmd(node, "jog", Jog("continuous", "x", 1))  # not while the machine moves
    with pytest.raises(RequestFailed, match="configure is refused in state MANUAL"):
        node.request("launcher", "configure", Configure(new), timeout=5)
    _cmd(node, "stop")
    _wait_state(status, "idle")
    r = node.request("launcher", "configure", Configure(new), timeout=5).data
    assert r["config"]["limits"]["velocity"] == 25.0
    deadline = time.monotonic() + 30
    while not [e for e in got["events"] if e.kind == "configured"]:
        assert time.monotonic() < deadline and up.poll() is None
        time.sleep(0.1)
    node.wait_alive(["executor", "hardware_sim"], 10)
    assert _cmd(node, "config")["limits"]["velocity"] == 25.0
    before = len([r for r in got["reports"] if r.job >= JOG_JOBS])
    _cmd(node, "jog", Jog("increment", "x", distance=30.0))  # jog_velocity 40, capped at 25
    deadline = time.monotonic() + 30
    while len([r for r in got["reports"] if r.job >= JOG_JOBS]) == before:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    rep = [r for r in got["reports"] if r.job >= JOG_JOBS][-1]
    assert rep.completed and rep.violations == []
    assert max(rep.max_abs["v"]) == pytest.approx(25.0, rel=1e-9)
