"""`snapcnc report` says what happened: one `snapcnc up --record` session runs a job to
its end, one held and resumed, one stopped by the operator and one faulted (the planner
killed mid-move); the report of the recording gives each its outcome, the line and the
time it stopped, only the path it ran, and the live report's numbers."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from protocol import keys, messages
from protocol.bus import Node
from protocol.messages import Event, JobReport, LoadProgram, Status
from tests.conftest import ROOT, pid_of, processes_using, snapcnc
from tests.test_machine_processes import CFG

pytestmark = pytest.mark.integration
LONG = "G21 G90\nG1 X100 F3000\nG1 X0\nM30\n"  # two 2.2 s moves at 50 mm/s
# the faulted job's first move is longer: the fault must come within it however long the
# loss takes to be noticed on a busy computer (a CI run beside a second suite took 1.3 s)
FAULTED = "G21 G90\nG1 X140 F3000\nG1 X0\nM30\n"  # two 3 s moves
SHORT = "G21 G90\nG1 X20 Y5 F3000\nG0 X0 Y0\nM30\n"
STEP_MM = 1 / 160


def _wait(pred, what: str, up, timeout: float = 30.0):
    deadline = time.monotonic() + timeout
    while True:
        got = pred()
        if got:
            return got
        assert time.monotonic() < deadline and up.poll() is None, what
        time.sleep(0.02)


@pytest.fixture(scope="module")
def four_jobs(tmp_path_factory):
    """(report JSON, report exit code, {job: live JobReport}) of one recorded session."""
    from protocol.bus import free_endpoint
    endpoint = free_endpoint()
    out = tmp_path_factory.mktemp("rep") / "four.mcap"
    up = subprocess.Popen([sys.executable, "-m", "snapcnc", "up", "--record", str(out),
                           "--endpoint", endpoint], cwd=ROOT, stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    live: dict[int, JobReport] = {}
    status: list[Status] = []
    try:
        with Node("script", CFG, endpoint) as node:
            def on_event(sample):
                msg = messages.decode(sample.payload.to_bytes(), (JobReport, Event))
                if isinstance(msg, JobReport):
                    live[msg.job] = msg
            node.subscribe(keys.events_any(CFG.name), on_event)
            node.subscribe(keys.status(CFG.name, "executor"), lambda s: status.append(
                messages.decode(s.payload.to_bytes(), Status)))
            node.wait_alive(keys.PROCESSES + (keys.RECORDER,), 30)
            time.sleep(0.5)

            def load(job, text, speed):
                node.request("interpreter", "load", LoadProgram(job, f"j{job}.ngc", text,
                                                                "snap", speed))

            def at_path_time(job, t):  # the job's own clock, whatever the host does
                _wait(lambda: status and status[-1].job == job and status[-1].t >= t,
                      f"job {job} at {t} s", up)

            load(1, SHORT, 0.0)
            _wait(lambda: 1 in live, "job 1", up)
            load(2, LONG, 1.0)
            at_path_time(2, 1.0)
            node.request("executor", "hold")
            _wait(lambda: status[-1].state == "hold" and status[-1].rate == 0.0, "held", up)
            time.sleep(0.3)
            node.request("executor", "resume")
            _wait(lambda: 2 in live, "job 2", up, 60)
            load(3, LONG, 1.0)
            at_path_time(3, 1.0)
            node.request("executor", "stop")
            _wait(lambda: 3 in live, "job 3", up)
            planner = pid_of(endpoint, "services.planner", up)  # (before: scanning the
            load(4, FAULTED, 1.0)  # processes takes a while on a busy computer)
            at_path_time(4, 1.0)
            os.kill(planner, signal.SIGKILL)
            _wait(lambda: 4 in live, "job 4", up)
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=30)
    assert processes_using(endpoint) == []
    res = snapcnc("report", str(out), "--json")
    return json.loads(res.stdout), res.returncode, live


def test_each_job_is_reported_as_it_ended(four_jobs):
    rep, code, live = four_jobs
    jobs = {j["job"]: j for j in rep["jobs"]}
    assert [jobs[k]["outcome"] for k in (1, 2, 3, 4)] == [
        "completed", "completed", "stopped", "faulted"]
    assert [live[k].outcome for k in (1, 2, 3, 4)] == [
        "completed", "completed", "stopped", "faulted"]
    assert code == 1  # not every job completed
    for k, first in ((3, 100), (4, 140)):  # ended in the first move: the path it ran,
        j = jobs[k]  # not the program's
        assert j["line"] == 2 and not j["completed"]
        x = live[k].final_position[0]
        assert 40 < x < first
        assert j["path_length"] == pytest.approx(x, abs=2 * STEP_MM)
        assert j["cycle_time"] == j["path_time"] < 4.3
    assert jobs[1]["path_length"] == pytest.approx(2 * np.hypot(20, 5))
    assert jobs[2]["path_length"] == pytest.approx(200.0)
    assert jobs[2]["machine_time"] > jobs[2]["path_time"] + 0.3  # it stood still


def test_the_report_has_the_live_numbers_of_each_job(four_jobs):
    rep, _, live = four_jobs
    for j in rep["jobs"]:
        r = live[j["job"]]
        assert j["cycle_time"] == pytest.approx(r.cycle_time, rel=1e-9, abs=1e-9)
        assert j["path_time"] == pytest.approx(r.path_time, rel=1e-9, abs=1e-9)
        assert j["machine_time"] == pytest.approx(r.machine_time, rel=1e-12)
        assert j["line"] == r.line
        for d, axes in r.max_abs.items():
            for i, a in enumerate("xyz"):
                assert j["max_abs"][d][a] == pytest.approx(axes[i], rel=1e-9, abs=1e-9), \
                    (j["job"], d, a)
        if r.contour.get("error"):
            assert j["contour"] == {"error": r.contour["error"]}
        else:
            for k in ("contour", "tracking"):
                for s in ("rms", "max"):
                    assert j["contour"][k][s] == pytest.approx(r.contour[k][s], rel=1e-9)
    assert "no contour measurement" in live[2].contour["error"]  # the hold re-timed it
