"""Per-process logins (protocol/access.py) against live processes: with ``[bus]
credentials`` on, the launcher gives each process its own login, and a user of the
machine — here an operator, the most trusted one who is not a process — writes nothing on
a process's keys: forged step frames, stream items, credits, events, liveliness tokens and
command answers never reach the processes, and the machine still runs programs.  Each
forgery below got through before (every user could write every key)."""
from __future__ import annotations

import dataclasses
import os
import queue
import stat
import time

import numpy as np
import pytest

from protocol import frames, keys, messages
from protocol.access import PROCESS_USER
from protocol.bus import Node
from protocol.config import load_machine
from protocol.messages import Credit, Event, JobReport, JobStart, LoadProgram
from snapcnc.supervisor import Supervisor
from tests.conftest import processes_using, report_from

pytestmark = pytest.mark.integration


@pytest.fixture
def secured(endpoint, tmp_path):
    (tmp_path / "users.txt").write_text("snapcnc:machine-secret\noperator:op-secret\n")
    path = tmp_path / "machine.toml"
    path.write_text('[bus]\nuser = "snapcnc"\npassword = "machine-secret"\n'
                    'credentials = "users.txt"\noperators = ["snapcnc", "operator"]\n')
    cfg = load_machine(path)
    as_operator = dataclasses.replace(cfg, data=dict(cfg.data, bus=dict(
        cfg.data["bus"], user="operator", password="op-secret", credentials="",
        operators=[])))
    with Supervisor(cfg, endpoint, str(path)) as sup:
        got: queue.Queue = queue.Queue()
        sup.node.subscribe(keys.events_any(cfg.name), lambda s: got.put(
            messages.decode(s.payload.to_bytes(), (JobReport, Event))))
        with Node("operator", as_operator, endpoint) as op:
            op.wait_alive(keys.PROCESSES, 30)
            time.sleep(0.3)
            yield sup, op, got, cfg.name
        assert all(p.poll() is None for p in sup.procs.values())
        secrets = sup.logins[keys.LAUNCHER]["credentials"]
        assert stat.S_IMODE(os.stat(secrets).st_mode) == 0o600
    assert not os.path.exists(secrets)  # gone with the launcher
    assert processes_using(endpoint) == []


def test_each_process_logs_in_as_itself(secured):
    sup, op, _, _ = secured
    assert sorted(sup.logins) == sorted([keys.LAUNCHER, keys.RECORDER, *keys.PROCESSES])
    assert {v["user"] for v in sup.logins.values()} == \
        {PROCESS_USER + p for p in sup.logins}
    assert len({v["password"] for v in sup.logins.values()}) == len(sup.logins)
    env = open(f"/proc/{sup.procs['executor'].pid}/environ", "rb").read()
    assert f"{PROCESS_USER}executor".encode() in env
    assert f"{PROCESS_USER}planner".encode() not in env  # only its own login


@pytest.mark.parametrize("key_of", [lambda m: keys.stream(m, "frames"),
                                    lambda m: "snapcnc/@v1/*/executor/frames"],
                         ids=["frames", "wildcard"])
def test_forged_step_frames_within_the_limits_never_reach_the_machine(secured, key_of):
    """One step a period (5 mm/s) is within every limit, so the machine's own frame check
    would run it: the login is what keeps it off the machine."""
    sup, op, _, m = secured
    pub = op.session.declare_publisher(key_of(m))
    pub.put(messages.encode(JobStart(777, 0, "forged", "snap", 1.0, [0.0, 0.0, 0.0])))
    time.sleep(0.3)
    steps = np.zeros((3, 256), dtype=np.int64)
    steps[0] = 1
    pub.put(frames.encode(frames.KIND_STEPS, 777, 1, 0, frames.motion_entries(steps)))
    time.sleep(1.0)
    pub.undeclare()
    st = op.request("hardware_sim", "state", timeout=5).data
    assert st["job"] is None and st["steps"] == [0, 0, 0] and st["state"] == "ok"


def test_forged_stream_items_credits_and_events_are_not_delivered(secured):
    sup, op, got, m = secured
    heard: list[bytes] = []
    for key in (keys.stream(m, "blocks"), keys.credit(m, "frames"),
                keys.events(m, "hardware_sim"), keys.status(m, "executor")):
        sup.node.subscribe(key, lambda s: heard.append(s.payload.to_bytes()))
    forged = []
    for key, payload in [
            (keys.stream(m, "blocks"), JobStart(31, 0, "forged", "snap", 0.0, [0.0] * 3)),
            (keys.credit(m, "frames"), Credit(31, 10**6, True, {"state": "ok"})),
            (keys.events(m, "hardware_sim"), Event("hardware_sim", "estop", "forged")),
            (keys.status(m, "executor"), Event("executor", "state", "forged"))]:
        forged.append(messages.encode(payload))
        op.session.put(key, forged[-1])
    time.sleep(1.0)
    assert [p for p in heard if p in forged] == []  # none reached the launcher, a
    # process like the others (the real status did: it is there)
    assert heard
    assert op.request("executor", "motion", timeout=5).data["state"] == "idle"
    # the machine still runs a program loaded by the operator
    op.request("interpreter", "load", LoadProgram(5, "p.ngc", "G1 X2 F3000\nM30\n",
                                                  "snap", 0.0), timeout=5)
    rep = report_from(got, 5)
    assert rep.completed and rep.final_steps == [320, 0, 0]


def test_a_forged_liveliness_token_or_command_answer_is_not_believed(secured):
    """A token under a process's name hid a hung process; a queryable on the machine's
    `state` could answer for it (what the executor checks machine events against)."""
    sup, op, _, m = secured
    token = op.session.liveliness().declare_token(keys.alive(m, "replay"))
    fake = op.session.declare_queryable(
        keys.command(m, "hardware_sim", "state"),
        lambda q: q.reply(q.key_expr, messages.encode(messages.Reply(True, {"forged": 1}))))
    time.sleep(1.0)
    try:
        assert not sup.node.alive("replay")
        replies = list(sup.node.session.get(keys.command(m, "hardware_sim", "state"),
                                            timeout=5))
        assert len(replies) == 1 and "forged" not in \
            messages.decode(replies[0].ok.payload.to_bytes()).data
    finally:
        fake.undeclare()
        token.undeclare()
