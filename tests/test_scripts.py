"""The example scripts in examples/scripts/ against live processes (`snapcnc up`)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from protocol.messages import REGISTRY
from tests.conftest import EXAMPLES, ROOT, processes_using, snapcnc
from tests.test_processes import _start

pytestmark = pytest.mark.integration
SCRIPTS = ROOT / "examples" / "scripts"


def _script(name: str, *args: str, endpoint: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(SCRIPTS / name), "--endpoint", endpoint,
                             *args], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))


def test_scripts_run_a_program_and_watch_it(endpoint):
    up = _start(["snapcnc", "up"], endpoint)
    try:
        watch = _script("watch_status.py", "--until-report", "--seconds", "60",
                        endpoint=endpoint)
        run = _script("run_program.py", str(EXAMPLES / "square.ngc"), "--speed", "2",
                      endpoint=endpoint)
        out, err = run.communicate(timeout=120)
        assert run.returncode == 0, out + err
        assert "completed" in out and "x=0.0000 y=0.0000 z=0.0000 mm" in out
        assert "contour error RMS" in out
        w_out, w_err = watch.communicate(timeout=60)
        assert watch.returncode == 0, w_err
        assert "status job" in w_out  # telemetry while it ran
        assert "report job" in w_out and "completed" in w_out
        assert "event interpreter program" in w_out
        bad = _script("run_program.py", str(ROOT / "README.md"), endpoint=endpoint)
        out, err = bad.communicate(timeout=60)
        assert bad.returncode == 1 and "refused: bad_program" in err
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=20)
    assert processes_using(endpoint) == []


def test_the_hold_and_resume_script_stops_on_the_path_and_finishes(endpoint, tmp_path):
    prog = tmp_path / "line.ngc"
    prog.write_text("G21 G90\nG1 X80 F3000\nG1 X0\nM30\n")
    up = _start(["snapcnc", "up"], endpoint)
    try:
        run = _script("hold_resume.py", str(prog), "--hold-after", "1.0", "--hold-for",
                      "0.5", endpoint=endpoint)
        out, err = run.communicate(timeout=120)
        assert run.returncode == 0, err
        assert "hold: hold" in out and "resume: auto" in out
        stopped = out.split("position x=", 1)[1].split()[0]
        assert 0 < float(stopped) < 80  # held mid-move, on the path
        assert "completed: final position x=0.0000 y=0.0000 z=0.0000 mm" in out
        again = _script("hold_resume.py", str(prog), "--hold-after", "0.1", "--feed", "250",
                        endpoint=endpoint)
        out, err = again.communicate(timeout=60)
        assert again.returncode != 0 and "feed refused: invalid_field" in err
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=20)
    assert processes_using(endpoint) == []


def test_schema_prints_every_message_type():
    res = snapcnc("schema")
    assert res.returncode == 0
    schemas = json.loads(res.stdout)
    assert set(schemas) == set(REGISTRY)
    assert all(s["type"] == "object" for s in schemas.values())
    one = snapcnc("schema", "job_report")
    assert json.loads(one.stdout)["title"] == "job_report"
    res = snapcnc("schema", "nope")
    assert res.returncode == 2 and "no message type 'nope'" in res.stderr


def test_the_jog_script_jogs_steps_and_retargets(endpoint):
    up = _start(["snapcnc", "up"], endpoint)
    try:
        run = _script("jog.py", "--axis", "y", "--hold", "0.4", "--step", "2.5",
                      "--to", "20,-10,5", endpoint=endpoint)
        out, err = run.communicate(timeout=120)
        assert run.returncode == 0, err
        lines = out.splitlines()
        assert lines[0] == "continuous y+: manual"
        released = float(lines[1].split("y=")[1].split()[0])
        assert 0 < released < 20 and "x=0.0000" in lines[1] and "within" in lines[1]
        # two increments from there (both printed to 4 decimals: a position on a
        # half-step, 1/160 mm, may round either way)
        stepped = float(lines[2].split("y=")[1].split()[0])
        assert abs(stepped - (released + 5.0)) <= 1.5e-4, lines[2]
        assert lines[3] == "re-targeted mid-move to [20.0, -10.0, 5.0]"
        assert "at rest at x=20.0000 y=-10.0000 z=5.0000 mm, within the limits" in lines[4]
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=20)
    assert processes_using(endpoint) == []
