"""Supervision under `snapcnc up`: a process that dies is started again, the machine
latches FAULT naming it and its exit, `reset` brings it back to IDLE with every process
alive, and the logs outlive it (`snapcnc ctl logs`)."""
from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import time

import pytest

from protocol import keys, messages
from protocol.bus import Node, RequestFailed
from protocol.config import parse_machine
from protocol.messages import Event, JobReport, LoadProgram
from tests.conftest import assert_cruised_then_rested_within_limits, encoder_x, processes_using

pytestmark = pytest.mark.integration
CFG = parse_machine()
SHORT = "G21 G90\nG1 X20 F3000\nG1 X0\nM30\n"
LONG = "G21 G90\nG1 X100 F3000\nG1 X0\nM30\n"  # 4.5 s in real time


@pytest.fixture
def up(endpoint, tmp_path):
    """`snapcnc up` in its own folder (its logs/ there), and a node to talk to it."""
    proc = subprocess.Popen([sys.executable, "-m", "snapcnc", "up", "--endpoint",
                             endpoint], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        with Node("test", CFG, endpoint) as node:
            node.wait_alive(list(keys.PROCESSES) + [keys.LAUNCHER], 60.0)
            yield proc, node, tmp_path
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert processes_using(endpoint) == []


def _pid(node: Node, process: str) -> int:
    return node.request(process, "info", timeout=10.0).pid


def _wait(what, timeout: float = 30.0, every: float = 0.1):
    deadline = time.monotonic() + timeout
    while True:
        got = what()
        if got:
            return got
        assert time.monotonic() < deadline, f"not within {timeout} s"
        time.sleep(every)


def _state(node: Node) -> dict:
    """The executor's state; while it is being started again, ``{"state": None}``."""
    try:
        return node.request("executor", "motion", timeout=10.0).data
    except RequestFailed:
        return {"state": None, "reason": ""}


def _run(node: Node, job: int, text: str, events: queue.Queue) -> JobReport:
    node.request("interpreter", "load", LoadProgram(job, "p.ngc", text, "snap", 1.0,
                                                    origin=None))
    deadline = time.monotonic() + 60
    while True:
        msg = events.get(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(msg, JobReport) and msg.job == job:
            return msg


def _events(node: Node) -> queue.Queue:
    q: queue.Queue = queue.Queue()
    node.subscribe(keys.events_any(CFG.name), lambda s: q.put(
        messages.decode(s.payload.to_bytes(), (JobReport, Event))))
    time.sleep(0.3)
    return q


def _reset_when_back(node: Node) -> dict:
    """`reset` is refused while a process is down; once it is back it clears FAULT."""
    def attempt():
        try:
            return node.request("executor", "reset", timeout=10.0).data
        except Exception as exc:  # refused: not every process is back yet
            assert "not running" in str(exc), exc
            return None
    return _wait(attempt, every=0.2)


def test_a_killed_planner_is_restarted_and_reset_brings_the_machine_back(up):
    proc, node, folder = up
    events = _events(node)
    old = _pid(node, "planner")
    os.kill(old, signal.SIGKILL)
    st = _wait(lambda: (s := _state(node))["state"] == "fault" and s)
    assert "planner" in st["reason"] and "SIGKILL" in st["reason"]
    lost = _wait(lambda: next((e for e in list(events.queue) if isinstance(e, Event)
                               and e.kind == "process_lost"), None))
    assert lost.data["process"] == "planner" and lost.data["restarting"]
    new = _wait(lambda: node.alive("planner") and _pid(node, "planner"))
    assert new != old
    assert _reset_when_back(node)["state"] == "idle"
    rep = _run(node, 1, SHORT, events)
    assert rep.completed and rep.violations == [] and rep.final_steps == [0, 0, 0]
    assert proc.poll() is None  # `up` is still up
    log = (folder / "logs" / CFG.name / "planner.log").read_text()
    assert "started again by the launcher" in log
    res = subprocess.run([sys.executable, "-m", "snapcnc", "ctl", "logs",
                          "planner", "5", "--endpoint", node.endpoint], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0 and "planner.log" in res.stdout, res.stderr
    assert len(res.stdout.strip().splitlines()) <= 6


def test_a_killed_executor_mid_job_comes_back_in_fault_and_reset_clears_it(up):
    """Without its executor the machine stops by itself on the path, within the limits
    (measured on its encoders: before, it ran what it held at 50 mm/s and stopped dead),
    and latches FAULT; the new executor starts in FAULT with the reason, and after `reset`
    the dead job's stream does not re-latch it: the next program runs."""
    proc, node, _ = up
    events = _events(node)
    counts = encoder_x(node, CFG)
    node.request("interpreter", "load", LoadProgram(7, "long.ngc", LONG, "snap", 1.0))
    time.sleep(1.5)  # cruising at 50 mm/s on the first 100 mm
    os.kill(_pid(node, "executor"), signal.SIGKILL)
    _wait(lambda: node.alive("executor") and (s := _state(node))["state"] == "fault"
          and "SIGKILL" in s["reason"], timeout=60)  # (the launcher's word on it)
    machine = _wait(lambda: (d := node.request("hardware_sim", "state").data)["state"]
                    != "ok" and d, timeout=10)  # (the machine's stop takes up to 1.2 s)
    assert machine["state"] == "fault" and "stopped on the path by the machine" in \
        machine["reason"], machine
    assert machine["steps"][1:] == [0, 0] and 0 < machine["steps"][0] < 100 * 160
    assert_cruised_then_rested_within_limits(counts, CFG)
    assert _reset_when_back(node)["state"] == "idle"
    time.sleep(1.0)  # a re-latch would show here
    assert _state(node)["state"] == "idle"
    assert node.request("hardware_sim", "state").data["state"] == "ok"
    here = _state(node)["here"]
    rep = _run(node, 8, f"G21 G90\nG1 X{here[0] + 5:.4f} F3000\nM30\n", events)
    assert rep.completed and rep.violations == [], rep.error
    assert proc.poll() is None


def test_logs_refuses_an_unknown_process(up):
    _, node, _ = up
    with pytest.raises(Exception, match="no process 'nobody'"):
        node.request(keys.LAUNCHER, "logs", messages.LogsRequest("nobody", 5))
    with pytest.raises(Exception, match="lines must be"):
        node.request(keys.LAUNCHER, "logs", messages.LogsRequest("planner", 0))
    reply = node.request(keys.LAUNCHER, "logs", messages.LogsRequest("planner", 3)).data
    assert json.dumps(reply) and len(reply["lines"]) <= 3
