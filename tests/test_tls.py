"""Mutual TLS on the bus (`[bus] tls_*`, certificates from examples/make_certs.sh): the
machine runs a program over tls/ endpoints; a session whose certificate another
authority signed gets nothing (no process visible, no command answered)."""
from __future__ import annotations

import queue
import shutil
import subprocess
import time

import pytest

from protocol import keys, messages
from protocol.bus import Node, RequestFailed
from protocol.config import load_machine
from protocol.messages import Event, JobReport, LoadProgram
from snapcnc.supervisor import Supervisor
from tests.conftest import EXAMPLES, processes_using

pytestmark = [pytest.mark.integration,
              pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")]


def _certs(folder) -> None:
    subprocess.run(["sh", str(EXAMPLES / "make_certs.sh"), str(folder)], check=True,
                   capture_output=True)


def _machine_file(path, endpoint, certs) -> str:
    path.write_text(f'[bus]\nendpoint = "{endpoint}"\ntls_ca = "{certs}/ca.pem"\n'
                    f'tls_cert = "{certs}/machine.pem"\ntls_key = "{certs}/machine.key"\n')
    return str(path)


def test_a_program_runs_over_mutual_tls_and_a_stranger_gets_nothing(endpoint, tmp_path):
    tls = "tls/" + endpoint.split("/", 1)[1]
    _certs(tmp_path / "ours")
    _certs(tmp_path / "theirs")
    ours = _machine_file(tmp_path / "ours.toml", tls, tmp_path / "ours")
    theirs = _machine_file(tmp_path / "theirs.toml", tls, tmp_path / "theirs")
    cfg = load_machine(ours)
    with Supervisor(cfg, tls, ours) as sup:
        got: queue.Queue = queue.Queue()
        sup.node.subscribe(keys.events_any(cfg.name), lambda s: got.put(
            messages.decode(s.payload.to_bytes(), (JobReport, Event))))
        time.sleep(0.3)
        sup.node.request("interpreter", "load", LoadProgram(3, "p", "G1 X5 F3000\nM30\n",
                                                            "snap", 0.0))
        while not isinstance(rep := got.get(timeout=30), JobReport):
            pass
        assert rep.completed and rep.final_steps == [800, 0, 0]
        with Node("stranger", load_machine(theirs), tls) as stranger:
            time.sleep(2.0)
            assert stranger.alive_set() == set()
            with pytest.raises(RequestFailed):
                stranger.request("executor", "estop", timeout=2.0)
        assert sup.node.request("executor", "motion").data["state"] == "idle"
    assert processes_using(tls) == []
