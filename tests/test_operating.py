"""The operator's other controls on the real process chain: MDI from the shell, the
spindle override on the relays the machine switches, run from a line from the shell."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from protocol.messages import LoadProgram, RapidOverride, SpindleOverride
from tests.conftest import ROOT, snapcnc
from tests.test_control_processes import (_cmd, _speed, _wait_state, collect_status,  # noqa: F401
                                          machine)
from tests.test_machine_processes import _report
from tests.test_pauses import _paused_at

pytestmark = pytest.mark.integration


def _rpm(node) -> float:
    return node.request("hardware_sim", "state", timeout=5.0).data["relays"]["rpm"]


def test_mdi_from_the_shell_runs_a_line_from_where_the_machine_stands(machine):
    node, got, status, up = machine
    env = {"SNAPCNC_ENDPOINT": node.endpoint}
    res = snapcnc("ctl", "mdi", "G0", "X5", "Y-2", env=env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("MDI: completed")
    res = snapcnc("ctl", "mdi", "G91", "G0", "X1", env=env)  # from there, not from zero
    assert res.returncode == 0, res.stderr
    assert _cmd(node, "position")["here"] == [6.0, -2.0, 0.0]
    res = snapcnc("ctl", "mdi", "G1", "X1", env=env)  # no feed: refused, named
    assert res.returncode == 1 and "feed" in res.stderr.lower()


def test_the_spindle_override_scales_the_speed_the_machine_is_sent_at_once(machine):
    node, got, status, up = machine
    assert _cmd(node, "spindle_override", SpindleOverride(0.5))["spindle_override"] == 0.5
    text = "G21 G90\nM3 S2000\nG1 X60 F1200\nM5\nM30\n"  # 3 s of cut
    node.request("interpreter", "load", LoadProgram(21, "s.ngc", text, "snap", 1.0))
    deadline = time.monotonic() + 20
    while _rpm(node) != 1000.0:  # the first speed at the override set before
        assert time.monotonic() < deadline, _rpm(node)
        time.sleep(0.05)
    assert _cmd(node, "spindle_override", SpindleOverride(1.25))["state"] == "auto"
    while _rpm(node) != 2500.0:  # while it runs: within the link's latency
        assert time.monotonic() < deadline, _rpm(node)
        time.sleep(0.02)
    assert status[-1].spindle_override == 1.25 and status[-1].state == "auto"
    rep = _report(got, 21, up)
    assert rep.completed and rep.violations == []
    assert _rpm(node) == 0.0
    assert [e.data["rpm_commanded"] for e in got["events"]
            if e.kind == "spindle" and e.job == 21] == [1000.0, 2500.0, 0.0]
    with pytest.raises(Exception, match=r"override must lie in \[0, 2\]"):
        node.request("executor", "spindle_override", SpindleOverride(3.0), timeout=5.0)


def test_run_from_a_line_from_the_shell(machine, tmp_path):
    node, got, status, up = machine
    env = {"SNAPCNC_ENDPOINT": node.endpoint}
    prog = tmp_path / "p.ngc"
    prog.write_text("G21 G90\nG0 X40\nG1 X10 Y5 F1200\nG1 X12\nM30\n")
    res = snapcnc("ctl", "run", str(prog), "--from-line", "4", env=env)
    assert res.returncode == 0, res.stderr
    assert _cmd(node, "position")["here"] == [12.0, 0.0 + 5.0, 0.0]
    _wait_state(status, "idle")


def test_a_jog_at_the_speed_asked_and_single_block_from_the_shell(machine, tmp_path):
    node, got, status, up = machine
    env = {"SNAPCNC_ENDPOINT": node.endpoint}
    res = snapcnc("ctl", "jog", "x", "6", "--jog-speed", "5", env=env)
    assert res.returncode == 0, res.stderr
    rep = None
    deadline = time.monotonic() + 30
    while rep is None:
        rep = next((r for r in got["reports"] if r.name == "jog"), None)
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert rep.completed and max(rep.max_abs["v"]) == pytest.approx(5.0, rel=1e-6)
    prog = tmp_path / "p.ngc"
    prog.write_text("G21 G90 F1200\nG1 X10\nG1 X14\nM30\n")
    runner = subprocess.Popen([sys.executable, "-m", "snapcnc", "ctl", "run", str(prog),
                               "--single-block"], cwd=ROOT, env={**os.environ, **env},
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for x in (10.0, 14.0):
            _paused_at(status, x, timeout=30)  # at rest at the line's end, held
            assert _cmd(node, "resume")["state"] == "auto"
        out, err = runner.communicate(timeout=30)
        assert runner.returncode == 0, err
        assert out.startswith("p.ngc: completed")
    finally:
        if runner.poll() is None:
            runner.kill()


def test_the_rapid_override_slows_the_rapids_and_leaves_the_feeds(machine):
    node, got, status, up = machine
    assert _cmd(node, "rapid_override", RapidOverride(0.5))["rapid_override"] == 0.5
    text = "G21 G90\nG0 X100\nG1 X110 F600\nG0 X0\nM30\n"
    node.request("interpreter", "load", LoadProgram(22, "r.ngc", text, "snap", 1.0))
    rep = _report(got, 22, up)
    assert rep.completed and rep.violations == []  # every limit, ramps included
    seen = [s for s in status if s.job == 22]
    first = [_speed(s) for s in seen if s.line == 2]
    back = [_speed(s) for s in seen if s.line == 4]
    feed = [(s.rate, _speed(s)) for s in seen if s.line == 3]
    assert 24.0 < max(first) <= 25.0 + 1e-6  # half the rapid velocity, 50 mm/s
    # back from the feed's end (a reversal: at rest there, the rate changes at once)
    assert 24.0 < max(back) <= 25.0 + 1e-6
    assert max(r for r, _ in feed) == 1.0 and max(v for _, v in feed) == pytest.approx(10.0)
    assert status[-1].rapid_override == 0.5
    assert _cmd(node, "rapid_override", RapidOverride(1.0))["rapid_override"] == 1.0
    with pytest.raises(Exception, match=r"override must lie in \[0, 1\]"):
        node.request("executor", "rapid_override", RapidOverride(1.5), timeout=5.0)


G88 = "G21 G90\nG0 X0 Y0 Z5\nS1000 M3\nF600\nG98 G88 X10 Y0 Z-3 R1 P0.2\nG80\nG0 X30\nM2\n"


def test_g88_from_the_shell_jog_out_then_continue(machine, tmp_path):
    node, got, status, up = machine
    env = {"SNAPCNC_ENDPOINT": node.endpoint}
    prog = tmp_path / "g88.ngc"
    prog.write_text(G88)
    res = snapcnc("ctl", "run", str(prog), env=env)
    assert res.returncode == 0 and "G88 stops the program" in res.stderr, res.stderr
    assert "then snapcnc ctl continue" in res.stderr
    assert _cmd(node, "position")["here"] == [10.0, 0.0, -3.0]
    res = snapcnc("ctl", "continue", env=env)
    assert res.returncode == 1 and "still in the hole of line 5" in res.stderr, res.stderr
    assert snapcnc("ctl", "jog", "to", "10,0,1.5", env=env).returncode == 0
    time.sleep(0.2)
    _wait_state(status, "idle")
    res = snapcnc("ctl", "continue", env=env)
    assert res.returncode == 0 and res.stdout.startswith("continue: completed"), res.stderr
    assert _cmd(node, "position")["here"] == [30.0, 0.0, 5.0]


def test_g88_unattended_run_retracts_the_tool_itself_and_goes_on(tmp_path):
    prog = tmp_path / "g88.ngc"
    prog.write_text(G88.replace("G80", "X20\nG80"))
    res = snapcnc("run", str(prog), "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["completed"] and [m["line"] for m in s["manual_retracts"]] == [5, 6]
    assert s["final_position"]["from_steps_mm"] == {"x": 30.0, "y": 0.0, "z": 5.0}
    assert s["underruns"] == 0 and s["violations"] == []
