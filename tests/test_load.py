"""Real time on a busy computer: with two CPU-bound busy processes per core beside them
(bounded in time, stopped after), the README's first command, the butterfly in real
time, a jog and a hold/resume each complete with zero underruns and zero clock slips.

The butterfly runs with the trapezoid profile here (27.5 s; its snap profile takes 80 s,
run by ``python -m benchmarks.realtime`` at every load level)."""
from __future__ import annotations

import json
import queue
import signal

import pytest

from benchmarks.busy import busy
from protocol import keys, messages
from protocol.bus import Node
from protocol.config import parse_machine
from protocol.messages import JobReport
from tests.conftest import EXAMPLES, processes_using, snapcnc
from tests.test_processes import _start
from tests.test_scripts import _script

pytestmark = pytest.mark.integration
BUSY_PER_CORE = 2
BOUND_S = 400.0  # the busy processes end by themselves after this, whatever happens


@pytest.fixture(scope="module")
def loaded():
    with busy(BUSY_PER_CORE, BOUND_S) as n:
        yield n


def _clean(s: dict) -> None:
    assert s["completed"], s["error"]
    assert s["underruns"] == 0 and s["clock_slips"] == 0, s
    assert s["violations"] == []


def test_the_readme_first_command_under_load(loaded, endpoint):
    res = snapcnc("run", str(EXAMPLES / "square.ngc"), "--json",
                  env={"SNAPCNC_ENDPOINT": endpoint}, timeout=300)
    assert res.returncode == 0, res.stderr
    _clean(json.loads(res.stdout))
    assert processes_using(endpoint) == []


def test_the_butterfly_in_real_time_under_load(loaded, endpoint):
    res = snapcnc("run", str(EXAMPLES / "butterfly.ngc"), "--json", "--profile",
                  "trapezoid", env={"SNAPCNC_ENDPOINT": endpoint}, timeout=300)
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    _clean(s)
    assert s["cycle_time"] > 20  # it did run in real time
    assert processes_using(endpoint) == []


def test_a_jog_and_a_hold_resume_under_load(loaded, endpoint, tmp_path):
    prog = tmp_path / "line.ngc"
    prog.write_text("G21 G90\nG1 X80 F3000\nG1 X0\nM30\n")
    reports: queue.Queue = queue.Queue()
    up = _start(["snapcnc", "up"], endpoint)
    try:
        with Node("test", parse_machine(), endpoint) as node:
            node.wait_alive(keys.PROCESSES, 60.0)
            node.subscribe(keys.events(node.machine, "executor"), lambda s: (
                s.payload.to_bytes().startswith(b'{"type":"job_report"')
                and reports.put(messages.decode(s.payload.to_bytes(), JobReport))))
            jog = _script("jog.py", "--hold", "0.5", "--step", "2.5", endpoint=endpoint)
            out, err = jog.communicate(timeout=180)
            assert jog.returncode == 0, out + err
            hold = _script("hold_resume.py", str(prog), "--hold-after", "1.0", "--hold-for",
                           "0.5", endpoint=endpoint)
            out, err = hold.communicate(timeout=180)
            assert hold.returncode == 0, out + err
            assert "completed" in out
            got = []
            while not reports.empty():
                got.append(reports.get())
            assert any(r.job >= messages.JOG_JOBS for r in got)
            assert any(r.job < messages.JOG_JOBS for r in got)
            for r in got:
                assert r.completed and r.violations == [], r.error
                assert r.underruns == 0 and r.clock_slips == 0, (r.job, r.underruns,
                                                                 r.clock_slips)
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=30)
    assert processes_using(endpoint) == []
