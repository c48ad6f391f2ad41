"""The control plane on the real process chain (``snapcnc up`` on a loopback bus): the
machine states, start / hold / resume / stop / feed override / e-stop / reset, refusals
naming the state, and the status telemetry."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import keys, messages
from protocol.bus import RequestFailed
from protocol.messages import FeedOverride, LoadProgram, Status
from planning.stream import plan_program
from tests.conftest import ROOT, snapcnc
from tests.test_machine_processes import CFG, _observer_on_up, _report, _stop_up

pytestmark = pytest.mark.integration
LONG = "G21 G90\nG1 X100 F3000\nG1 X0\nM30\n"  # two 2.2 s moves at 50 mm/s
END = 0.0


def collect_status(node, machine: str = CFG.name) -> list[Status]:
    """Every executor status from now on, appended as it arrives."""
    status: list[Status] = []
    lock = threading.Lock()

    def on_status(sample):
        with lock:
            status.append(messages.decode(sample.payload.to_bytes(), Status))
    node.subscribe(keys.status(machine, "executor"), on_status)
    return status


@pytest.fixture
def machine(endpoint):
    up, node, got = _observer_on_up(endpoint)
    status = collect_status(node)
    try:
        yield node, got, status, up
    finally:
        _stop_up(node, up, endpoint)


def _cmd(node, name, msg=None):
    return node.request("executor", name, msg, timeout=5.0).data


def _wait_state(status, state, timeout=10.0, job: int | None = None) -> Status:
    """The first status in ``state`` (of ``job`` when given: right after a job's report
    the status may still show that job's last "auto")."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if status and status[-1].state == state and job in (None, status[-1].job):
            return status[-1]
        time.sleep(0.02)
    raise AssertionError(f"state {state} not reached: last {status[-1] if status else None}")


def _wait_job_clock(status, t: float, timeout: float = 20.0) -> Status:
    """The first status whose job clock is at ``t`` or past it: where the motion is,
    whatever a busy host does to wall time (a short program's first moves may wait
    for the blender's plan of the whole group)."""
    deadline = time.monotonic() + timeout
    while not status or status[-1].t < t:
        assert time.monotonic() < deadline, f"job clock not at {t} s: {status[-1:]}"
        time.sleep(0.01)
    return status[-1]


def _events(got, last: int = 30) -> str:
    """The last events, for a failure's message (what the processes said happened)."""
    return "; ".join(f"{e.kind}: {e.message}" for e in got["events"][-last:])


def _speed(s: Status) -> float:
    return float(np.linalg.norm(s.velocity))


def test_hold_stops_on_the_path_within_the_limits_and_resume_finishes(machine):
    node, got, status, up = machine
    node.request("interpreter", "load", LoadProgram(1, "long.ngc", LONG, "snap", 1.0))
    _wait_state(status, "auto")
    time.sleep(1.0)  # cruising at 50 mm/s on the first 100 mm move (2.2 s)
    t_cmd = time.monotonic()
    held = _cmd(node, "hold")
    assert held["state"] == "hold"
    while _speed(status[-1]) > 1e-9 or status[-1].state != "hold":
        assert time.monotonic() - t_cmd < 3.0
        time.sleep(0.01)
    stopped = status[-1]
    x_stop = stopped.position[0]
    assert 0 < x_stop < 100 and stopped.position[1] == 0.0  # on the path, mid-move
    stop_time = time.monotonic() - t_cmd
    assert stop_time < 1.2  # well before the 2.2 s move could have ended
    time.sleep(0.5)
    assert status[-1].position[0] == x_stop and _speed(status[-1]) == 0.0  # held still
    with pytest.raises(RequestFailed, match="hold is refused in state HOLD") as exc:
        _cmd(node, "hold")
    assert exc.value.error.state == "hold" and exc.value.error.code == "refused"
    assert _cmd(node, "resume")["state"] == "auto"
    rep = _report(got, 1, up)
    assert rep.completed and rep.violations == [] and rep.machine_state == "ok"
    assert rep.final_steps == [0, 0, 0]
    for axis, count in rep.encoder_counts.items():  # steps and encoders agree
        assert abs(count - rep.final_steps["xyz".index(axis)]) <= 1
    assert "a hold or a feed override re-timed the path" in rep.contour.get("error", "")
    assert rep.limited == ["v", "a", "j", "d"]
    assert _wait_state(status, "idle").state == "idle"


def test_feed_override_slows_the_motion_within_the_limits(machine):
    node, got, status, up = machine
    assert _cmd(node, "feed", FeedOverride(0.5))["feed"] == 0.5
    node.request("interpreter", "load", LoadProgram(2, "long.ngc", LONG, "snap", 1.0))
    _wait_state(status, "auto")
    cruise = _wait_job_clock(status, 1.0)  # well inside the first move's cruise
    assert _speed(cruise) == pytest.approx(25.0, rel=1e-6)  # half the programmed 50
    _cmd(node, "feed", FeedOverride(2.0))  # above 100 %: only where the limits allow
    time.sleep(1.0)
    assert _speed(status[-1]) <= 50.0 * (1 + 1e-9)
    rep = _report(got, 2, up)
    assert rep.completed and rep.violations == []
    assert rep.final_steps == [0, 0, 0]
    # a slow feed has room: 200 % doubles it in the cruise and brings it back for the stop
    node.request("interpreter", "load", LoadProgram(22, "slow.ngc", "G1 X60 F600\nM30\n",
                                                    "snap", 1.0))
    _wait_state(status, "auto", job=22)
    top, deadline = 0.0, time.monotonic() + 8.0
    while time.monotonic() < deadline and status[-1].state == "auto":
        top = max(top, _speed(status[-1]))
        time.sleep(0.02)
    assert top == pytest.approx(20.0, rel=1e-6)
    rep = _report(got, 22, up)
    assert rep.completed and rep.violations == [] and rep.final_steps == [9600, 0, 0]
    with pytest.raises(RequestFailed, match=r"override must lie in \[0, 2\]"):
        _cmd(node, "feed", FeedOverride(2.5))
    _cmd(node, "feed", FeedOverride(1.0))


def test_stop_ends_the_job_at_rest_and_drops_the_rest(machine):
    node, got, status, up = machine
    node.request("interpreter", "load", LoadProgram(3, "long.ngc", LONG, "snap", 1.0))
    _wait_state(status, "auto")
    time.sleep(1.0)
    _cmd(node, "stop")
    rep = _report(got, 3, up)
    assert not rep.completed and "stopped by the operator" in rep.error
    assert rep.violations == [] and rep.machine_state == "ok"
    x = rep.final_steps[0] / 160
    assert 40 < x < 100 and rep.final_steps[1:] == [0, 0]
    for axis, count in rep.encoder_counts.items():
        assert abs(count - rep.final_steps["xyz".index(axis)]) <= 1
    assert rep.cycle_time == rep.path_time < 4.3  # where it ended, not the program's 4.4 s
    assert rep.outcome == "stopped" and rep.line == 2
    _wait_state(status, "idle")
    # the next program runs from where the machine is
    node.request("interpreter", "load", LoadProgram(4, "back.ngc", "G0 X0\n", speed=0.0,
                                                    origin=[x, 0.0, 0.0]))
    assert _report(got, 4, up).completed


def test_a_program_loaded_without_start_waits_for_start(machine):
    node, got, status, up = machine
    with pytest.raises(RequestFailed, match="start is refused|no program is loaded"):
        _cmd(node, "start")
    node.request("interpreter", "load", LoadProgram(5, "short.ngc", "G1 X5 F600\n",
                                                    speed=0.0, start=False))
    s = _wait_state(status, "idle")
    time.sleep(0.5)
    assert status[-1].job == 5 and status[-1].position == [0.0, 0.0, 0.0]  # not moving
    with pytest.raises(RequestFailed, match="resume is refused in state IDLE"):
        _cmd(node, "resume")
    assert _cmd(node, "start")["state"] == "auto"
    rep = _report(got, 5, up)
    assert rep.completed and rep.final_steps == [800, 0, 0]
    assert s.state == "idle"


def test_estop_through_the_executor_latches_and_reset_clears(machine):
    node, got, status, up = machine
    node.request("interpreter", "load", LoadProgram(6, "long.ngc", LONG, "snap", 1.0))
    _wait_state(status, "auto")
    time.sleep(0.8)
    reply = _cmd(node, "estop")
    assert reply["state"] == "estop" and reply["machine"]["state"] == "estop"
    stop = reply["machine"]["period"]
    assert stop == reply["machine"]["clock_period"]  # step output stopped in that period
    rep = _report(got, 6, up)
    assert not rep.completed and rep.machine_state == "estop"
    traj = plan_program(LONG, CFG).trajectory()
    want = np.rint(traj.evaluate(np.array([stop * CFG.control_period]), 1)[0][:, 0] * 160)
    assert rep.final_steps == want.astype(int).tolist()
    for name in ("hold", "resume", "start", "feed"):
        with pytest.raises(RequestFailed, match="refused in state ESTOP"):
            _cmd(node, name, FeedOverride(1.0) if name == "feed" else None)
    assert _cmd(node, "reset")["state"] == "idle"
    node.request("interpreter", "load", LoadProgram(7, "x.ngc", "G0 X3\n", speed=0.0,
                                                    origin=[rep.final_position[0], 0, 0]))
    assert _report(got, 7, up).completed


def test_status_runs_at_50_hz_with_the_motion_and_health(machine):
    node, got, status, up = machine
    node.request("interpreter", "load", LoadProgram(8, "long.ngc", LONG, "snap", 1.0))
    _wait_state(status, "auto")
    n0, t0 = len(status), time.monotonic()
    time.sleep(2.0)
    rate = (len(status) - n0) / (time.monotonic() - t0)
    assert rate >= 45  # 50 Hz on a fixed grid; best effort delivery on a shared machine
    s = status[-1]
    assert s.health == {"interpreter": True, "planner": True, "blender": True,
                        "hardware_sim": True}
    assert len(s.acceleration) == len(s.jerk) == len(s.snap) == 3 and s.feed == 1.0
    m = _cmd(node, "motion")
    assert m["state"] == "auto" and len(m["snap"]) == 3
    assert _cmd(node, "version")["protocol"] == messages.VERSION
    assert _cmd(node, "config")["machine"]["name"] == CFG.name
    table = _cmd(node, "states")
    assert {c["command"] for c in table["commands"]} >= {"hold", "resume", "stop", "estop"}
    with pytest.raises(RequestFailed, match="takes no payload"):
        _cmd(node, "hold", FeedOverride(1.0))
    _report(got, 8, up)
    env = {"SNAPCNC_ENDPOINT": node.endpoint}
    res = snapcnc("ctl", "hold", env=env)
    assert res.returncode == 1 and "hold is refused in state IDLE" in res.stderr
    res = snapcnc("ctl", "feed", "50", env=env)
    assert res.returncode == 0 and json.loads(res.stdout)["feed"] == 0.5
    res = snapcnc("ctl", "version", env=env)
    assert res.returncode == 0 and json.loads(res.stdout)["protocol"] == messages.VERSION
    res = snapcnc("ctl", "command_log", env=env)
    assert res.returncode == 0 and json.loads(res.stdout)["entries"][-1]["command"] == "feed"
    log = _cmd(node, "command_log")["entries"]  # the thesis's command log (§5.3)
    assert [e["command"] for e in log][-3:] == ["hold", "hold", "feed"]
    assert log[-2]["outcome"].startswith("refused: hold is refused in state IDLE")
    assert log[-1]["outcome"] == "ok" and log[-1]["state_before"] == "idle"
    pos = _cmd(node, "position_log")  # and its position log: what the machine ran
    rows = np.array(pos["rows"])
    assert pos["job"] == 8 and pos["columns"] == ["period", "path_time", "x", "y", "z"]
    assert len(rows) > 1000 and np.all(np.diff(rows[:, 0]) > 0)
    assert rows[-1, 2] == pytest.approx(0.0, abs=1e-9) and rows[:, 2].max() > 50


def test_ctl_run_summarises_and_ctl_watch_follows_the_status(machine, tmp_path):
    """#19 item 9: `ctl run` prints what `snapcnc run` prints (the job report as JSON with
    --json); `ctl watch` a line of status at a time, JSON lines with --json, while a
    program runs."""
    node, got, status, up = machine
    env = {"SNAPCNC_ENDPOINT": node.endpoint}
    prog = tmp_path / "x.ngc"
    prog.write_text("G21 G90\nG1 X30 F1200\nG0 X0\nM30\n")  # about 2 s
    res = snapcnc("ctl", "run", str(prog), env=env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("x.ngc: completed") and "cycle time" in res.stdout
    assert "axis    steps" in res.stdout
    watcher = subprocess.Popen([sys.executable, "-m", "snapcnc", "ctl", "watch", "3",
                                "--every", "0.1"], cwd=ROOT, env={**os.environ, **env},
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    res = snapcnc("ctl", "run", str(prog), "--json", env=env)
    out, err = watcher.communicate(timeout=30)
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)  # the job report
    assert s["completed"] and s["final_steps"] == [0, 0, 0]
    lines = out.splitlines()
    assert watcher.returncode == 0 and len(lines) >= 10, (out, err)
    assert any(line.startswith("AUTO") for line in lines), out
    assert all(" mm/s  feed " in line for line in lines)
    res = snapcnc("ctl", "watch", "0.3", "--json", env=env)
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    assert res.returncode == 0 and rows and rows[-1]["state"] == "idle"
    res = snapcnc("ctl", "watch", "-1", env=env)
    assert res.returncode == 2 and "usage: watch" in res.stderr


def test_a_program_loads_from_a_path_on_the_machine(machine, tmp_path):
    """From the program folders only (by default the machine's working directory, here
    the repository, and examples/), regular files only."""
    node, got, status, up = machine
    with tempfile.TemporaryDirectory(dir=ROOT, prefix=".test-programs-") as folder:
        prog = Path(folder) / "p.ngc"
        prog.write_text("G21 G90\nG1 X4 F600\nM30\n")
        node.request("interpreter", "load", LoadProgram(10, "", path=str(prog), speed=0.0))
        rep = _report(got, 10, up)
        assert rep.completed and rep.name == "p.ngc" and rep.final_steps == [640, 0, 0]
        with pytest.raises(RequestFailed, match="load_program.path: cannot read"):
            node.request("interpreter", "load", LoadProgram(11, "x",
                                                            path=str(Path(folder) / "no")))
        with pytest.raises(RequestFailed, match="give text or path, not both"):
            node.request("interpreter", "load", LoadProgram(12, "x", "G0 X1",
                                                            path=str(prog)))
        fifo = Path(folder) / "fifo.ngc"
        os.mkfifo(fifo)
        with pytest.raises(RequestFailed, match="not a regular file"):
            node.request("interpreter", "load", LoadProgram(13, "x", path=str(fifo)))
    outside = tmp_path / "p.ngc"
    outside.write_text("G1 X1\n")
    for path in (str(outside), "/etc/shadow", str(ROOT / "examples" / ".." / ".." / "x")):
        with pytest.raises(RequestFailed, match="outside the program folders"):
            node.request("interpreter", "load", LoadProgram(14, "x", path=path))


MALFORMED = [b"{", b"null", b"[]", b"\xff\xfe\x00garbage", b'"text"', b"{}",
             b'{"type":"nope","v":1}', b'{"type":"feed_override","v":99,"override":1}',
             b'{"type":"feed_override","v":1,"override":"fast"}',
             b'{"type":"feed_override","v":1,"override":1,"extra":2}',
             b'{"type":"load_program","v":1,"job":-1}',
             b'{"type":"load_program","v":1,"job":1,"name":"x","text":"G1 X1","profile":7}',
             bytes(range(256)) * 64, b"a" * 2_000_000]


def _commands_of(node, process) -> list[str]:
    """The process's own list of commands, from the refusal of one it does not have."""
    with pytest.raises(RequestFailed) as exc:
        node.request(process, "no_such_command", timeout=5.0)
    assert exc.value.error.code == "unknown_command"
    return exc.value.error.message.split("(it has ", 1)[1].rstrip(")").split(", ")


def test_fuzzing_every_command_with_malformed_payloads_kills_nothing(machine):
    """Every command of every process, each malformed payload: a structured error reply
    (never silence, never an ok), and every process still alive and working after."""
    node, got, status, up = machine
    seen = 0
    for process in (*keys.PROCESSES, keys.LAUNCHER):
        for name in _commands_of(node, process):
            for payload in MALFORMED:
                replies = list(node.session.get(keys.command(CFG.name, process, name),
                                                payload=payload, timeout=10.0))
                assert len(replies) == 1 and replies[0].err is not None, (process, name)
                err = messages.decode(replies[0].err.payload.to_bytes())
                assert err.code in ("malformed", "unknown_type", "unsupported_version",
                                    "invalid_field", "oversized", "refused"), (process, name,
                                                                                err)
                seen += 1
    assert seen >= 20 * len(MALFORMED)
    assert set(keys.PROCESSES) <= node.alive_set()
    node.request("interpreter", "load", LoadProgram(9, "x.ngc", "G0 X3\n", speed=0.0))
    assert _report(got, 9, up).completed


CHORDS = "G21 G90 G17\nG0 X20 Y0\nF3000\n" + "\n".join(
    f"G1 X{20 * np.cos(2 * np.pi * i / 720):.4f} Y{20 * np.sin(2 * np.pi * i / 720):.4f}"
    for i in range(1, 721)) + "\nM30\n"
FINE_CHORDS = "G21 G90 G17\nG0 X20 Y0\nF3000\n" + "\n".join(  # 0.05 mm: 1,000 a second,
    f"G1 X{20 * np.cos(2 * np.pi * i / 2513):.4f} Y{20 * np.sin(2 * np.pi * i / 2513):.4f}"
    for i in range(1, 3 * 2513 + 1)) + "\nM30\n"  # three laps (one the blender planned
# whole before the executor ran out of it)


def test_hold_inside_a_stretch_of_short_moves_stops_on_the_path(machine):
    """The look-ahead's filtered parts hold like any move: in the middle of 720 chords the
    machine decelerates along the path within the limits, stays there, and resumes to
    the exact end."""
    node, got, status, up = machine
    node.request("interpreter", "load", LoadProgram(5, "chords.ngc", CHORDS, "snap", 1.0))
    _wait_state(status, "auto")
    _wait_job_clock(status, 2.0)  # well inside the circle (about 4.4 s in all)
    # the motion started once the trajectory outran the link (Retimer.may_start)
    assert any(e.kind == "under_way" and e.job == 5 for e in got["events"])
    assert _cmd(node, "hold")["state"] == "hold"
    t_cmd = time.monotonic()
    while True:  # held: at rest with the job's clock stopped (the program has rests too)
        ended = [r for r in got["reports"] if r.job == 5]
        assert not ended, f"the job ended while held: {ended[0].error} ({_events(got)})"
        assert time.monotonic() - t_cmd < 6.0, (  # (a ramp is fitted where the limits allow)
            f"not held after 6 s: {status[-1].state} at t={status[-1].t} ({_events(got)})")
        before = status[-1]
        time.sleep(0.2)
        now = status[-1]
        if now.state == "hold" and _speed(now) <= 1e-9 and now.t == before.t:
            break
    held = np.array(status[-1].position)
    radius = float(np.hypot(held[0], held[1]))
    assert abs(radius - 20.0) < 0.1 and not (abs(held[0] - 20.0) < 1e-6 and held[1] == 0.0)
    time.sleep(0.3)
    assert np.array_equal(np.array(status[-1].position), held)
    assert _cmd(node, "resume")["state"] == "auto"
    rep = _report(got, 5, up)
    assert rep.completed and rep.violations == [] and rep.machine_state == "ok"
    assert rep.final_steps == [3200, 0, 0]  # (20, 0, 0) at 160 steps/mm


def test_a_late_trajectory_holds_on_the_path_and_goes_on_within_the_limits(machine):
    """The blender stopped (SIGSTOP, well inside the lease) while the machine runs a
    circle of 0.05 mm chords (1,000 a second, three laps: the blender is not far ahead, as
    it is of the 720 chords, which it plans whole in half a second): the trajectory comes
    late, the executor holds on the path where what is final allows — not at the end of
    the last part known, which the next part overlaps (a hold there stopped the clock
    while the motion went on: a jump the machine refused) — and goes on when the blender does; the job completes with every limit."""
    node, got, status, up = machine
    pid = node.request("blender", "info", timeout=5).pid
    node.request("interpreter", "load", LoadProgram(6, "chords.ngc", FINE_CHORDS, "snap",
                                                    1.0))
    _wait_state(status, "auto")
    _wait_job_clock(status, 0.2)
    os.kill(pid, signal.SIGSTOP)
    try:  # until the executor holds for it, at most 2.4 s (inside the 3 s lease: how far
        # ahead the blender was when stopped varies, up to the executor's 2 s)
        stopped = time.monotonic()
        while time.monotonic() - stopped < 2.4 and \
                not any(e.kind == "starved" and e.job == 6 for e in got["events"]):
            time.sleep(0.02)
        time.sleep(0.2)
    finally:
        os.kill(pid, signal.SIGCONT)
    rep = _report(got, 6, up)
    kinds = [e.kind for e in got["events"] if e.job == 6]
    assert "starved" in kinds and "fed" in kinds
    assert rep.completed and rep.violations == [] and rep.machine_state == "ok", rep
    assert rep.final_steps == [3200, 0, 0]


def test_a_stop_while_the_machine_has_not_taken_the_start_still_ends_the_job(machine):
    """The executor takes a program (so `stop` is allowed) before the machine has taken
    its start: a stop in that window ends the job once it has, not a stream end the
    machine drops as the start repeated (on a busy computer the job waited forever)."""
    node, got, status, up = machine
    pid = node.request("hardware_sim", "info", timeout=5).pid
    os.kill(pid, signal.SIGSTOP)  # (well inside the 3 s lease: not taken for hung)
    try:
        node.request("interpreter", "load", LoadProgram(7, "x.ngc", "G0 X3\n", start=False))
        deadline = time.monotonic() + 1.5
        while _cmd(node, "motion")["job"] != 7:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert _cmd(node, "stop")["state"] == "idle"
    finally:
        os.kill(pid, signal.SIGCONT)
    rep = _report(got, 7, up, timeout=20)
    assert not rep.completed and rep.error == "stopped by the operator"
    assert rep.final_steps == [0, 0, 0] and rep.machine_state == "ok"
    assert [e for e in got["events"] if e.kind == "process_lost"] == []
