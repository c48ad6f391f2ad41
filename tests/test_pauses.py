"""M0 and M1 on the real process chain: the program pauses at rest where it says so, in
HOLD until the operator resumes; M1 only while the optional-stop switch is on."""
from __future__ import annotations

import time

import numpy as np
import pytest

from protocol.bus import RequestFailed
from protocol.messages import ContinueProgram, Jog, LoadProgram, OptionalStop
from tests.test_control_processes import (_cmd, _speed, _wait_state, collect_status,  # noqa: F401
                                          machine)
from tests.test_machine_processes import _report

pytestmark = pytest.mark.integration
PROGRAM = "G21 G90\nG1 X5 F1200\nM0\nG1 X10\nM1\nG1 X0\nM30\n"


def _paused_at(status, x: float, timeout: float = 20.0):
    """The first status held at rest at X ``x`` (the pause's place)."""
    deadline = time.monotonic() + timeout
    while True:
        s = status[-1] if status else None
        if s is not None and s.state == "hold" and _speed(s) == 0.0 and \
                abs(s.position[0] - x) < 1e-9:
            return s
        assert time.monotonic() < deadline, f"not paused at X{x}: {s}"
        time.sleep(0.02)


def test_m0_pauses_until_resume_and_m1_only_with_the_switch_on(machine):
    node, got, status, up = machine
    assert _cmd(node, "motion")["optional_stop"] is True  # on by default
    node.request("interpreter", "load", LoadProgram(11, "p.ngc", PROGRAM, "snap", 1.0))
    _paused_at(status, 5.0)
    time.sleep(0.5)  # it stays
    assert status[-1].state == "hold" and abs(status[-1].position[0] - 5.0) < 1e-9
    reason = [e for e in got["events"] if e.kind == "state" and e.job == 11][-1].message
    assert "M0 at line 3" in reason
    assert _cmd(node, "resume")["state"] == "auto"
    _paused_at(status, 10.0)  # M1, the switch on
    assert status[-1].optional_stop is True
    assert _cmd(node, "resume")["state"] == "auto"
    rep = _report(got, 11, up)
    assert rep.completed and rep.violations == [] and rep.final_steps == [0, 0, 0]
    assert _cmd(node, "optional_stop", OptionalStop(False))["optional_stop"] is False
    node.request("interpreter", "load", LoadProgram(12, "p.ngc", PROGRAM, "snap", 1.0))
    _paused_at(status, 5.0)  # M0 still pauses ...
    assert _cmd(node, "resume")["state"] == "auto"
    rep = _report(got, 12, up)  # ... M1 no more
    assert rep.completed and rep.final_steps == [0, 0, 0]
    assert not any(s.state == "hold" and abs(s.position[0] - 10.0) < 1e-9
                   for s in status if s.job == 12)


def test_single_block_stops_after_every_line_that_moves(machine):
    node, got, status, up = machine
    text = "G21 G90 F1200\nG1 X4\n(a comment)\nG1 X8\nG0 X2\nM30\n"
    node.request("interpreter", "load", LoadProgram(13, "p.ngc", text, "snap", 1.0,
                                                    single_block=True))
    for x, line in ((4.0, 2), (8.0, 4), (2.0, 5)):
        _paused_at(status, x)
        reason = [e for e in got["events"] if e.kind == "state" and e.job == 13][-1]
        assert f"single block: line {line} done" in reason.message
        assert _cmd(node, "resume")["state"] == "auto"
    rep = _report(got, 13, up)
    assert rep.completed and rep.violations == []
    assert rep.final_position == [2.0, 0.0, 0.0]


def test_run_from_line_replays_the_state_and_approaches_safely(machine):
    node, got, status, up = machine
    text = ("G21 G90\nM3 S1200\nG0 X10 Y10 Z5\nG1 Z-1 F600\nG1 X20\nG1 Y20\n"
            "G0 Z5\nM5\nM30\n")
    node.request("interpreter", "load", LoadProgram(14, "p.ngc", text, "snap", 1.0,
                                                    from_line=6, validate=True))
    rep = _report(got, 14, up)
    assert rep.completed and rep.violations == [] and rep.final_position == [20, 20, 5]
    spindle = [e for e in got["events"] if e.kind == "spindle" and e.job == 14]
    assert [e.data["on"] for e in spindle] == [True, False]  # M3 replayed, then M5
    trace = [s.position for s in status if s.job == 14]
    # up from Z0 to the higher Z (0 > -1): already there; across to X20 Y10 at Z0; down
    # to -1; then line 6 on: no point went below Z0 away from X20 Y10..20
    away = [p for p in trace if abs(p[0] - 20.0) > 1e-6]
    assert len(away) > 10 and all(p[2] >= -1e-9 for p in away)
    assert min(p[2] for p in trace) == pytest.approx(-1.0)
    with pytest.raises(Exception, match="from_line must be a line"):
        node.request("interpreter", "load", LoadProgram(15, "p.ngc", text, from_line=99),
                     timeout=10.0)


G88 = ("G21 G90\nG0 X0 Y0 Z5\nS1000 M3\nF600\nG98 G88 X10 Y0 Z-3 R1 P0.2\nX20\nG80\n"
       "G0 X30\nM2\n")


def _on_segment(points, a, b) -> float:
    """The largest distance of ``points`` from the segment a-b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    p = np.asarray(points, float)
    u = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + u[:, None] * (b - a)), axis=1).max())


def _event(got, job: int, which, timeout: float = 10.0):
    """The first ``manual_retract`` event of ``job`` for which ``which`` holds."""
    deadline = time.monotonic() + timeout
    while True:
        found = [e for e in got["events"] if e.kind == "manual_retract" and e.job == job
                 and which(e)]
        if found:
            return found[0]
        assert time.monotonic() < deadline, f"no such manual_retract event of job {job}"
        time.sleep(0.05)


def test_g88_stops_for_a_manual_retract_and_goes_on_from_where_the_tool_was_jogged(machine):
    """LinuxCNC's G88: down at the feed, the dwell, the spindle stopped, the program
    stopped at the bottom of the hole; the operator jogs the tool out and ``continue``
    plans the next move from there (refused while the tool is still in the hole)."""
    node, got, status, up = machine

    def go_on(job: int) -> dict:
        return node.request("interpreter", "continue", ContinueProgram(job), timeout=5.0).data

    node.request("interpreter", "load", LoadProgram(21, "g88.ngc", G88, "snap", 1.0))
    rep = _report(got, 21, up)
    assert rep.completed and rep.violations == [] and rep.final_position == [10, 0, -3]
    stop = [e for e in got["events"] if e.kind == "manual_retract" and e.job == 21]
    assert stop and stop[0].line == 5 and stop[0].data["top"] == [10, 0, 1]
    spindle = [e.data["on"] for e in got["events"] if e.kind == "spindle" and e.job == 21]
    assert spindle == [True, False]  # M3, then G88's stop of the spindle
    _wait_state(status, "idle", job=21)
    with pytest.raises(RequestFailed, match=r"still in the hole of line 5, 4\.000 mm short"):
        go_on(22)
    with pytest.raises(RequestFailed, match="was used already"):
        go_on(21)
    _cmd(node, "jog", Jog("to", target=[10.0, 0.0, 2.0], speed=30.0))
    time.sleep(0.2)
    _wait_state(status, "idle")
    assert go_on(22)["line"] == 5
    rep = _report(got, 22, up)
    assert rep.completed and rep.violations == [] and rep.final_position == [20, 0, -3]
    path = [s.position for s in status if s.job == 22 and s.position[0] < 20 - 1e-6]
    assert len(path) > 5 and _on_segment(path, (10, 0, 2), (20, 0, 5)) < 1e-6  # re-planned
    spindle = [e.data["on"] for e in got["events"] if e.kind == "spindle" and e.job == 22]
    assert spindle == [True, False]  # on again after the stop; stopped at the next one
    with pytest.raises(RequestFailed, match="still in the hole of line 6"):
        go_on(23)
    _cmd(node, "jog", Jog("to", target=[20.0, 0.0, 1.0], speed=30.0))  # the R plane: out
    time.sleep(0.2)
    _wait_state(status, "idle")
    go_on(23)
    rep = _report(got, 23, up)
    assert rep.completed and rep.violations == [] and rep.final_position == [30, 0, 5]
    with pytest.raises(RequestFailed, match="no program is stopped for a manual retract"):
        go_on(24)
    node.request("interpreter", "load", LoadProgram(25, "g88.ngc", G88, "snap", 1.0))
    _wait_state(status, "auto", job=25)
    _event(got, 25, lambda e: not e.data.get("given_up"))  # (streamed to its stop)
    with pytest.raises(RequestFailed, match="job 25 has not reached its stop at line 5 yet"):
        go_on(26)
    _cmd(node, "stop")  # before the hole: the rest is given up, nothing goes on
    assert not _report(got, 25, up).completed
    _event(got, 25, lambda e: e.data.get("given_up"))
    with pytest.raises(RequestFailed, match="no program is stopped for a manual retract"):
        go_on(26)
