"""Attacks from someone on the same bus, replayed against live processes (issue 23):
wildcard spellings of operator commands, forged step frames, forged gaps, a job id used
again, a forged end acknowledgement.  Each was a bypass or a crash before its fix."""
from __future__ import annotations

import queue
import time

import numpy as np
import pytest

from protocol import frames, keys, messages
from protocol.config import parse_machine
from protocol.messages import Credit, ErrorReply, Event, JobReport, JobStart, LoadProgram
from snapcnc.supervisor import Supervisor
from tests.conftest import processes_using, report_from

pytestmark = pytest.mark.integration
CFG = parse_machine()
M = CFG.name
LONG = "G21 G90\nG1 X60 F3000\nG1 X0\nM30\n"  # about 2.9 s in real time


@pytest.fixture
def machine(endpoint):
    with Supervisor(CFG, endpoint, None) as sup:
        node = sup.node
        got: queue.Queue = queue.Queue()
        node.subscribe(keys.events_any(M), lambda s: got.put(
            messages.decode(s.payload.to_bytes(), (JobReport, Event))))
        time.sleep(0.3)
        yield sup, node, got
        assert all(p.poll() is None for p in sup.procs.values())  # every process alive
    assert processes_using(endpoint) == []


def _machine(node) -> dict:
    return node.request("hardware_sim", "state").data


@pytest.mark.parametrize("key", ["snapcnc/@v1/**/executor/cmd/estop",
                                 f"snapcnc/@v1/{M}/*/cmd/estop",
                                 f"snapcnc/@v1/{M}/executor/**/estop",
                                 f"snapcnc/@v1/{M}/executor/cmd/*",
                                 f"snapcnc/@v1/{M}/**/cmd/jog"])
def test_a_wildcard_spelling_of_a_command_is_refused(machine, key):
    """The access rules name keys: a wildcard query reached the handler past them and the
    command was taken from its last chunk.  Now a command is only its exact key."""
    _, node, _ = machine
    jog = messages.encode(messages.Jog("increment", "x", distance=5.0))
    replies = list(node.session.get(key, payload=jog if key.endswith("jog") else None,
                                    timeout=5))
    assert replies and all(r.err is not None for r in replies)
    for r in replies:
        err = messages.decode(r.err.payload.to_bytes(), ErrorReply)
        assert err.code == "refused" and "exact key" in err.message
    time.sleep(0.5)
    assert node.request("executor", "motion").data["state"] == "idle"
    st = _machine(node)
    assert st["state"] == "ok" and st["steps"] == [0, 0, 0]


def _forge_frames(node, job: int, steps_per_period: int, n: int = 128) -> None:
    pub = node.session.declare_publisher(keys.stream(M, "frames"))
    pub.put(messages.encode(JobStart(job, 0, "forged", "snap", 1.0, [0.0, 0.0, 0.0])))
    time.sleep(0.3)
    steps = np.zeros((3, n), dtype=np.int64)
    steps[0] = steps_per_period
    pub.put(frames.encode(frames.KIND_STEPS, job, 1, 0, frames.motion_entries(steps)))
    time.sleep(0.5)
    pub.undeclare()


@pytest.mark.parametrize("steps", [8, 32767], ids=["20x-velocity", "int16-max"])
def test_forged_step_frames_beyond_the_limits_are_refused(machine, steps):
    """8 steps per period is 400 mm/s (8x the axis); 32767 in one period would throw the
    carriage past the limit switch.  The machine refuses the frame before any of it runs
    and latches FAULT with the reason; the carriage has not moved."""
    _, node, _ = machine
    _forge_frames(node, 777, steps)
    st = _machine(node)
    assert st["state"] == "fault" and "refused" in st["reason"] and "axis x" in st["reason"]
    assert st["steps"] == [0, 0, 0]
    assert node.request("hardware_sim", "reset").data["state"] == "ok"


@pytest.mark.parametrize("topic", ["blocks", "moves", "trajectory"])
def test_a_forged_gap_drops_that_item_and_every_process_serves_on(machine, topic):
    sup, node, got = machine
    pub = node.session.declare_publisher(keys.stream(M, topic))
    pub.put(messages.encode(JobStart(4242, 0, "forged", "snap", 1.0, [0.0, 0.0, 0.0])))
    time.sleep(0.3)
    pub.put(messages.encode(JobStart(4242, 5, "forged", "snap", 1.0, [0.0, 0.0, 0.0])))
    time.sleep(0.5)
    pub.undeclare()
    assert all(p.poll() is None for p in sup.procs.values())
    node.request("interpreter", "load", LoadProgram(5, "p.ngc", "G1 X2 F3000\nM30\n",
                                                    "snap", 0.0))
    rep = report_from(got, 5)
    assert rep.completed and rep.final_steps == [320, 0, 0]


def test_a_job_id_used_again_is_refused_with_a_clear_error(machine):
    _, node, got = machine
    node.request("interpreter", "load", LoadProgram(1, "p.ngc", "G1 X1 F3000\nM30\n",
                                                    "snap", 0.0))
    assert report_from(got, 1).completed
    with pytest.raises(Exception, match="job 1 was used already"):
        node.request("interpreter", "load", LoadProgram(1, "q.ngc", "G1 X2 F3000\nM30\n",
                                                        "snap", 0.0))
    node.request("interpreter", "load", LoadProgram(2, "q.ngc", "G1 X2 F3000\nM30\n",
                                                    "snap", 0.0, origin=None))
    rep = report_from(got, 2)
    assert rep.completed and rep.final_steps == [320, 0, 0]


def test_a_forged_end_acknowledgement_does_not_end_a_moving_job(machine):
    """Before: the executor reported the moving job completed and went IDLE while the
    machine kept stepping.  Now an acknowledgement the machine does not confirm is
    refused: the job ends when the machine has run it out."""
    _, node, got = machine
    node.request("interpreter", "load", LoadProgram(9, "long.ngc", LONG, "snap", 1.0))
    pub = node.session.declare_publisher(keys.credit(M, "frames"))
    t0 = time.monotonic()
    time.sleep(1.0)
    for _ in range(20):  # whatever the counts: an end, with a plausible summary
        pub.put(messages.encode(Credit(9, 10**6, True, {"state": "ok", "steps": [0, 0, 0],
                                                        "frames": 1})))
        time.sleep(0.05)
    assert node.request("executor", "motion").data["state"] == "auto"  # still moving
    rep = report_from(got, 9)
    assert time.monotonic() - t0 > 2.5  # the real end, not the forged one
    assert rep.completed and rep.final_steps == [0, 0, 0] and rep.violations == []
    pub.undeclare()


def test_forged_machine_events_change_nothing_the_machine_does_not_confirm(machine):
    """Before: a forged `estop` on hardware_sim/events latched ESTOP in the executor's
    view only, a forged `reset` cleared it while the machine stayed latched."""
    _, node, _ = machine
    pub = node.session.declare_publisher(keys.events(M, "hardware_sim"))
    pub.put(messages.encode(Event("hardware_sim", "estop", "machine ESTOP: forged")))
    time.sleep(1.0)
    assert node.request("executor", "motion").data["state"] == "idle"
    node.request("executor", "estop")  # a real one
    time.sleep(0.3)
    pub.put(messages.encode(Event("hardware_sim", "reset", "machine ESTOP cleared")))
    time.sleep(1.0)
    assert node.request("executor", "motion").data["state"] == "estop"
    assert _machine(node)["state"] == "estop"
    pub.undeclare()
    assert node.request("executor", "reset").data["state"] == "idle"
