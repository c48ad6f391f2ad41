"""Faults on the motion path: SIGKILL (dies: its liveliness token goes at once) and
SIGSTOP (hangs: its token goes at the lease) of each process during a run in real time —
the outcome, the reason the executor reports, and that commanded steps and encoder counts
still agree.  The processes are started as `snapcnc run` starts them, but nothing tears
the rest down when one goes, so the survivors can be asked what happened."""
from __future__ import annotations

import os
import queue
import signal
import time

import pytest
import zenoh

from protocol import keys, messages
from protocol.config import parse_machine
from protocol.messages import Event, JobReport, LoadProgram, Status
from snapcnc.supervisor import Supervisor
from tests.conftest import assert_cruised_then_rested_within_limits, encoder_x, processes_using

pytestmark = pytest.mark.integration
CFG = parse_machine()
# 11 s in real time: a hang is seen at the lease (3 s) after the signal, mid-way through
# the third move
LONG = "G21 G90\nG1 X100 F3000\nG1 X0\nG1 X100\nG1 X0\nG1 X100\nM30\n"


def _run_and_signal(endpoint: str, victim: str, sig: int):
    reports: queue.Queue = queue.Queue()
    status: list[Status] = []
    with Supervisor(CFG, endpoint, None) as sup:
        node = sup.node

        def on_event(sample):
            msg = messages.decode(sample.payload.to_bytes(), (JobReport, Event))
            if isinstance(msg, JobReport):
                reports.put(msg)
        node.subscribe(keys.events_any(CFG.name), on_event)
        node.subscribe(keys.status(CFG.name, "executor"), lambda s: status.append(
            messages.decode(s.payload.to_bytes(), Status)))
        time.sleep(0.3)
        node.request("interpreter", "load", LoadProgram(1, "long.ngc", LONG, "snap", 1.0))
        time.sleep(2.0)  # in the first 100 mm move, at 50 mm/s
        pid = sup.pids()[victim]
        os.kill(pid, sig)
        try:
            rep = reports.get(timeout=20)
            time.sleep(0.3)
            machine = None
            if victim != "hardware_sim":
                machine = node.request("hardware_sim", "state", timeout=5).data
            state = status[-1].state if status else None
        finally:
            if sig == signal.SIGSTOP:
                os.kill(pid, signal.SIGCONT)
    return rep, machine, state


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["kill", "hang"])
@pytest.mark.parametrize("victim", ["interpreter", "planner", "blender"])
def test_an_upstream_process_lost_stops_on_the_path_and_latches_fault(endpoint, victim,
                                                                      sig):
    """The machine is fine, so the executor stops along the path within the limits
    (a hold ramp), ends the job and latches FAULT naming the process."""
    rep, machine, state = _run_and_signal(endpoint, victim, sig)
    assert not rep.completed and f"{victim} lost during the job" in rep.error
    assert rep.machine_state == "ok" and rep.violations == []
    x = rep.final_steps[0] / 160
    assert 0 < x <= 100 and rep.final_steps[1:] == [0, 0]  # on the path, not at its end
    assert rep.cycle_time == rep.path_time  # where it ended, not the program's end
    assert rep.outcome == "faulted" and rep.line >= 2  # (a hang is seen later)
    for axis, count in rep.encoder_counts.items():
        assert abs(count - rep.final_steps["xyz".index(axis)]) <= 1
    assert machine["steps"] == rep.final_steps  # the machine agrees, and stands there
    for axis, count in machine["encoder_counts"].items():
        assert abs(count - machine["steps"]["xyz".index(axis)]) <= 1
    assert state == "fault"
    assert processes_using(endpoint) == []


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["kill", "hang"])
def test_the_machine_lost_ends_the_job_at_once_and_latches_fault(endpoint, sig):
    """Nothing can be stopped along the path without the machine: the job ends, FAULT
    names the machine (a real coprocessor stops stepping when its link goes quiet, as the
    simulated one does on an underrun)."""
    rep, _, state = _run_and_signal(endpoint, "hardware_sim", sig)
    assert not rep.completed and "hardware_sim lost during the job" in rep.error
    assert state == "fault"
    assert processes_using(endpoint) == []


def test_a_hung_executor_is_stopped_on_the_path_by_the_machine(endpoint):
    """SIGSTOP of the executor for 2 s (under its 3 s lease) mid-move: the link goes quiet
    and the machine, before it runs dry, slows what it holds to rest on the path (before:
    it ran it out at 50 mm/s and stopped dead, an underrun) and latches FAULT; the executor,
    back, ends the job with it."""
    reports: queue.Queue = queue.Queue()
    with Supervisor(CFG, endpoint, None) as sup:
        node = sup.node
        node.subscribe(keys.events_any(CFG.name), lambda s: isinstance(
            m := messages.decode(s.payload.to_bytes(), (JobReport, Event)), JobReport)
            and reports.put(m))
        counts = encoder_x(node, CFG)
        time.sleep(0.3)
        node.request("interpreter", "load", LoadProgram(1, "long.ngc", LONG, "snap", 1.0))
        time.sleep(2.0)  # in the first 100 mm move, at 50 mm/s
        pid = sup.pids()["executor"]
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(2.0)
        finally:
            os.kill(pid, signal.SIGCONT)
        rep = reports.get(timeout=20)
        machine = node.request("hardware_sim", "state", timeout=5).data
    assert machine["state"] == "fault" and "no frame for" in machine["reason"] and \
        "stopped on the path by the machine" in machine["reason"], machine
    assert not rep.completed and rep.machine_state == "fault"
    assert machine["steps"][1:] == [0, 0] and 0 < machine["steps"][0] < 100 * 160
    assert_cruised_then_rested_within_limits(counts, CFG)
    assert processes_using(endpoint) == []


def test_a_long_dwell_is_not_taken_for_a_lost_executor(endpoint):
    """A 2 s dwell fills the link's window with one entry: the link is quiet with little
    held, but the executor may send nothing — the machine must not stop by itself."""
    reports: queue.Queue = queue.Queue()
    with Supervisor(CFG, endpoint, None) as sup:
        sup.node.subscribe(keys.events_any(CFG.name), lambda s: isinstance(
            m := messages.decode(s.payload.to_bytes(), (JobReport, Event)), JobReport)
            and reports.put(m))
        time.sleep(0.3)
        sup.node.request("interpreter", "load", LoadProgram(
            1, "dwell.ngc", "G21 G90\nG1 X10 F3000\nG4 P2\nG1 X0\nM30\n", "snap", 1.0))
        rep = reports.get(timeout=30)
    assert rep.completed and rep.machine_state == "ok", rep.error
    assert rep.final_steps == [0, 0, 0]
    assert processes_using(endpoint) == []


@pytest.mark.parametrize("victim", ["planner", "executor", "hardware_sim"])
def test_a_stall_of_a_second_is_not_taken_for_a_dead_process(endpoint, victim):
    """SIGSTOP for 1.2 s (what a loaded host may do to a process), then SIGCONT: the
    liveliness token stays (the 3 s lease), nobody is declared lost. (The machine may
    underrun if the executor is the one stopped: that is the link's business, tested in
    test_machine_processes.)"""
    with Supervisor(CFG, endpoint, None) as sup:
        node = sup.node
        lost: list[str] = []
        node.session.liveliness().declare_subscriber(
            keys.alive_any(CFG.name), lambda s: s.kind == zenoh.SampleKind.DELETE
            and lost.append(str(s.key_expr)))
        time.sleep(0.3)
        pid = sup.pids()[victim]
        os.kill(pid, signal.SIGSTOP)
        time.sleep(1.2)
        os.kill(pid, signal.SIGCONT)
        time.sleep(3.5)  # past the lease: a broken one would have shown by now
        assert lost == [] and node.alive(victim)
        assert node.request(victim, "info", timeout=5).pid == pid


def test_a_killed_process_is_seen_in_milliseconds(endpoint):
    """SIGKILL closes the process's connection: its token goes at once, not at the lease."""
    with Supervisor(CFG, endpoint, None) as sup:
        node = sup.node
        gone: queue.Queue = queue.Queue()
        node.session.liveliness().declare_subscriber(
            keys.alive(CFG.name, "planner"), lambda s: s.kind == zenoh.SampleKind.DELETE
            and gone.put(time.monotonic()))
        time.sleep(0.3)
        t0 = time.monotonic()
        os.kill(sup.pids()["planner"], signal.SIGKILL)
        seen = gone.get(timeout=10) - t0
        assert seen < 0.5, seen  # well under the 3 s lease
