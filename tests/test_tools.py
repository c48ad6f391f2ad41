"""The machine's tool table and subroutine files on the real process chain: a program
reads the table's offsets (G43), calls a subroutine from a file of its own (the program's
folder, then ``machine.subroutine_path``), and its G10 L1 is written back to the table
(LinuxCNC's ``.tbl``), which then lists what a later program and ``tools`` see; a tool the
table does not list is refused before anything moves."""
from __future__ import annotations

import json
import signal
import time

import pytest

from protocol import keys, messages
from protocol.bus import Node, RequestFailed
from protocol.config import parse_machine
from protocol.messages import Event, JobReport, LoadProgram
from tests.conftest import processes_using
from tests.test_processes import _start

MACHINE = """
[machine]
name = "tooler"
tool_table = "tools.tbl"
subroutine_path = ["lib"]
program_dirs = ["{folder}"]
"""


def _report(reports, job, timeout=60.0) -> JobReport:
    deadline = time.monotonic() + timeout
    while True:
        for r in reports:
            if r.job == job:
                return r
        assert time.monotonic() < deadline, f"no report of job {job}"
        time.sleep(0.05)


@pytest.mark.integration
def test_a_program_uses_the_tool_table_and_a_subroutine_file_and_its_g10_l1_is_kept(
        endpoint, tmp_path):
    (tmp_path / "tools.tbl").write_text("T1 P1 Z5 D6 ;six mm end mill\n")
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "lift.ngc").write_text("o<lift> sub\nG0 Z#1\no<lift> endsub\n")
    (tmp_path / "over.ngc").write_text("o<over> sub\nG0 X#1\no<over> endsub\n")
    (tmp_path / "p.ngc").write_text("T1 M6 G43\nG0 X1 Z0\no<lift> call [2]\no<over> call [3]\n"
                                    "G10 L1 P1 Z7 R2\nM2\n")
    machine = tmp_path / "tooler.toml"
    machine.write_text(MACHINE.format(folder=tmp_path))
    cfg = parse_machine(machine.read_text())
    up = _start(["snapcnc", "up", "--machine", str(machine)], endpoint)
    reports: list[JobReport] = []
    try:
        with Node("observer", cfg, endpoint) as node:
            node.subscribe(keys.events_any(cfg.name), lambda s: reports.append(
                m) if isinstance(m := messages.decode(s.payload.to_bytes(), (JobReport, Event)),
                                 JobReport) else None)
            node.wait_alive(keys.PROCESSES, 30)
            time.sleep(0.3)
            node.request("interpreter", "load", LoadProgram(1, "", "", path=str(
                tmp_path / "p.ngc"), speed=0.0), timeout=10.0)
            rep = _report(reports, 1)
            assert rep.completed, rep
            assert rep.final_position == pytest.approx([3.0, 0.0, 7.0])  # Z2 + the 5 mm tool
            table = node.request("interpreter", "tools", timeout=10.0).data
            assert table["only_listed"] and table["file"] == str(tmp_path / "tools.tbl")
            assert table["tools"] == [{"tool": 1, "pocket": 1, "offsets": {"z": 7.0},
                                       "diameter": 4.0, "comment": "six mm end mill"}]
            assert (tmp_path / "tools.tbl").read_text().startswith("T1 P1 Z+7.000000 D4")
            with pytest.raises(RequestFailed, match="Requested tool 2 not found in the tool "
                               "table"):
                node.request("interpreter", "load", LoadProgram(2, "q.ngc", "T2 M6\nM2\n",
                                                                validate=True), timeout=10.0)
            node.request("interpreter", "load", LoadProgram(
                3, "r.ngc", "G0 X0 Z0\nT1 M6 G43\nG0 Z0\nM2\n", speed=0.0), timeout=10.0)
            assert _report(reports, 3).final_position == pytest.approx([0.0, 0.0, 7.0])
    finally:
        if up.poll() is None:
            up.send_signal(signal.SIGINT)
            up.communicate(timeout=30)
        assert up.returncode == 0
        assert processes_using(endpoint) == []


def test_check_and_plan_read_the_machines_tool_table_and_the_programs_subroutine_files(
        tmp_path):
    from tests.conftest import snapcnc
    (tmp_path / "tools.tbl").write_text("T1 P1 Z5 ;\n")
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "lift.ngc").write_text("o<lift> sub\nG0 Z#1\no<lift> endsub\n")
    (tmp_path / "over.ngc").write_text("o<over> sub\nG0 X#1\no<over> endsub\n")
    program = tmp_path / "p.ngc"
    program.write_text("T1 M6 G43\nG0 Z0\no<lift> call [2]\no<over> call [3]\nM2\n")
    machine = tmp_path / "m.toml"
    machine.write_text(MACHINE.format(folder=tmp_path))
    res = snapcnc("check", "--machine", str(machine), str(program), "--json")
    (out,) = json.loads(res.stdout)
    assert res.returncode == 0 and out["valid"], res.stderr
    assert out["bbox"] == [[0.0, 0.0, 0.0], [3.0, 0.0, 7.0]]  # Z2 + the table's 5 mm
    plan = json.loads(snapcnc("plan", "--machine", str(machine), str(program), "--json").stdout)
    assert [b["line"] for b in plan["blocks"] if b["kind"] == "rapid"] == [2, 3, 4]
    program.write_text("T2 M6\nM2\n")
    res = snapcnc("check", "--machine", str(machine), str(program))
    assert res.returncode == 1 and f"{program}:1:1: Requested tool 2 not found in the tool " \
        "table" in res.stderr
    (tmp_path / "tools.tbl").write_text("T1 P1 Z5 ;\nT1 P2 ;\n")
    res = snapcnc("check", "--machine", str(machine), str(program))
    assert res.returncode == 2 and "tools.tbl:2: tool T1 is listed twice" in res.stderr


def test_the_machine_files_tool_table_and_subroutine_path_are_checked_and_named(tmp_path):
    from protocol.config import ConfigError
    from tests.conftest import snapcnc
    for text, word in [('[machine]\nsubroutine_path = "lib"\n', "machine.subroutine_path"),
                       ("[machine]\ntool_table = 3\n", "machine.tool_table")]:
        with pytest.raises(ConfigError, match=word.replace(".", r"\.")):
            parse_machine(text, "m.toml")
    machine = tmp_path / "m.toml"
    machine.write_text('[machine]\ntool_table = "missing.tbl"\n')
    (tmp_path / "p.ngc").write_text("G0 X1\nM2\n")
    res = snapcnc("check", "--machine", str(machine), str(tmp_path / "p.ngc"))
    assert res.returncode == 2 and "missing.tbl: cannot read the tool table" in res.stderr


@pytest.mark.integration
def test_snapcnc_run_finds_a_subroutine_file_beside_the_program(endpoint, tmp_path):
    from tests.conftest import snapcnc
    (tmp_path / "lift.ngc").write_text("o<lift> sub\nG0 Z#1\no<lift> endsub\n")
    (tmp_path / "p.ngc").write_text("G0 X2\no<lift> call [3]\nM2\n")
    res = snapcnc("run", str(tmp_path / "p.ngc"), "--json", "--speed", "max",
                  env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["completed"] and [s["final_position"]["steps"][a] for a in "xyz"] == [
        2 * 160, 0, 3 * 160]
    assert processes_using(endpoint) == []
