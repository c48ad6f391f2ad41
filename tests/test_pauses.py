"""M0 and M1 on the real process chain: the program pauses at rest where it says so, in
HOLD until the operator resumes; M1 only while the optional-stop switch is on."""
from __future__ import annotations

import time

import pytest

from protocol.messages import LoadProgram, OptionalStop
from tests.test_control_processes import _cmd, _speed, collect_status, machine  # noqa: F401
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
