"""Access control on the real process chain: with ``[bus]`` credentials and operators
set, an operator can command the machine, an observer (valid credentials, not an
operator) can read status and query but cannot start motion, load or jog, and a client
without credentials gets no connection at all."""
from __future__ import annotations

import dataclasses
import signal
import time

import pytest

from protocol import keys
from protocol.bus import Node, RequestFailed
from protocol.config import load_machine, parse_machine
from protocol.messages import Jog, LoadProgram
from tests.conftest import processes_using
from tests.test_control_processes import collect_status
from tests.test_processes import _start

pytestmark = pytest.mark.integration


def _machine(tmp_path):
    (tmp_path / "users.txt").write_text("snapcnc:machine-secret\noperator:op-secret\n"
                                        "observer:obs-secret\n")
    path = tmp_path / "machine.toml"
    path.write_text('[bus]\nuser = "snapcnc"\npassword = "machine-secret"\n'
                    'credentials = "users.txt"\noperators = ["snapcnc", "operator"]\n')
    return path


def _as(cfg, user: str, password: str):
    """The machine's config seen by a client logging in as ``user`` (no dictionary)."""
    data = dict(cfg.data, bus=dict(cfg.data["bus"], user=user, password=password,
                                   credentials="", operators=[]))
    return dataclasses.replace(cfg, data=data)


def test_observers_read_operators_command_strangers_get_nothing(endpoint, tmp_path):
    path = _machine(tmp_path)
    cfg = load_machine(path)
    up = _start(["snapcnc", "up", "--machine", str(path)], endpoint)
    try:
        with Node("operator", _as(cfg, "operator", "op-secret"), endpoint) as op:
            op.wait_alive(keys.PROCESSES, 30)
            with Node("observer", _as(cfg, "observer", "obs-secret"), endpoint) as obs:
                obs.wait_alive(keys.PROCESSES, 10)
                status = collect_status(obs, cfg.name)
                assert obs.request("executor", "version", timeout=5).data["protocol"] == 1
                assert obs.request("executor", "states", timeout=5).data["states"]
                shown = obs.request("executor", "config", timeout=5).data["bus"]
                assert shown["password"] == "(set)" and "machine-secret" not in str(shown)
                for name, msg in [("jog", Jog("increment", "x", distance=1.0)),
                                  ("start", None), ("estop", None)]:
                    with pytest.raises((RequestFailed, TimeoutError)):
                        obs.request("executor", name, msg, timeout=2)
                with pytest.raises((RequestFailed, TimeoutError)):
                    obs.request("interpreter", "load", LoadProgram(1, "p", "G0 X1\n"),
                                timeout=2)
                assert op.request("executor", "motion", timeout=5).data["state"] == "idle"
                # the operator jogs; the observer sees it move and cannot have started it
                r = op.request("executor", "jog", Jog("increment", "x", distance=2.0),
                               timeout=5).data
                assert r["state"] == "manual"
                deadline = time.monotonic() + 10
                while not (status and status[-1].state == "idle"
                           and status[-1].position[0] > 1.999):
                    assert time.monotonic() < deadline, status[-1:] or "no status"
                    time.sleep(0.05)
                log = op.request("executor", "command_log", timeout=5).data["entries"]
                assert [e["command"] for e in log] == ["jog"]  # the observer's never ran
        # no credentials: no connection, so no command reaches the machine
        stranger = dataclasses.replace(cfg, data=dict(cfg.data, bus=dict(
            cfg.data["bus"], user="", password="", credentials="", operators=[])))
        with Node("stranger", stranger, endpoint) as node:
            with pytest.raises((RequestFailed, TimeoutError)):
                node.request("executor", "start", timeout=2)
            assert not node.alive("executor")
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=20)
    assert up.returncode == 0 and processes_using(endpoint) == []


def test_access_settings_are_checked(tmp_path):
    for text, msg in [('[bus]\nmode = "router"\n', "bus.mode must be 'peer' or 'client'"),
                      ('[bus]\nuser = "a"\n', "bus.user and bus.password go together"),
                      ('[bus]\noperators = ["a"]\n', "bus.operators needs bus.credentials"),
                      ('[bus]\noperators = "a"\n', "bus.operators must be a list")]:
        with pytest.raises(ValueError, match=msg.replace(".", r"\.")):
            parse_machine(text, "m.toml")
